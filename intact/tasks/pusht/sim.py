"""PushT: a kinematic disk pushes a T-shaped block to a goal pose (NOTES sec. 5), on pymunk 7.

The public `gym-pusht` needs pymunk < 7, so the task is rebuilt here on pymunk directly, with
the public geometry and dynamics and three choices of our own that the rest of the project
relies on:

* One env step is a pure function of a flat state. `move(state, action)` builds a fresh
  pymunk space from the state, runs the 10 physics substeps and reads the state back, so no
  hidden solver memory (cached contact impulses, broad-phase order) survives between steps.
  Restoring any stored row and stepping therefore gives exactly what the original run gave.
* float32 states. After every step the state is rounded to float32 (kept as float64) and the
  block angle is wrapped to [-pi, pi). Datasets store float32, so a stored row *is* a
  simulator state: restoring it reproduces the next rows and its frame byte for byte.
* Deterministic raster rendering with numpy (no pygame, no window): the walls are drawn from
  their exact pixel coverage, the T and the disk are supersampled on a fixed grid per pixel
  and blended with integer arithmetic. The goal pose is *not* drawn: a goal image is the
  rendering of the goal state itself (`render_state(goal_state)`).

Geometry and dynamics (world units are the public 512 px canvas; x right, y down):

* Walls: the public task's four segments of radius 2 through (5, 5), (506, 5), (506, 506),
  (5, 506), so the free floor is [7, 504]^2; they are drawn as that 4 px frame but collide
  as 100 px thick static boxes with the same inner faces (same contacts, and a T pressed
  hard into a wall cannot come out on the far side of a 4 px segment).
* Agent: a kinematic disk of radius 15. Each substep sets its velocity from a PD controller,
  v += (kp (target - p) - kv v) dt with kp = 100, kv = 20, dt = 0.01, 10 substeps per env
  step (10 Hz control). The action is relative: target = p + 100 a, a clipped to [-1, 1]^2.
  A kinematic body ignores the walls, so (our addition) the target is clipped to the disk's
  free box [22, 489]^2 and each substep's velocity is limited so the disk ends the substep
  inside it: the agent never leaves the world, whatever the actions.
* Squeezing (our addition). A kinematic pusher has infinite mass, so in the public task a T
  pressed against a wall is squeezed into or through it. After every substep a T corner
  more than `WALL_TOLERANCE` (1 px) inside a wall is translated back out, and a disk more
  than `MAX_PENETRATION` (8 px) inside the T is moved back along the contact normal (free
  pushes rarely go that deep: with pymunk's slow penetration bias at dt = 0.01, 99.9 % of
  the substeps of random pushes were under ~6 px). The T never leaves the floor; a pusher
  driving a T into a wall corner can still end a step deeper in the T (3 steps in 36,000
  of a random pusher aimed at the T half the time).
* Block: the public T, two rectangles in the body frame: the bar [-60, 60] x [0, 30] and the
  stem [-15, 15] x [30, 120] (bar 120 x 30, stem 30 x 90). The body origin, whose world
  position is the state's block (x, y), is the centre of the bar's top edge; the centre of
  gravity is (0, 45) in the body frame, mass 1 and moment of inertia 3000, all as in the
  public task (its moment is twice the bar's moment about the origin; we keep that value
  so the pushes respond the same way).
* Floor friction: as in the public task, `space.damping = 0`. pymunk multiplies every body's
  velocity by damping**dt before each contact solve, so the block loses all its momentum at
  every substep and moves only while it is pushed (a quasi-static floor with infinite
  friction and no pivot joint). Contacts are frictionless and inelastic (pymunk's defaults,
  which the public task keeps: its `body.friction = 1` sets no shape's friction).

State (float64, float32-exact), `STATE_DIM` = 10:
[agent x, agent y, agent vx, agent vy, block x, block y, block angle, block vx, block vy,
block angular velocity]. The block's velocities are those pymunk left after the last contact
solve (zero unless the agent was pushing at the end of the step); they move the block during
the first substep of the next step, so they are part of the state. A 7-element state (no
block velocity) is accepted and means a block at rest. `to_lewm_state` / `from_lewm_state`
convert from and to the public LeWM order [agent xy, block xy, angle, agent vxy].

Success predicates, evaluated per step (`success(state, goal_state, protocol)`):

* "official" (LeWM, first hit): ||(agent xy, block xy) - goal's|| < 20 px and the block
  angle error, wrapped to [-pi, pi], < pi / 9.
* "moderate" (CLEAR-LeWM v0.5.1 Moderate): the same per-step predicate. NOTES sec. 5 lists
  Moderate's corrections as evaluator-side (drop initially solved pairs, sample episodes
  uniformly) and names no PushT-specific change; the CLEAR contract in the paper reads
  "released pusher + T position < 20 px and T angle < 20 deg; first hit", i.e. it keeps the
  full pusher-object goal. The solved pairs are dropped when pairs are drawn (`pair_ok`).
* "strict" (CLEAR Strict): the T object only, block position error < 10 px and angle error
  < 10 deg, to be held for `HOLDS["strict"]` = 3 consecutive steps; the env counts
  the hold in `info["hold"]` and terminates when it is reached, but the evaluator decides.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pymunk

# --- Geometry and dynamics (world units = the public 512 px canvas) ----------------------
WORLD_SIZE = 512.0
WALL_LO = 5.0  # wall segment centre lines (public layout)
WALL_HI = 506.0
WALL_RADIUS = 2.0
FLOOR_MIN = WALL_LO + WALL_RADIUS  # 7: inner faces of the walls
FLOOR_MAX = WALL_HI - WALL_RADIUS  # 504
AGENT_RADIUS = 15.0
AGENT_MIN = FLOOR_MIN + AGENT_RADIUS  # 22: the disk centre's free box
AGENT_MAX = FLOOR_MAX - AGENT_RADIUS  # 489
WALL_DEPTH = 100.0  # the walls collide as static boxes this thick (see `_build_space`)
# The agent may sink at most this deep (px) into the T: deeper, it is held back (a block
# pressed against a wall stops the pusher instead of being squeezed through the wall).
MAX_PENETRATION = 8.0
# A T corner may sink at most this deep (px) into a wall before it is moved back out.
WALL_TOLERANCE = 1.0

KP = 100.0
KV = 20.0
DT = 0.01
SUBSTEPS = 10
ACTION_SCALE = 100.0

# The T in its body frame, as (x_min, y_min, x_max, y_max) rectangles: bar, then stem.
BAR = (-60.0, 0.0, 60.0, 30.0)
STEM = (-15.0, 30.0, 15.0, 120.0)
T_RECTS: tuple[tuple[float, float, float, float], ...] = (BAR, STEM)
T_COG = (0.0, 45.0)
T_MASS = 1.0
T_MOMENT = 3000.0
# Outline of the T (body frame): 8 corners, counter-clockwise in (x, y), i.e. clockwise
# on the y-down screen.
T_OUTLINE = np.array(
    [
        [-60.0, 0.0],
        [60.0, 0.0],
        [60.0, 30.0],
        [15.0, 30.0],
        [15.0, 120.0],
        [-15.0, 120.0],
        [-15.0, 30.0],
        [-60.0, 30.0],
    ]
)

# --- State layout ----------------------------------------------------------------------------
STATE_DIM = 10
AGENT_POS = slice(0, 2)
AGENT_VEL = slice(2, 4)
BLOCK_POS = slice(4, 6)
BLOCK_ANGLE = 6
BLOCK_VEL = slice(7, 9)
BLOCK_ANGVEL = 9
PI32 = float(np.float32(math.pi))  # the float32 angle range is [-PI32, PI32)

# --- Success ---------------------------------------------------------------------------------
SUCCESS_RADIUS = 20.0
SUCCESS_ANGLE = math.pi / 9.0
STRICT_RADIUS = 10.0
STRICT_ANGLE = math.radians(10.0)
PROTOCOLS: tuple[str, ...] = ("official", "moderate", "strict")
# Consecutive successful steps each protocol asks for (the evaluator applies it).
HOLDS: dict[str, int] = {"official": 1, "moderate": 1, "strict": 3}

# --- Sampling --------------------------------------------------------------------------------
BLOCK_MARGIN = 40.0  # sampled T corners keep this far from the walls (room for the disk)
AGENT_GAP = 10.0  # a sampled agent disk keeps this far from the T

# --- Colours (RGB, the public palette) -------------------------------------------------------
FLOOR_RGB = (255, 255, 255)
WALL_RGB = (211, 211, 211)  # LightGray
BLOCK_RGB = (119, 136, 153)  # LightSlateGray
AGENT_RGB = (65, 105, 225)  # RoyalBlue


# --- State helpers ---------------------------------------------------------------------------
def wrap_angle(angle: float) -> float:
    """An angle difference wrapped to [-pi, pi]."""
    return float(math.remainder(float(angle), 2.0 * math.pi))


def _canonical_angle(angle: float) -> float:
    """The float32 angle in [-PI32, PI32) that equals `angle` modulo 2 pi (idempotent)."""
    a = float(np.float32(angle))
    for _ in range(4):
        if -PI32 <= a < PI32:
            return a
        a = float(np.float32(math.remainder(a, 2.0 * math.pi)))
        if a >= PI32:
            a = float(np.float32(a - 2.0 * math.pi))
    raise ValueError(f"cannot wrap the angle {angle!r}")


def quantize(state: Any) -> np.ndarray:
    """The canonical state: float32-exact float64 (STATE_DIM,), angle wrapped to [-pi, pi).

    Accepts a 7-element state (block at rest) too. Why: datasets store float32, so keeping
    the live state on the float32 grid makes every stored row an exact simulator state."""
    arr = np.asarray(state, dtype=np.float64).reshape(-1)
    if arr.shape == (7,):
        arr = np.concatenate([arr, np.zeros(3)])
    if arr.shape != (STATE_DIM,):
        raise ValueError(
            f"a PushT state has {STATE_DIM} (or 7) elements; got shape {np.shape(state)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"a PushT state must be finite, got {arr.tolist()}")
    out = arr.astype(np.float32).astype(np.float64)
    out[BLOCK_ANGLE] = _canonical_angle(arr[BLOCK_ANGLE])
    return out


def make_state(
    agent_xy: Any,
    block_pose: Any,
    agent_vel: Any = (0.0, 0.0),
    block_vel: Any = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Assemble a canonical state from its parts: block_pose = (x, y, angle)."""
    return quantize(
        np.concatenate(
            [
                np.asarray(agent_xy, np.float64).reshape(2),
                np.asarray(agent_vel, np.float64).reshape(2),
                np.asarray(block_pose, np.float64).reshape(3),
                np.asarray(block_vel, np.float64).reshape(3),
            ]
        )
    )


def to_lewm_state(state: Any) -> np.ndarray:
    """The public LeWM order: [agent x, y, block x, y, angle in [0, 2 pi), agent vx, vy]."""
    s = quantize(state)
    angle = s[BLOCK_ANGLE] % (2.0 * math.pi)
    return np.concatenate([s[AGENT_POS], s[BLOCK_POS], [angle], s[AGENT_VEL]])


def from_lewm_state(lewm: Any) -> np.ndarray:
    """A canonical state from the public LeWM order (block at rest; 5 elements: agent at rest)."""
    v = np.asarray(lewm, dtype=np.float64).reshape(-1)
    if v.shape not in ((5,), (7,)):
        raise ValueError(f"a LeWM PushT state has 5 or 7 elements; got shape {np.shape(lewm)}")
    agent_vel = v[5:7] if v.shape == (7,) else np.zeros(2)
    return make_state(v[0:2], v[2:5], agent_vel)


def block_pose(state: Any) -> np.ndarray:
    """(x, y, angle) of the block's body origin (the centre of the bar's top edge)."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    return np.array([s[4], s[5], s[6]], dtype=np.float64)


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def to_world(pose: Any, local: Any) -> np.ndarray:
    """Body-frame points (..., 2) of a block at pose (x, y, angle) in world coordinates."""
    x, y, a = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    return np.asarray(local, dtype=np.float64) @ _rotation(a).T + np.array([x, y])


def to_local(pose: Any, world: Any) -> np.ndarray:
    """World points (..., 2) in the body frame of a block at pose (x, y, angle)."""
    x, y, a = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    return (np.asarray(world, dtype=np.float64) - np.array([x, y])) @ _rotation(a)


def block_cog(state: Any) -> np.ndarray:
    """World position of the block's centre of gravity."""
    return to_world(block_pose(state), np.array(T_COG))


def block_corners(state: Any) -> np.ndarray:
    """World coordinates (8, 2) of the T's outline corners."""
    return to_world(block_pose(state), T_OUTLINE)


def distance_to_t(local_points: Any) -> np.ndarray:
    """Euclidean distance from body-frame points (..., 2) to the T (0 inside it)."""
    p = np.asarray(local_points, dtype=np.float64)
    best = None
    for x0, y0, x1, y1 in T_RECTS:
        dx = np.maximum(np.maximum(x0 - p[..., 0], p[..., 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[..., 1], p[..., 1] - y1), 0.0)
        d = np.hypot(dx, dy)
        best = d if best is None else np.minimum(best, d)
    return best


def agent_gap(state: Any) -> float:
    """Distance between the agent disk and the T (negative when they overlap)."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    local = to_local(block_pose(s), s[AGENT_POS])
    return float(distance_to_t(local)) - AGENT_RADIUS


def block_in_world(state: Any, margin: float = 0.0) -> bool:
    """Whether every corner of the T lies at least `margin` inside the walls' inner faces."""
    c = block_corners(state)
    return bool(np.all(c >= FLOOR_MIN + margin) and np.all(c <= FLOOR_MAX - margin))


def agent_in_world(state: Any, tol: float = 1e-3) -> bool:
    """Whether the agent disk lies inside the walls (up to `tol` px)."""
    p = np.asarray(state, dtype=np.float64).reshape(-1)[AGENT_POS]
    return bool(np.all(p >= AGENT_MIN - tol) and np.all(p <= AGENT_MAX + tol))


def sample_block_pose(rng: np.random.Generator, margin: float = BLOCK_MARGIN) -> np.ndarray:
    """A block pose (x, y, angle) with a uniform angle and every T corner `margin` px inside
    the walls, drawn by rejection (float32-exact)."""
    while True:
        angle = rng.uniform(-math.pi, math.pi)
        xy = rng.uniform(FLOOR_MIN, FLOOR_MAX, size=2)
        pose = make_state((AGENT_MIN, AGENT_MIN), (xy[0], xy[1], angle))
        if block_in_world(pose, margin):
            return block_pose(pose)


def sample_agent(
    rng: np.random.Generator, pose: Any, gap: float = AGENT_GAP, max_distance: float | None = None
) -> np.ndarray:
    """An agent position uniform over the free box, at least `gap` px from the T at `pose`
    (and, if given, at most `max_distance` px from it)."""
    while True:
        xy = rng.uniform(AGENT_MIN, AGENT_MAX, size=2)
        d = float(distance_to_t(to_local(pose, xy))) - AGENT_RADIUS
        if d >= gap and (max_distance is None or d <= max_distance):
            return make_state(xy, pose)[AGENT_POS]


def sample_state(rng: np.random.Generator) -> np.ndarray:
    """A state at rest: a sampled block pose and an agent clear of it."""
    pose = sample_block_pose(rng)
    return make_state(sample_agent(rng, pose), pose)


# --- Dynamics --------------------------------------------------------------------------------
def _build_space(
    state: np.ndarray,
) -> tuple[pymunk.Space, pymunk.Body, pymunk.Body, list[pymunk.Poly]]:
    """A fresh pymunk space holding the walls, the agent and the block at `state`.

    The walls collide as static boxes whose inner faces are the public segments' faces (7 and
    504): the same contacts, but a block pushed hard into a wall cannot come out on the far
    side of a 4 px segment."""
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 0.0  # the public floor friction: no momentum survives a substep
    lo, hi, far = FLOOR_MIN, FLOOR_MAX, WALL_DEPTH
    boxes = (
        (-far, -far, lo, WORLD_SIZE + far),  # left
        (hi, -far, WORLD_SIZE + far, WORLD_SIZE + far),  # right
        (-far, -far, WORLD_SIZE + far, lo),  # top
        (-far, hi, WORLD_SIZE + far, WORLD_SIZE + far),  # bottom
    )
    walls = [
        pymunk.Poly(space.static_body, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
        for x0, y0, x1, y1 in boxes
    ]
    agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    agent.position = (float(state[0]), float(state[1]))
    agent.velocity = (float(state[2]), float(state[3]))
    disk = pymunk.Circle(agent, AGENT_RADIUS)
    block = pymunk.Body(T_MASS, T_MOMENT)
    shapes = [
        pymunk.Poly(block, [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]) for x0, y0, x1, y1 in T_RECTS
    ]
    block.center_of_gravity = T_COG
    # The angle first: setting it turns the body about its centre of gravity, which moves
    # the origin; setting the position afterwards puts the origin exactly at the state's xy.
    block.angle = float(state[BLOCK_ANGLE])
    block.position = (float(state[4]), float(state[5]))
    block.velocity = (float(state[7]), float(state[8]))
    block.angular_velocity = float(state[BLOCK_ANGVEL])
    space.add(*walls, agent, disk, block, *shapes)
    return space, agent, block, shapes


# The T's convex corners (body frame): the only ones that can reach into a wall first.
_CONVEX_CORNERS = tuple((float(x), float(y)) for x, y in T_OUTLINE[[0, 1, 2, 4, 5, 7]])


def _keep_in_floor(block: pymunk.Body, shapes: list[pymunk.Poly]) -> None:
    """Move the T back inside the walls if a corner sank deeper than WALL_TOLERANCE.

    The pusher is kinematic, so a T squeezed between it and a wall gets no support from the
    contact solver alone and would sink into the wall (our addition): the T is translated
    back out and loses the velocity component that drives it into the wall."""
    ox, oy = block.position
    c, s = math.cos(block.angle), math.sin(block.angle)
    xs = [ox + c * x - s * y for x, y in _CONVEX_CORNERS]
    ys = [oy + s * x + c * y for x, y in _CONVEX_CORNERS]
    lo, hi = FLOOR_MIN - WALL_TOLERANCE, FLOOR_MAX + WALL_TOLERANCE
    dx = max(lo - min(xs), 0.0) - max(max(xs) - hi, 0.0)
    dy = max(lo - min(ys), 0.0) - max(max(ys) - hi, 0.0)
    if dx == 0.0 and dy == 0.0:
        return
    block.position = (ox + dx, oy + dy)
    vx, vy = block.velocity
    if dx * vx < 0.0:
        vx = 0.0
    if dy * vy < 0.0:
        vy = 0.0
    block.velocity = (vx, vy)
    for shape in shapes:  # refresh the world-space vertices that point queries read
        shape.cache_bb()


def _hold_back(agent: pymunk.Body, shapes: list[pymunk.Poly]) -> None:
    """Cap the agent's penetration into the T at MAX_PENETRATION (our addition).

    A kinematic pusher has infinite mass: pressing the T against a wall would squeeze the T
    through it. Contacts of free pushes stay shallower (99.9 % under ~6 px), so this only
    acts on a blocked T: the disk is moved back along the contact normal and loses the
    velocity component that drives it in."""
    for _ in range(3):  # in the T's inner corners, backing out of one part may hit the other
        p = agent.position
        deepest, normal = MAX_PENETRATION, None
        for shape in shapes:
            q = shape.point_query(p)
            depth = AGENT_RADIUS - q.distance
            if depth > deepest:
                deepest, normal = depth, q.gradient
        if normal is None:
            return
        nx, ny = float(normal[0]), float(normal[1])
        excess = deepest - MAX_PENETRATION
        px = min(max(float(p[0]) + nx * excess, AGENT_MIN), AGENT_MAX)
        py = min(max(float(p[1]) + ny * excess, AGENT_MIN), AGENT_MAX)
        agent.position = (px, py)
        vx, vy = agent.velocity
        vn = vx * nx + vy * ny
        if vn < 0.0:
            agent.velocity = (vx - vn * nx, vy - vn * ny)


def _limit(v: float, p: float) -> float:
    """Limit a velocity component so the disk centre ends the substep inside the free box."""
    return min(max(v, (AGENT_MIN - p) / DT), (AGENT_MAX - p) / DT)


def check_action(action: Any) -> np.ndarray:
    """The action as float32 (2,), clipped to [-1, 1] (float32 is the dtype datasets store)."""
    a = np.asarray(action, dtype=np.float32).reshape(-1)
    if a.shape != (2,):
        raise ValueError(f"a PushT action is 2-D; got shape {np.shape(action)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"PushT action must be finite, got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


def move(state: Any, action: Any) -> np.ndarray:
    """One environment step: target = agent + 100 a, then 10 PD-driven physics substeps.

    A pure function of (state, action); returns the new canonical state (see `quantize`)."""
    s = quantize(state)
    a = check_action(action).astype(np.float64)
    space, agent, block, shapes = _build_space(s)
    tx = min(max(s[0] + ACTION_SCALE * a[0], AGENT_MIN), AGENT_MAX)
    ty = min(max(s[1] + ACTION_SCALE * a[1], AGENT_MIN), AGENT_MAX)
    for _ in range(SUBSTEPS):
        px, py = agent.position
        vx, vy = agent.velocity
        vx += (KP * (tx - px) - KV * vx) * DT
        vy += (KP * (ty - py) - KV * vy) * DT
        agent.velocity = (_limit(vx, px), _limit(vy, py))
        space.step(DT)
        _keep_in_floor(block, shapes)
        _hold_back(agent, shapes)
    px, py = agent.position
    vx, vy = agent.velocity
    bx, by = block.position
    bvx, bvy = block.velocity
    out = [
        min(max(px, AGENT_MIN), AGENT_MAX),
        min(max(py, AGENT_MIN), AGENT_MAX),
        vx,
        vy,
        bx,
        by,
        block.angle,
        bvx,
        bvy,
        block.angular_velocity,
    ]
    return quantize(out)


def rollout_states(state: Any, actions: Any) -> np.ndarray:
    """The states (T + 1, STATE_DIM) visited from `state` under `actions` (T, 2)."""
    s = quantize(state)
    out = [s]
    for a in np.asarray(actions, dtype=np.float32).reshape(-1, 2):
        s = move(s, a)
        out.append(s)
    return np.stack(out)


# --- Success ---------------------------------------------------------------------------------
def angle_error(state: Any, goal_state: Any) -> float:
    """|block angle - goal angle|, wrapped to [0, pi]."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    g = np.asarray(goal_state, dtype=np.float64).reshape(-1)
    return abs(wrap_angle(s[BLOCK_ANGLE] - g[BLOCK_ANGLE]))


def block_error(state: Any, goal_state: Any) -> float:
    """Distance (px) between the block's body origin and the goal's."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    g = np.asarray(goal_state, dtype=np.float64).reshape(-1)
    return float(math.hypot(s[4] - g[4], s[5] - g[5]))


def pose_error(state: Any, goal_state: Any) -> float:
    """Norm (px) of the (agent xy, block xy) difference: the official position term."""
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    g = np.asarray(goal_state, dtype=np.float64).reshape(-1)
    d = np.array([s[0] - g[0], s[1] - g[1], s[4] - g[4], s[5] - g[5]])
    return float(np.sqrt(np.dot(d, d)))


def _official(state: Any, goal_state: Any) -> bool:
    return (
        pose_error(state, goal_state) < SUCCESS_RADIUS
        and angle_error(state, goal_state) < SUCCESS_ANGLE
    )


def _strict(state: Any, goal_state: Any) -> bool:
    return (
        block_error(state, goal_state) < STRICT_RADIUS
        and angle_error(state, goal_state) < STRICT_ANGLE
    )


# Per-step predicates by protocol; Moderate's corrections are evaluator-side (see the header).
PREDICATES: dict[str, Callable[[Any, Any], bool]] = {
    "official": _official,
    "moderate": _official,
    "strict": _strict,
}
# The scalar progress measure (px) reported as info["distance"], by protocol.
DISTANCES: dict[str, Callable[[Any, Any], float]] = {
    "official": pose_error,
    "moderate": pose_error,
    "strict": block_error,
}


def _check_protocol(protocol: str) -> None:
    if protocol not in PREDICATES:
        raise ValueError(f"unknown PushT protocol {protocol!r}; allowed: {', '.join(PROTOCOLS)}")


def success(state: Any, goal_state: Any, protocol: str = "official") -> bool:
    """Whether `state` solves `goal_state` at this step under `protocol` (see the header;
    holds are counted by the evaluator, `HOLDS`)."""
    _check_protocol(protocol)
    return bool(PREDICATES[protocol](state, goal_state))


def pair_ok(start: Any, goal: Any, protocol: str) -> bool:
    """Whether a (start, goal) pair may be drawn for `protocol`: any pair for "official"
    (initially solved ones included, the known defect); for the CLEAR protocols only pairs
    that the protocol's predicate does not already solve at the start."""
    _check_protocol(protocol)
    if protocol == "official":
        return True
    return not success(start, goal, protocol)


def distance(state: Any, goal_state: Any, protocol: str = "official") -> float:
    """The protocol's position error in px: (agent, block) xy norm, or the block's for strict."""
    _check_protocol(protocol)
    return float(DISTANCES[protocol](state, goal_state))


# --- Rendering -------------------------------------------------------------------------------
def _axis_overlap(edges: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Length of [lo, hi] inside each pixel [edges[i], edges[i+1]] (world units)."""
    return np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)


_BACKGROUNDS: dict[int, np.ndarray] = {}


def background(resolution: int) -> np.ndarray:
    """The static scene (floor and walls) at `resolution`, cached and read-only.

    The walls are the frame between the squares [3, 508]^2 and [7, 504]^2; each pixel mixes
    the colours by the exact wall area it covers."""
    cached = _BACKGROUNDS.get(resolution)
    if cached is not None:
        return cached
    if resolution < 8:
        raise ValueError(f"resolution must be >= 8, got {resolution}")
    edges = np.linspace(0.0, WORLD_SIZE, resolution + 1)
    area = (WORLD_SIZE / resolution) ** 2
    outer = _axis_overlap(edges, WALL_LO - WALL_RADIUS, WALL_HI + WALL_RADIUS)
    inner = _axis_overlap(edges, FLOOR_MIN, FLOOR_MAX)
    wall = (outer[:, None] * outer[None, :] - inner[:, None] * inner[None, :]) / area
    wall = np.clip(wall, 0.0, 1.0)[..., None]
    img = (1.0 - wall) * np.array(FLOOR_RGB, np.float64) + wall * np.array(WALL_RGB)
    out = np.rint(img).astype(np.uint8)
    out.setflags(write=False)
    _BACKGROUNDS[resolution] = out
    return out


def supersampling(resolution: int) -> int:
    """Samples per pixel side: 8 up to 128 px, 4 above (about 1 world px apart or finer)."""
    return 8 if resolution <= 128 else 4


def _blend(frame: np.ndarray, r0: int, c0: int, cover: np.ndarray, rgb, total: int) -> None:
    """Blend `rgb` into frame[r0:, c0:] with integer coverage counts out of `total`."""
    h, w = cover.shape
    patch = frame[r0 : r0 + h, c0 : c0 + w].astype(np.int32)
    c = cover[..., None].astype(np.int32)
    col = np.array(rgb, dtype=np.int32)
    frame[r0 : r0 + h, c0 : c0 + w] = (
        (patch * (total - c) + col * c + total // 2) // total
    ).astype(np.uint8)


def _window(lo: float, hi: float, scale: float, resolution: int) -> tuple[int, int]:
    """Pixel index range [i0, i1) covering world interval [lo, hi], clamped to the canvas."""
    i0 = max(int(math.floor(lo / scale)) - 1, 0)
    i1 = min(int(math.ceil(hi / scale)) + 1, resolution)
    return i0, max(i1, i0)


def _draw(frame: np.ndarray, state: np.ndarray, resolution: int) -> None:
    scale = WORLD_SIZE / resolution
    n = supersampling(resolution)
    total = n * n
    offs = (np.arange(n, dtype=np.float64) + 0.5) / n
    pose = block_pose(state)
    corners = to_world(pose, T_OUTLINE)
    # The T: sample points of the window in world units, then in the body frame.
    c0, c1 = _window(corners[:, 0].min(), corners[:, 0].max(), scale, resolution)
    r0, r1 = _window(corners[:, 1].min(), corners[:, 1].max(), scale, resolution)
    if c1 > c0 and r1 > r0:
        xs = ((np.arange(c0, c1, dtype=np.float64)[:, None] + offs[None, :]) * scale).reshape(-1)
        ys = ((np.arange(r0, r1, dtype=np.float64)[:, None] + offs[None, :]) * scale).reshape(-1)
        ca, sa = math.cos(pose[2]), math.sin(pose[2])
        dx = xs[None, :] - pose[0]
        dy = ys[:, None] - pose[1]
        lx = ca * dx + sa * dy  # rotation by -angle
        ly = ca * dy - sa * dx
        inside = np.zeros(lx.shape, dtype=bool)
        for x0, y0, x1, y1 in T_RECTS:
            inside |= (lx >= x0) & (lx <= x1) & (ly >= y0) & (ly <= y1)
        cover = inside.reshape(r1 - r0, n, c1 - c0, n).sum(axis=(1, 3))
        _blend(frame, r0, c0, cover, BLOCK_RGB, total)
    # The agent disk, drawn over the block.
    ax, ay = float(state[0]), float(state[1])
    c0, c1 = _window(ax - AGENT_RADIUS, ax + AGENT_RADIUS, scale, resolution)
    r0, r1 = _window(ay - AGENT_RADIUS, ay + AGENT_RADIUS, scale, resolution)
    if c1 > c0 and r1 > r0:
        xs = ((np.arange(c0, c1, dtype=np.float64)[:, None] + offs[None, :]) * scale).reshape(-1)
        ys = ((np.arange(r0, r1, dtype=np.float64)[:, None] + offs[None, :]) * scale).reshape(-1)
        inside = ((ys[:, None] - ay) ** 2 + (xs[None, :] - ax) ** 2) < AGENT_RADIUS**2
        cover = inside.reshape(r1 - r0, n, c1 - c0, n).sum(axis=(1, 3))
        _blend(frame, r0, c0, cover, AGENT_RGB, total)


def render_state(state: Any, resolution: int) -> np.ndarray:
    """Render one state to a uint8 (R, R, 3) frame (the goal image is rendered this way).

    The frame depends on the canonical (float32-rounded) state only."""
    s = quantize(state)
    frame = background(resolution).copy()
    _draw(frame, s, resolution)
    return frame


def render_states(states: Any, resolution: int) -> np.ndarray:
    """Render a batch of states (N, STATE_DIM or 7) to uint8 frames (N, R, R, 3)."""
    arr = np.asarray(states, dtype=np.float64)
    arr = arr.reshape(-1, arr.shape[-1]) if arr.size else arr.reshape(0, STATE_DIM)
    out = np.empty((arr.shape[0], resolution, resolution, 3), dtype=np.uint8)
    for i, s in enumerate(arr):
        out[i] = render_state(s, resolution)
    return out
