"""Scripted contact-point expert for PushT, with Gaussian action noise.

No scripted PushT expert exists publicly (NOTES sec. 6), and a random pusher gives far worse
world models, so this one actually pushes the T to the goal pose. It is a closed-loop
planner over a fixed set of push contacts, re-evaluated every step:

* Contacts. Points along the T's eight edges (every 7.5 px, and 2 px from each end) and at
  its six convex corners (three push directions inside each corner's normal cone), each with
  the disk centre that touches it and a pre-push point `PRE_GAP` px from the T along the
  normal; contacts whose touching disk would overlap the T elsewhere, or whose pre-push
  point lies inside the inflated T (below), are dropped (62 remain).
* Push model. The floor takes all momentum at every substep and contacts are frictionless
  (see `intact.tasks.pusht.sim`), so a push at body point c along the inward normal f moves the
  block, per px of pusher travel, by k f / m and turns it by k (r x f) / I, r = c - cog,
  k = 1 / (1/m + (r x f)^2 / I). The block error is the twist E = (cog error, L * angle
  error) with L = `ROTATION_SCALE` px per rad; a contact whose twist T points along E can
  remove |E| (1 - sin phi) of it, phi the angle between T and E.
* Choice. Each contact scores that reduction per px of pusher motion: its travel to the
  pre-push point (the shortest path around the T, below), plus the push length the model
  asks for, plus `PUSH_OVERHEAD`. Contacts aligned worse than `MIN_COS` are not chosen
  (`RELAXED_COS` if nothing reachable aligns that well), nor those whose touch point is
  outside the pusher's free box; a pre-push point beyond the box is pulled back into it
  when that keeps it clear of the T. The current contact is kept while it still aligns
  (cos >= `KEEP_COS`) and scores at least `KEEP_RATIO` of the best, so the pusher does not
  dither between neighbours. With no usable contact at all (a T pinned by a wall) the
  pusher walks towards the goal's agent position until one opens.
* Moving around the block. Paths avoid the T inflated to an octagon-cornered shape
  `NAV_CLEARANCE` px beyond the disk radius (wide enough that noisy steps rarely brush it):
  the shortest path on the visibility graph of that shape's corners (those inside the
  walls), recomputed every step from the current position. A pusher inside the inflated
  shape first backs straight out; a target inside it is reached through its staging point
  straight out from the T; short moves beside the block (< `SHORT_MOVE` px) go straight when
  the disk never gets closer to the T than it starts.
* Push. Within `LATERAL_SLACK` px of the contact's approach line the pusher heads for the
  touch point advanced by the model's optimal push length (at most `MAX_PUSH` px), so
  pushes shorten as the error shrinks; the frictionless contact slides as the T turns and
  the next step re-aims at the same body point.
* Commands. A final waypoint (pre-push point, push target, goal position) gets the PD target
  that brings the pusher there in `ARRIVE_STEPS` steps given its velocity (the PD loop is
  linear between contacts, `_pd_response`); path corners are aimed past (`LOOK_PAST`) so the
  pusher keeps its speed.
* Finish. Once the block is within `BLOCK_TOLERANCE` px and `ANGLE_TOLERANCE` of its goal
  pose, the pusher walks (around the block) to the goal's agent position, since the
  official predicate scores the (agent, block) positions together; the block phase reopens
  if an error grows past `REOPEN_FACTOR` times its tolerance.

action = clip(clean + noise, -1, 1), noise ~ N(0, noise_std^2) per axis from the caller's
Generator (an action of 1 moves the PD target 100 px). The expert keeps a little state (the
contact it pushes with and the phase); `reset()` clears it and `rollout` calls it.

`sample_task` draws both poses with a uniform angle and every T corner 40 px inside the walls,
and both agents uniform over the free box at least 10 px from their T (so the finish can
mean a walk across the floor).

Success at the official predicate (first hit) within 300 actions over 200 `sample_task`
pairs per row, episode e drawing its pair and noise from default_rng([0, 0, e]) as the data
generator does: `python -m intact.tasks.pusht.expert --episodes 200 --noise 0 0.1 0.2 0.3 0.4 0.5`
(about 0.55 ms per step with the simulator on a 2-core laptop). Rows count states
(actions + 1); ">= 26 rows" is the share long enough to hold an official +25 pair.

| noise std | success | mean rows | >= 26 rows |
|-----------|---------|-----------|------------|
| 0.0       | 100.0 % | 63.0      | 98 %       |
| 0.1       | 99.5 %  | 72.2      | 98 %       |
| 0.2       | 100.0 % | 92.7      | 100 %      |
| 0.3       | 99.5 %  | 124.6     | 100 %      |
| 0.4       | 86.0 %  | 174.6     | 100 %      |
| 0.5       | 60.5 %  | 226.8     | 100 %      |

With seed 1 (`--seed 1`) noise 0.3 also gives 99.5 %. Failures are time-outs: noise mostly
spoils the fine pushes near the goal, and a T left against a wall (the one noise-0.1
failure: the finishing walk squeezed past the bar and pushed it to the top wall) can only
be freed slowly. The default, 0.3, is the noisiest setting with a wide margin above 95 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from intact.tasks.pusht import sim as P

DEFAULT_NOISE_STD = 0.3
DEFAULT_MAX_STEPS = 300

ROTATION_SCALE = 60.0  # px of block error per rad of angle error
PUSH_OVERHEAD = 60.0  # px of pusher motion charged to every push on top of its travel
KEEP_RATIO = 0.7  # the current contact is kept while it scores this share of the best one
KEEP_COS = 0.2  # ... and its twist still aligns this well with the error
MIN_COS = 0.25  # contacts that align worse than this are not chosen ...
RELAXED_COS = 0.05  # ... unless no reachable contact aligns that well
ARRIVE_STEPS = 2  # final targets are reached in about this many steps (velocity-aware)
NAV_CLEARANCE = 12.0  # paths keep the disk this far from the T (octagonal corners)
PRE_GAP = 14.0  # the pre-push point is this far from the T (> NAV_CLEARANCE)
EDGE_STEP = 7.5  # spacing of contact points along an edge
MAX_PUSH = 60.0  # px a push target leads the touch point by at most (reached in ~2 steps)
BLOCK_TOLERANCE = 6.0  # block phase ends within this origin error (px) ...
ANGLE_TOLERANCE = math.radians(6.0)  # ... and this angle error
REOPEN_FACTOR = 1.8  # the block phase reopens if an error grows past tolerance x this
GAIN = 1.0  # action = GAIN * (waypoint - agent) / 100, scaled into [-1, 1]^2
SHORT_MOVE = 40.0  # moves shorter than this beside the block may pass it closely
LOOK_PAST = 30.0  # intermediate waypoints are aimed at least this far ahead
LATERAL_SLACK = 8.0  # the pusher pushes while this close to a contact's approach line

_R = P.AGENT_RADIUS
_COG = np.array(P.T_COG)


# --- Static geometry in the block's body frame ------------------------------------------
def _octagon_planes(rect: tuple[float, float, float, float], r: float) -> np.ndarray:
    """Half-planes n . p <= d (rows [nx, ny, d]) of a rectangle inflated by r, corners cut
    at 45 degrees (the octagon circumscribes the rounded inflation)."""
    x0, y0, x1, y1 = rect
    h = math.sqrt(0.5)
    rows = [
        (1.0, 0.0, x1 + r),
        (-1.0, 0.0, -x0 + r),
        (0.0, 1.0, y1 + r),
        (0.0, -1.0, -y0 + r),
        (h, h, h * (x1 + y1) + r),
        (-h, h, h * (-x0 + y1) + r),
        (h, -h, h * (x1 - y0) + r),
        (-h, -h, h * (-x0 - y0) + r),
    ]
    return np.array(rows)


def _octagon_corners(rect: tuple[float, float, float, float], r: float) -> np.ndarray:
    x0, y0, x1, y1 = rect
    t = r * math.tan(math.pi / 8.0)  # half the cut corner's length
    return np.array(
        [
            [x1 + r, y0 - t],
            [x1 + r, y1 + t],
            [x1 + t, y1 + r],
            [x0 - t, y1 + r],
            [x0 - r, y1 + t],
            [x0 - r, y0 - t],
            [x0 - t, y0 - r],
            [x1 + t, y0 - r],
        ]
    )


_NAV_R = _R + NAV_CLEARANCE
_PLANES = [_octagon_planes(rect, _NAV_R) for rect in P.T_RECTS]


def inside_obstacle(points: np.ndarray) -> np.ndarray:
    """Which body-frame points (N, 2) lie strictly inside the inflated T."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(p.shape[0], dtype=bool)
    for planes in _PLANES:
        out |= np.all(p @ planes[:, :2].T < planes[:, 2] - 1e-9, axis=1)
    return out


def segments_clear(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Which body-frame segments p0[i] -> p1[i] stay out of the inflated T's interior
    (Cyrus-Beck clipping against each convex octagon)."""
    a = np.asarray(p0, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(p1, dtype=np.float64).reshape(-1, 2)
    d = b - a
    clear = np.ones(a.shape[0], dtype=bool)
    for planes in _PLANES:
        n, off = planes[:, :2], planes[:, 2]
        num = off[None, :] - a @ n.T  # > 0: the start is inside this half-plane
        den = d @ n.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        lo = np.where(den < 0.0, t, -np.inf).max(axis=1)
        hi = np.where(den > 0.0, t, np.inf).min(axis=1)
        parallel_out = np.any((den == 0.0) & (num <= 0.0), axis=1)
        lo = np.maximum(lo, 0.0)
        hi = np.minimum(hi, 1.0)
        hit = (lo < hi - 1e-9) & ~parallel_out
        clear &= ~hit
    return clear


def _graph_nodes() -> np.ndarray:
    """Corners of both octagons, about 1 px further out, that lie outside the other one."""
    pts = []
    for rect in P.T_RECTS:
        corners = _octagon_corners(rect, _NAV_R)
        x0, y0, x1, y1 = rect
        centre = np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
        for c in corners:
            out = c - centre
            sx = math.copysign(1.0, out[0])
            sy = math.copysign(1.0, out[1])
            pts.append(c + np.array([sx, sy]) * 0.75)
    pts = np.array(pts)
    return pts[~inside_obstacle(pts)]


def _edge_normal(outline: np.ndarray, i: int) -> np.ndarray:
    """Outward unit normal of outline edge i (from corner i to corner i + 1): the outline
    runs counter-clockwise in (x, y), so the outward normal of direction t is (t_y, -t_x)."""
    a, b = outline[i], outline[(i + 1) % len(outline)]
    t = (b - a) / float(np.hypot(*(b - a)))
    return np.array([t[1], -t[0]])


def _contacts() -> tuple[np.ndarray, np.ndarray]:
    """Body-frame contact points and outward unit normals of the pushes the expert uses."""
    edges = []
    outline = P.T_OUTLINE
    m = len(outline)
    for i in range(m):
        a, b = outline[i], outline[(i + 1) % m]
        d = b - a
        length = float(np.hypot(*d))
        t = d / length
        n = _edge_normal(outline, i)
        k = max(int(length // EDGE_STEP), 1)
        for j in range(1, k):
            edges.append((a + t * (j * length / k), n))
        edges.append((a + t * 2.0, n))
        edges.append((b - t * 2.0, n))
    corners = []
    for i in range(m):
        prev_n = _edge_normal(outline, (i - 1) % m)
        next_n = _edge_normal(outline, i)
        if prev_n[0] * next_n[1] - prev_n[1] * next_n[0] <= 0.0:  # concave corner: skip
            continue
        a0 = math.atan2(prev_n[1], prev_n[0])
        a1 = math.atan2(next_n[1], next_n[0])
        da = math.remainder(a1 - a0, 2.0 * math.pi)
        for f in (0.25, 0.5, 0.75):
            ang = a0 + f * da
            corners.append((outline[i].copy(), np.array([math.cos(ang), math.sin(ang)])))
    pts = np.array([c for c, _ in edges + corners])
    nrm = np.array([n for _, n in edges + corners])
    touch = pts + nrm * _R
    pre = pts + nrm * (_R + PRE_GAP)
    ok = (P.distance_to_t(touch) >= _R - 1e-6) & ~inside_obstacle(pre)
    return pts[ok], nrm[ok]


NODES = _graph_nodes()
CONTACT_POINTS, CONTACT_NORMALS = _contacts()
TOUCH = CONTACT_POINTS + CONTACT_NORMALS * _R
PRE = CONTACT_POINTS + CONTACT_NORMALS * (_R + PRE_GAP)


def _push_twists() -> tuple[np.ndarray, np.ndarray]:
    """Per px of pusher travel: block translation (body frame) and rotation of each push."""
    f = -CONTACT_NORMALS
    r = CONTACT_POINTS - _COG
    cross = r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]
    k = 1.0 / (1.0 / P.T_MASS + cross**2 / P.T_MOMENT)
    return f * (k / P.T_MASS)[:, None], k * cross / P.T_MOMENT


PUSH_TRANSLATION, PUSH_ROTATION = _push_twists()


def _node_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visibility between graph nodes, node-to-node distances, node-to-pre-push visibility."""
    n = len(NODES)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    vis = segments_clear(NODES[i.ravel()], NODES[j.ravel()]).reshape(n, n)
    dist = np.linalg.norm(NODES[:, None, :] - NODES[None, :, :], axis=-1)
    k = len(PRE)
    a, b = np.meshgrid(np.arange(n), np.arange(k), indexing="ij")
    vis_pre = segments_clear(NODES[a.ravel()], PRE[b.ravel()]).reshape(n, k)
    return vis, dist, vis_pre


NODE_VISIBLE, NODE_DIST, NODE_TO_PRE = _node_tables()


def _all_pairs(valid: np.ndarray) -> np.ndarray:
    """Shortest node-to-node path lengths using valid nodes only (Floyd-Warshall)."""
    w = np.where(NODE_VISIBLE & valid[:, None] & valid[None, :], NODE_DIST, np.inf)
    np.fill_diagonal(w, np.where(valid, 0.0, np.inf))
    for m in range(len(NODES)):
        w = np.minimum(w, w[:, m : m + 1] + w[m : m + 1, :])
    return w


# --- Planning helpers -------------------------------------------------------------------
def _in_box_local(pose: np.ndarray, local: np.ndarray, margin: float = 0.5) -> np.ndarray:
    w = P.to_world(pose, local)
    lo, hi = P.AGENT_MIN + margin, P.AGENT_MAX - margin
    return np.all((w >= lo) & (w <= hi), axis=-1)


def _exit_point(p: np.ndarray) -> np.ndarray:
    """A body-frame point outside the inflated T, reached by backing straight away from it."""
    best, best_d = None, math.inf
    for x0, y0, x1, y1 in P.T_RECTS:
        c = np.array([min(max(p[0], x0), x1), min(max(p[1], y0), y1)])
        d = float(np.hypot(*(p - c)))
        if d < best_d:
            best, best_d = c, d
    away = p - best if best_d > 1e-6 else p - _COG
    norm = float(np.hypot(*away))
    away = away / norm if norm > 1e-9 else np.array([0.0, -1.0])
    for extra in (1.0, 4.0, 8.0, 16.0, 32.0):
        q = best + away * (_NAV_R + extra)
        if not inside_obstacle(q[None, :])[0]:
            return q
    return best + away * (_NAV_R + 48.0)


def _short_clear(p0: np.ndarray, p1: np.ndarray) -> bool:
    """Whether the disk can slide straight from p0 to p1 (body frame) without getting closer
    to the T than it starts (or than 0.5 px past touching), checked every 2 px."""
    n = max(int(np.hypot(*(p1 - p0)) // 2.0), 1) + 1
    t = np.linspace(0.0, 1.0, n + 1)[1:, None]
    pts = p0[None, :] + t * (p1 - p0)[None, :]
    floor = min(float(P.distance_to_t(p0)), _R + 0.5) - 0.25
    return bool(np.all(P.distance_to_t(pts) >= floor))


def _pre_points(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pre-push points for the block at `pose`: (points, usable, moved).

    A pre-push point outside the pusher's free box is pulled back into it (`moved`); it is
    still usable if it stays clear of the T and close to the contact's approach line."""
    w = P.to_world(pose, PRE)
    lo, hi = P.AGENT_MIN + 0.5, P.AGENT_MAX - 0.5
    clipped = np.clip(w, lo, hi)
    moved = np.any(clipped != w, axis=1)
    usable = np.ones(len(PRE), dtype=bool)
    if not moved.any():
        return PRE, usable, moved
    pre = PRE.copy()
    pre[moved] = P.to_local(pose, clipped[moved])
    rel = pre[moved] - CONTACT_POINTS[moved]
    nrm = CONTACT_NORMALS[moved]
    h = np.einsum("ij,ij->i", rel, nrm)
    lat = rel[:, 0] * -nrm[:, 1] + rel[:, 1] * nrm[:, 0]
    usable[moved] = (h >= _R + 1.0) & (np.abs(lat) < LATERAL_SLACK / 2.0)
    return pre, usable, moved


@dataclass
class _Paths:
    """Shortest paths from one body-frame start to the nodes (via valid nodes)."""

    start: np.ndarray  # where planning starts (the exit point when backing out first)
    lead: float  # length from the agent to `start`
    to_node: np.ndarray  # (n,) path length from start to each node
    first_hop: np.ndarray  # (n,) the first node on that path


def _paths_from(p_local: np.ndarray, valid: np.ndarray) -> _Paths:
    start, lead = p_local, 0.0
    if inside_obstacle(p_local[None, :])[0]:
        start = _exit_point(p_local)
        lead = float(np.hypot(*(start - p_local)))
    n = len(NODES)
    direct = segments_clear(np.repeat(start[None, :], n, 0), NODES) & valid
    d0 = np.where(direct, np.linalg.norm(NODES - start, axis=1), np.inf)
    allp = _all_pairs(valid)
    via = d0[:, None] + allp  # via[i, j]: start -> i straight, then i -> j
    first = np.argmin(via, axis=0)
    to_node = via[first, np.arange(n)]
    return _Paths(start=start, lead=lead, to_node=to_node, first_hop=first)


def _plan(
    paths: _Paths, p_local: np.ndarray, target: np.ndarray, via_ok: np.ndarray | None = None
) -> tuple[float, np.ndarray, bool]:
    """(path length, first waypoint, whether that waypoint is the target) from the agent to
    a body-frame target; the length is inf when the walls close every way round.

    Short moves beside the block go straight when `_short_clear` allows it. A target inside
    the inflated T (a pre-push point squeezed by a wall, a goal position near the block) is
    reached through its staging point, straight out from the T, then straight in.
    `via_ok[j]` says whether node j sees the target (computed if not given)."""
    gap = float(np.hypot(*(target - p_local)))
    if gap < SHORT_MOVE and _short_clear(p_local, target):
        return gap, target, True
    if inside_obstacle(target[None, :])[0]:
        stage = _exit_point(target)
        length, first, _ = _plan(paths, p_local, stage)
        return length + float(np.hypot(*(target - stage))), first, False
    start = paths.start
    if segments_clear(start[None, :], target[None, :])[0]:
        length = paths.lead + float(np.hypot(*(target - start)))
        return (length, start, False) if paths.lead > 0.0 else (length, target, True)
    if via_ok is None:
        via_ok = segments_clear(NODES, np.repeat(target[None, :], len(NODES), 0))
    total = np.where(via_ok, paths.to_node + np.linalg.norm(NODES - target, axis=1), np.inf)
    j = int(np.argmin(total))
    if not np.isfinite(total[j]):
        return math.inf, target, True
    length = paths.lead + float(total[j])
    if paths.lead > 0.0:
        return length, start, False
    return length, NODES[paths.first_hop[j]], False


def _pd_response(steps: int) -> tuple[float, float]:
    """(a, b) with x_N - T = a (x_0 - T) + b v_0 for the env's PD loop after `steps` steps
    with a fixed target T (per axis, free motion; the substeps' symplectic Euler exactly)."""
    dt = P.DT
    step = np.array([[1.0 - P.KP * dt * dt, dt * (1.0 - P.KV * dt)], [-P.KP * dt, 1.0 - P.KV * dt]])
    m = np.linalg.matrix_power(step, P.SUBSTEPS * steps)
    return float(m[0, 0]), float(m[0, 1])


def _command(
    agent: np.ndarray,
    velocity: np.ndarray,
    waypoint_world: np.ndarray,
    final: bool = True,
    arrive_steps: int = ARRIVE_STEPS,
) -> np.ndarray:
    """The action for a waypoint (scaled into the box, direction kept).

    A final waypoint gets the PD target that brings the pusher there in `arrive_steps` steps
    from its current position and velocity (so it neither creeps nor overshoots); an
    intermediate one is aimed past (at least LOOK_PAST px away) to keep the speed up."""
    w = np.asarray(waypoint_world, dtype=np.float64)
    if final:
        a_, b_ = _pd_response(arrive_steps)
        target = (w - a_ * agent - b_ * np.asarray(velocity, dtype=np.float64)) / (1.0 - a_)
        d = target - agent
    else:
        d = w - agent
        n = float(np.hypot(*d))
        if 1e-9 < n < LOOK_PAST:
            d = d * (LOOK_PAST / n)
    a = d * (GAIN / P.ACTION_SCALE)
    m = float(np.max(np.abs(a)))
    return a / m if m > 1.0 else a


def block_errors(state: Any, goal_state: Any) -> tuple[np.ndarray, float]:
    """(cog error in the world frame, wrapped angle error) of the block."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    g = np.asarray(goal_state, dtype=np.float64).reshape(-1)
    return P.block_cog(g) - P.block_cog(s), P.wrap_angle(g[P.BLOCK_ANGLE] - s[P.BLOCK_ANGLE])


# --- The expert ---------------------------------------------------------------------------
@dataclass
class PushTExpert:
    """Contact-point pushing expert; `act` draws its noise from the Generator it is given."""

    noise_std: float = DEFAULT_NOISE_STD
    block_tolerance: float = BLOCK_TOLERANCE
    angle_tolerance: float = ANGLE_TOLERANCE
    rotation_scale: float = ROTATION_SCALE
    push_overhead: float = PUSH_OVERHEAD
    max_push: float = MAX_PUSH
    arrive_steps: int = ARRIVE_STEPS
    _contact: int | None = field(default=None, repr=False)
    _finishing: bool = field(default=False, repr=False)

    def reset(self) -> None:
        """Forget the current contact and phase (call at the start of every episode)."""
        self._contact = None
        self._finishing = False

    def _block_done(self, state: np.ndarray, goal: np.ndarray) -> bool:
        f = REOPEN_FACTOR if self._finishing else 1.0
        return (
            P.block_error(state, goal) < self.block_tolerance * f
            and P.angle_error(state, goal) < self.angle_tolerance * f
        )

    def clean_action(self, state: Any, goal_state: Any) -> np.ndarray:
        """The noise-free action for this step (updates the expert's contact and phase)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        g = np.asarray(goal_state, dtype=np.float64).reshape(-1)
        agent = s[P.AGENT_POS]
        vel = s[P.AGENT_VEL]
        pose = P.block_pose(s)
        p_local = P.to_local(pose, agent)
        valid = _in_box_local(pose, NODES)
        paths = _paths_from(p_local, valid)
        self._finishing = self._block_done(s, g)
        if self._finishing:
            self._contact = None
            target_local = P.to_local(pose, g[P.AGENT_POS])
            _, first, final = _plan(paths, p_local, target_local)
            return self._go(agent, vel, P.to_world(pose, first), final)
        return self._push_action(s, g, agent, vel, pose, p_local, paths)

    def _go(self, agent, vel, waypoint, final) -> np.ndarray:
        return _command(agent, vel, waypoint, final, self.arrive_steps)

    def _push_action(self, s, g, agent, vel, pose, p_local, paths) -> np.ndarray:
        e_p, e_a = block_errors(s, g)
        e_local = P.to_local(np.array([0.0, 0.0, pose[2]]), e_p)  # error in the body frame
        err = np.array([e_local[0], e_local[1], self.rotation_scale * e_a])
        twist = np.column_stack([PUSH_TRANSLATION, self.rotation_scale * PUSH_ROTATION])
        norm_e = float(np.linalg.norm(err))
        tn = np.linalg.norm(twist, axis=1)
        dot = twist @ err
        cos = dot / (tn * norm_e + 1e-12)
        reduction = norm_e * (1.0 - np.sqrt(np.clip(1.0 - cos**2, 0.0, 1.0)))
        pre, pre_ok, moved = _pre_points(pose)
        ok = _in_box_local(pose, TOUCH) & pre_ok
        # Travel to each pre-push point (straight, or around the block).
        start = paths.start
        k = len(PRE)
        direct = segments_clear(np.repeat(start[None, :], k, 0), pre)
        d_direct = np.where(direct, np.linalg.norm(pre - start, axis=1), np.inf)
        leg = np.linalg.norm(NODES[:, None, :] - pre[None, :, :], axis=-1)
        via = np.where(NODE_TO_PRE, paths.to_node[:, None] + leg, np.inf).min(axis=0)
        travel = paths.lead + np.minimum(d_direct, via)
        for i in np.flatnonzero(moved & ok):  # squeezed by a wall: plan those one by one
            travel[i] = _plan(paths, p_local, pre[i])[0]
        here = self._at_contacts(p_local)
        travel = np.where(here, 0.0, travel)  # already on the approach line
        # Score: error removed per px of pusher motion (travel, the push, a fixed overhead).
        push_len = np.clip(dot / tn**2, 0.0, None)
        cost = np.where(np.isfinite(travel), travel, 0.0) + push_len + self.push_overhead
        reachable = ok & np.isfinite(travel)
        score = np.full(k, -np.inf)
        for min_cos in (MIN_COS, RELAXED_COS):  # relax only if nothing aligns well enough
            usable = reachable & (cos >= min_cos)
            score = np.where(usable, reduction / cost, -np.inf)
            if usable.any():
                break
        best = int(np.argmax(score))
        cur = self._contact
        keep = (
            cur is not None
            and np.isfinite(score[cur])
            and cos[cur] >= KEEP_COS
            and score[cur] >= KEEP_RATIO * score[best]
        )
        if not keep:
            if not np.isfinite(score[best]):
                # No push helps from anywhere reachable: walk to the goal position (noise and
                # the block's next pose open other contacts).
                self._contact = None
                _, first, final = _plan(paths, p_local, P.to_local(pose, g[P.AGENT_POS]))
                return self._go(agent, vel, P.to_world(pose, first), final)
            self._contact = best
        c = self._contact
        if here[c]:
            push = float(min(push_len[c], self.max_push))
            target = TOUCH[c] - CONTACT_NORMALS[c] * push
            return self._go(agent, vel, P.to_world(pose, target), True)
        via_ok = None if moved[c] else NODE_TO_PRE[:, c]
        _, first, final = _plan(paths, p_local, pre[c], via_ok)
        return self._go(agent, vel, P.to_world(pose, first), final)

    @staticmethod
    def _at_contacts(p_local: np.ndarray) -> np.ndarray:
        """Whether the agent sits on each contact's approach line (ready to push)."""
        rel = p_local[None, :] - CONTACT_POINTS
        h = np.einsum("ij,ij->i", rel, CONTACT_NORMALS)
        t = np.column_stack([-CONTACT_NORMALS[:, 1], CONTACT_NORMALS[:, 0]])
        lat = np.einsum("ij,ij->i", rel, t)
        return (np.abs(lat) < LATERAL_SLACK) & (h > _R - 9.0) & (h < _R + PRE_GAP + 3.0)

    def act(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray:
        """A noisy action in [-1, 1]^2 as float32 (the dtype stored in datasets)."""
        a = self.clean_action(state, goal_state)
        if self.noise_std > 0.0:
            a = a + rng.normal(0.0, self.noise_std, size=2)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def __call__(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray:
        return self.act(state, goal_state, rng)


@dataclass
class ExpertEpisode:
    """One rollout: states has one more row than actions (the final state has no action)."""

    states: np.ndarray  # (T + 1, STATE_DIM) float64, float32-exact
    actions: np.ndarray  # (T, 2) float32
    target: np.ndarray  # (STATE_DIM,) float64: the goal state
    success: bool

    @property
    def num_actions(self) -> int:
        return int(self.actions.shape[0])


def rollout(
    start: Any,
    target: Any,
    rng: np.random.Generator,
    expert: PushTExpert | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    protocol: str = "official",
) -> ExpertEpisode:
    """Run the expert from `start` until `protocol`'s predicate holds or `max_steps` actions.

    Uses the task's own `move`, so the states are exactly those `PushTEnv.step` produces."""
    expert = expert or PushTExpert()
    expert.reset()
    state = P.quantize(start)
    goal = P.quantize(target)
    states = [state]
    actions: list[np.ndarray] = []
    reached = P.success(state, goal, protocol)
    while not reached and len(actions) < max_steps:
        a = expert.act(state, goal, rng)
        state = P.move(state, a)
        actions.append(a)
        states.append(state)
        reached = P.success(state, goal, protocol)
    return ExpertEpisode(
        states=np.stack(states),
        actions=np.stack(actions) if actions else np.zeros((0, 2), np.float32),
        target=goal,
        success=bool(reached),
    )


def sample_task(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal state, both at rest: block poses with a uniform angle and every T
    corner 40 px inside the walls, agents uniform over the free box at least 10 px from
    their T. The goal is redrawn while the pair is already solved (official)."""
    start = P.sample_state(rng)
    while True:
        goal = P.sample_state(rng)
        if not P.success(start, goal):
            return start, goal


def measure(
    episodes: int = 200,
    noise_std: float = DEFAULT_NOISE_STD,
    max_steps: int = DEFAULT_MAX_STEPS,
    seed: int = 0,
) -> dict[str, float]:
    """The expert's own success at the goals it is given, over `sample_task` pairs.

    Episode e draws its pair and its noise from default_rng([seed, 0, e]), the stream the
    data generator gives episode e."""
    expert = PushTExpert(noise_std=noise_std)
    ok, rows = [], []
    for ep in range(episodes):
        rng = np.random.default_rng([seed, 0, ep])
        start, goal = sample_task(rng)
        roll = rollout(start, goal, rng, expert, max_steps)
        ok.append(roll.success)
        rows.append(roll.states.shape[0])
    rows_arr = np.asarray(rows)
    return {
        "episodes": float(episodes),
        "noise_std": float(noise_std),
        "success": float(np.mean(ok)),
        "mean_rows": float(rows_arr.mean()),
        "share_rows_ge_26": float(np.mean(rows_arr >= 26)),
    }


if __name__ == "__main__":
    import argparse
    import time

    parser = argparse.ArgumentParser(description="Measure the PushT expert's success rate.")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--noise", type=float, nargs="+", default=[DEFAULT_NOISE_STD])
    parser.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for noise in args.noise:
        t0 = time.perf_counter()
        m = measure(args.episodes, noise, args.max_steps, args.seed)
        print(
            f"noise {noise:.2f}: success {100 * m['success']:.1f} % over {args.episodes} "
            f"episodes, mean rows {m['mean_rows']:.1f}, >= 26 rows "
            f"{100 * m['share_rows_ge_26']:.0f} % ({time.perf_counter() - t0:.1f} s)"
        )
