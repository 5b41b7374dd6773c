"""TwoRoom: a disk agent in a 224 px world split by a wall with one door (NOTES sec. 5).

The task is rebuilt here with numpy only, so that the dynamics, the success predicate and the
renderer are pure functions of a 2-D state. Three choices carry the rest of the project:

* Continuous collision. The historical runtime checked only the end of each move, so an agent
  could step through the wall. Here every move is cut into sub-moves of at most 1 px per axis
  and each axis-aligned sub-move is clamped *exactly* at the first contact with the obstacles
  expanded by the agent radius (the Minkowski sum of a rectangle and a disk is a rounded
  rectangle, whose cross-section along any axis-aligned line is one interval that we can
  compute in closed form). Every point of the resulting staircase path is therefore free, so
  no sequence of actions can cross the wall outside the door or leave the room, and a blocked
  axis does not block the other one: the agent slides along walls instead of sticking.
* float32 states. After every step the state is rounded to the nearest float32 value (and
  kept in float64). A dataset stores states as float32, so restoring a stored row reproduces
  the simulator state exactly, replaying stored actions reproduces the following rows, and a
  re-rendered row equals its stored frame byte for byte. Rounding can put the disk up to
  ~1e-5 px into an obstacle; the collision code treats such a state as touching the surface.
* Deterministic rendering. The static background is the exact area coverage of the walls per
  pixel, computed once per resolution; the agent disk is supersampled on a fixed grid and
  blended with integer arithmetic, so a frame depends on nothing but the state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# --- Geometry (world pixels; x to the right, y downwards as in the image) -------------------
WORLD_SIZE = 224.0
BORDER = 14.0
WALL_X = 112.0
WALL_THICKNESS = 10.0
WALL_HALF = WALL_THICKNESS / 2.0
WALL_X_MIN = WALL_X - WALL_HALF  # 107
WALL_X_MAX = WALL_X + WALL_HALF  # 117
DOOR_Y = 49.0
DOOR_HALF = 14.0
DOOR_Y_MIN = DOOR_Y - DOOR_HALF  # 35: the gap in the wall is y in [35, 63]
DOOR_Y_MAX = DOOR_Y + DOOR_HALF  # 63
AGENT_RADIUS = 7.0
SPEED = 5.0
SUCCESS_RADIUS = 16.0

# Range of the agent's centre: the disk may touch but not overlap the border band.
FREE_MIN = BORDER + AGENT_RADIUS  # 21
FREE_MAX = WORLD_SIZE - BORDER - AGENT_RADIUS  # 203
# While the disk overlaps the wall's x-band its centre must keep y in this range (42..56).
PASSAGE_Y_MIN = DOOR_Y_MIN + AGENT_RADIUS
PASSAGE_Y_MAX = DOOR_Y_MAX - AGENT_RADIUS

# Sub-moves per step: |a| <= 1 per axis, so each axis moves at most SPEED / SUBSTEPS = 1 px.
SUBSTEPS = 5
# A state may penetrate an obstacle by at most this much (float32 rounding is ~1e-5 px).
PENETRATION_TOL = 1e-3

PROTOCOLS: tuple[str, ...] = ("official", "moderate", "strict")
STRICT_RADIUS = 8.0
# Consecutive successful steps a protocol asks for (the evaluator counts them).
HOLDS: dict[str, int] = {"official": 1, "moderate": 1, "strict": 1}

# --- Colours (RGB) ------------------------------------------------------------------------
FLOOR_RGB = (235, 235, 235)
WALL_RGB = (60, 60, 60)
AGENT_RGB = (220, 40, 40)
AA_SAMPLES = 8  # the agent is supersampled on an 8x8 grid per pixel (65 coverage levels)

_INF = math.inf


def quantize(state: Any) -> np.ndarray:
    """Round a state to float32 precision and return it as float64 of shape (2,).

    Why: the dataset stores float32; keeping the live state on the float32 grid makes stored
    rows exact simulator states."""
    arr = np.asarray(state, dtype=np.float64).reshape(-1)
    if arr.shape != (2,):
        raise ValueError(f"a TwoRoom state is (x, y); got shape {np.shape(state)}")
    return arr.astype(np.float32).astype(np.float64)


def room_of(x: float) -> int:
    """Which room a centre x lies in: 0 left of the wall centre line, 1 right of it."""
    return 0 if x < WALL_X else 1


# --- Collision ------------------------------------------------------------------------------
def _wall_x_intervals(y: float) -> list[tuple[float, float]]:
    """Open x-intervals blocked for the centre on the horizontal line at height y.

    The two wall pieces are [107, 117] x (-inf, 35] and [107, 117] x [63, inf); expanded by the
    radius each is a rounded rectangle, whose horizontal cross-section is one interval."""
    out = []
    for depth in (y - DOOR_Y_MIN, DOOR_Y_MAX - y):  # distance past the piece's door-side end
        if depth <= 0.0:
            half = WALL_HALF + AGENT_RADIUS
        elif depth < AGENT_RADIUS:
            half = WALL_HALF + math.sqrt(AGENT_RADIUS * AGENT_RADIUS - depth * depth)
        else:
            continue
        out.append((WALL_X - half, WALL_X + half))
    return out


def _wall_y_intervals(x: float) -> list[tuple[float, float]]:
    """Open y-intervals blocked for the centre on the vertical line at abscissa x."""
    gap = abs(x - WALL_X) - WALL_HALF  # distance from the wall's x-band
    if gap <= 0.0:
        reach = AGENT_RADIUS
    elif gap < AGENT_RADIUS:
        reach = math.sqrt(AGENT_RADIUS * AGENT_RADIUS - gap * gap)
    else:
        return []
    return [(-_INF, DOOR_Y_MIN + reach), (DOOR_Y_MAX - reach, _INF)]


def _slide(p0: float, d: float, blocked: list[tuple[float, float]]) -> float:
    """Move a coordinate from p0 by d, stopping exactly at the first blocked interval.

    A start a hair inside an interval (float32 rounding) counts as touching the nearer
    surface: moving deeper is stopped at that surface, moving out is free."""
    if d == 0.0:
        return p0
    p1 = p0 + d
    for lo, hi in blocked:
        inside = lo < p0 < hi
        if d > 0.0:
            if lo < p1 and (p0 <= lo or (inside and p0 - lo <= hi - p0)):
                p1 = min(p1, lo)
        elif hi > p1 and (p0 >= hi or (inside and hi - p0 <= p0 - lo)):
            p1 = max(p1, hi)
    return min(max(p1, FREE_MIN), FREE_MAX)


def move(state: Any, action: Any) -> np.ndarray:
    """One environment step of the dynamics: pos += clip(a, -1, 1) * SPEED, with collisions.

    The action is first cast to float32 (the dataset's dtype) so replaying stored actions
    reproduces stored states. Returns the new float32-exact state as float64 (2,)."""
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"a TwoRoom action is 2-D; got shape {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"TwoRoom action must be finite, got {a.tolist()}")
    a = np.clip(a, -1.0, 1.0).astype(np.float64)
    dx, dy = (a * (SPEED / SUBSTEPS)).tolist()
    x, y = (float(v) for v in np.asarray(state, dtype=np.float64).reshape(2))
    for _ in range(SUBSTEPS):
        x = _slide(x, dx, _wall_x_intervals(y))
        y = _slide(y, dy, _wall_y_intervals(x))
    return quantize((x, y))


def penetration(state: Any) -> float:
    """How deep (px) the agent disk overlaps the border band or the wall; <= 0 means free."""
    x, y = (float(v) for v in np.asarray(state, dtype=np.float64).reshape(2))
    depth = max(FREE_MIN - x, x - FREE_MAX, FREE_MIN - y, y - FREE_MAX)
    # Distance from the centre to each wall piece (a rectangle), then overlap = r - distance.
    ddx = max(abs(x - WALL_X) - WALL_HALF, 0.0)
    for ddy in (max(y - DOOR_Y_MIN, 0.0), max(DOOR_Y_MAX - y, 0.0)):
        depth = max(depth, AGENT_RADIUS - math.hypot(ddx, ddy))
    return depth


def is_free(state: Any, tol: float = PENETRATION_TOL) -> bool:
    """True when the agent disk at `state` overlaps no obstacle by more than `tol` px."""
    return penetration(state) <= tol


def sample_free_state(rng: np.random.Generator) -> np.ndarray:
    """A state drawn uniformly over the free area (both rooms and the doorway), by rejection."""
    while True:
        s = quantize(rng.uniform(FREE_MIN, FREE_MAX, size=2))
        if penetration(s) <= 0.0:
            return s


# --- Success ---------------------------------------------------------------------------------
def success(state: Any, goal_state: Any, protocol: str = "official") -> bool:
    """Whether `state` solves the goal under `protocol` (one step; holds are counted by the
    evaluator, initially solved pairs are removed when the pairs are drawn).

    - "official": the historical predicate, centre distance < 16 px.
    - "moderate" (CLEAR): the same endpoint test; what changes is the motion (continuous
      swept-disk collision, which this simulator always uses) and the pairs (clean
      cross-room pairs, `pair_ok`).
    - "strict" (CLEAR): goal-side arrival (the agent is in the goal's room, which with swept
      collision means it crossed by the doorway) and an endpoint < 8 px."""
    if protocol in ("official", "moderate"):
        return distance(state, goal_state) < SUCCESS_RADIUS
    if protocol == "strict":
        s = np.asarray(state, dtype=np.float64).reshape(2)
        g = np.asarray(goal_state, dtype=np.float64).reshape(2)
        return room_of(s[0]) == room_of(g[0]) and distance(s, g) < STRICT_RADIUS
    raise ValueError(f"unknown TwoRoom protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}")


def pair_ok(start: Any, goal: Any, protocol: str) -> bool:
    """Whether a (start, goal) pair may be drawn for `protocol`: any pair for "official"
    (initially solved ones included, the known defect); for the CLEAR protocols a clean
    cross-room pair that is not solved at the start."""
    if protocol == "official":
        return True
    s = np.asarray(start, dtype=np.float64).reshape(2)
    g = np.asarray(goal, dtype=np.float64).reshape(2)
    return room_of(s[0]) != room_of(g[0]) and not success(s, g, protocol)


def distance(state: Any, goal_state: Any, protocol: str = "official") -> float:
    """Euclidean distance between agent centres (px), the same under every protocol."""
    s = np.asarray(state, dtype=np.float64).reshape(2)
    g = np.asarray(goal_state, dtype=np.float64).reshape(2)
    return float(math.hypot(s[0] - g[0], s[1] - g[1]))


# --- Rendering -------------------------------------------------------------------------------
def _axis_overlap(edges: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Length of [lo, hi] inside each pixel [edges[i], edges[i+1]] (world units)."""
    return np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)


_BACKGROUNDS: dict[int, np.ndarray] = {}


def background(resolution: int) -> np.ndarray:
    """The static scene (floor, border, wall with its door) at `resolution`, cached.

    Each pixel mixes floor and wall colours by the exact floor area it covers, so thin walls
    stay visible at 32 px. Returned read-only; callers copy before drawing."""
    cached = _BACKGROUNDS.get(resolution)
    if cached is not None:
        return cached
    if resolution < 8:
        raise ValueError(f"resolution must be >= 8, got {resolution}")
    edges = np.linspace(0.0, WORLD_SIZE, resolution + 1)
    lo, hi = BORDER, WORLD_SIZE - BORDER
    inner = np.outer(_axis_overlap(edges, lo, hi), _axis_overlap(edges, lo, hi))  # rows = y
    wall_x = _axis_overlap(edges, WALL_X_MIN, WALL_X_MAX)
    upper = np.outer(_axis_overlap(edges, lo, DOOR_Y_MIN), wall_x)
    lower = np.outer(_axis_overlap(edges, DOOR_Y_MAX, hi), wall_x)
    pixel_area = (WORLD_SIZE / resolution) ** 2
    floor = np.clip((inner - upper - lower) / pixel_area, 0.0, 1.0)[..., None]
    img = floor * np.array(FLOOR_RGB, np.float64) + (1.0 - floor) * np.array(WALL_RGB)
    out = np.rint(img).astype(np.uint8)
    out.setflags(write=False)
    _BACKGROUNDS[resolution] = out
    return out


def render_states(states: Any, resolution: int) -> np.ndarray:
    """Render a batch of states (N, 2) to uint8 frames (N, R, R, 3).

    Only a small window around each agent is touched: the disk coverage is counted on an
    8x8 sample grid per pixel and blended with integers, so frames are exact functions of
    the (float32-rounded) states, whatever the batch size."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, 2).astype(np.float32)
    s = s.astype(np.float64)
    n = s.shape[0]
    bg = background(resolution)
    frames = np.broadcast_to(bg, (n, *bg.shape)).copy()
    if n == 0:
        return frames
    scale = WORLD_SIZE / resolution  # world units per pixel
    win = min(int(math.ceil(2.0 * AGENT_RADIUS / scale)) + 2, resolution)
    # Window origin per state, clamped so the window stays on the canvas.
    start = np.floor((s - AGENT_RADIUS) / scale).astype(np.int64)
    start = np.clip(start, 0, resolution - win)  # (n, 2) as (col, row)
    offs = (np.arange(AA_SAMPLES, dtype=np.float64) + 0.5) / AA_SAMPLES
    local = (np.arange(win, dtype=np.float64)[:, None] + offs[None, :]).reshape(-1)  # win*S
    # Sample coordinates in world units: (n, win*S) for x and for y.
    sx = (start[:, 0:1] + local[None, :]) * scale - s[:, 0:1]
    sy = (start[:, 1:2] + local[None, :]) * scale - s[:, 1:2]
    inside = (sy[:, :, None] ** 2 + sx[:, None, :] ** 2) < AGENT_RADIUS * AGENT_RADIUS
    cover = inside.reshape(n, win, AA_SAMPLES, win, AA_SAMPLES).sum(axis=(2, 4))  # (n, w, w)
    total = AA_SAMPLES * AA_SAMPLES
    rows = start[:, 1:2, None] + np.arange(win)[None, :, None]
    cols = start[:, 0:1, None] + np.arange(win)[None, None, :]
    idx = np.arange(n)[:, None, None]
    patch = frames[idx, rows, cols].astype(np.int32)  # (n, w, w, 3)
    c = cover[..., None].astype(np.int32)
    agent = np.array(AGENT_RGB, dtype=np.int32)
    blended = (patch * (total - c) + agent * c + total // 2) // total
    frames[idx, rows, cols] = blended.astype(np.uint8)
    return frames


def render_state(state: Any, resolution: int) -> np.ndarray:
    """Render one state to a uint8 (R, R, 3) frame (the goal image is rendered this way)."""
    return render_states(np.asarray(state, dtype=np.float64).reshape(1, 2), resolution)[0]
