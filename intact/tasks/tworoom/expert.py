"""Scripted door-then-target expert for TwoRoom, with Gaussian action noise.

Why a waypoint policy: the rooms are convex, so inside one room the straight line to the
target is free; across rooms the only route is the door. The policy is stateless (a function
of agent and target only), which keeps rollouts reproducible from any stored row:

* different rooms, and the straight line to the exit waypoint (on the target's side, at the
  door's height) would pass through the door, or the agent is already in the doorway: aim at
  the exit waypoint;
* different rooms otherwise: aim at the entrance waypoint, on the agent's side at the door's
  height;
* same room but still inside the doorway: keep aiming at the exit waypoint (unless the target
  itself is in the doorway), so the disk clears the door corners before turning;
* otherwise: straight to the target.

action = clip(unit_direction * gain + noise, -1, 1), noise ~ N(0, noise_std^2) per axis from
the caller's Generator. The public data used noise std 2.0 with at most 100 steps (mean ~92).

Measured with `rollout` (2,000 episodes per row, seed 0; start and target independent and
uniform over the free area, target redrawn while the pair starts solved; at most 100
actions). "cross-room" is over the ~half of episodes whose start and target lie in different
rooms; ">= 26 rows" is the share of episodes long enough to hold an official +25 pair.

| gain | noise std | success | cross-room success | mean rows | >= 26 rows | >= 36 rows |
|------|-----------|---------|--------------------|-----------|------------|------------|
| 1.0  | 0.0       | 100.0 % | 100.0 %            | 25.1      | 46 %       | 27 %       |
| 1.0  | 0.5       | 100.0 % | 100.0 %            | 31.1      | 55 %       | 39 %       |
| 1.0  | 1.0       | 98.1 %  | 96.4 %             | 43.1      | 67 %       | 55 %       |
| 1.0  | 1.5       | 83.5 %  | 68.4 %             | 55.4      | 75 %       | 65 %       |
| 1.0  | 2.0       | 69.8 %  | 41.6 %             | 62.7      | 80 %       | 71 %       |
| 1.0  | 2.5       | 59.4 %  | 26.8 %             | 70.2      | 84 %       | 77 %       |
| 1.0  | 3.0       | 51.2 %  | 18.2 %             | 73.9      | 87 %       | 80 %       |
| 2.0  | 1.0       | 100.0 % | 100.0 %            | 27.3      | 50 %       | 32 %       |
| 2.0  | 2.0       | 99.2 %  | 98.4 %             | 39.2      | 63 %       | 50 %       |
| 2.0  | 2.5       | 93.4 %  | 87.5 %             | 47.6      | 70 %       | 60 %       |
| 2.0  | 3.0       | 85.2 %  | 70.7 %             | 53.1      | 74 %       | 63 %       |

With gain 1 the noise mostly slows the agent (failures are time-outs, nearly all after the
agent has crossed into the target room). The default, gain 1.0 and noise std 1.0, is the
noisiest gain-1 setting above 90 % success with a wide margin; it saturates fewer actions at
+/-1 than gain 2 with noise 2.0 (42 % against 69 % of action components), which keeps the
actions informative for inverse models, and gives longer episodes than the noise-free expert.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from intact.tasks.tworoom import sim as T

DEFAULT_NOISE_STD = 1.0
DEFAULT_MAX_STEPS = 100

# Waypoints sit this far from the wall centre line: clear of the rounded door corners
# (wall half-thickness 5 + radius 7 = 12) with a few pixels to spare.
WAYPOINT_OFFSET = 18.0
# The line to the exit waypoint must cross the doorway's mouth this far inside the passage
# (centre y in [42, 56]) for the expert to head through rather than to the entrance.
DOOR_MARGIN = 2.0


def _in_doorway(x: float) -> bool:
    """The disk overlaps the wall's x-band, i.e. the agent is between the door posts."""
    return abs(x - T.WALL_X) < T.WALL_HALF + T.AGENT_RADIUS


def _side_sign(room: int) -> float:
    return -1.0 if room == 0 else 1.0


def _clear_shot(x: float, y: float, exit_point: np.ndarray) -> bool:
    """Whether the straight line from (x, y) to the exit waypoint passes through the door.

    The line is checked where it enters the doorway's x-range (the other end lies at the door
    height, and y is linear along the line, so the whole doorway stretch is then inside)."""
    mouth = T.WALL_X - np.sign(exit_point[0] - T.WALL_X) * (T.WALL_HALF + T.AGENT_RADIUS)
    ex, ey = float(exit_point[0]), float(exit_point[1])
    past_mouth = (x - mouth) * (ex - mouth) >= 0.0
    y_mouth = y if past_mouth else y + (ey - y) * (mouth - x) / (ex - x)
    return T.PASSAGE_Y_MIN + DOOR_MARGIN <= y_mouth <= T.PASSAGE_Y_MAX - DOOR_MARGIN


def waypoint(state: Any, target: Any) -> np.ndarray:
    """The point the expert heads for now (float64 (2,)); see the module docstring."""
    x, y = (float(v) for v in np.asarray(state, dtype=np.float64).reshape(2))
    tx, ty = (float(v) for v in np.asarray(target, dtype=np.float64).reshape(2))
    agent_room, target_room = T.room_of(x), T.room_of(tx)
    exit_point = np.array([T.WALL_X + _side_sign(target_room) * WAYPOINT_OFFSET, T.DOOR_Y])
    if agent_room != target_room:
        if _in_doorway(x) or _clear_shot(x, y, exit_point):
            return exit_point
        return np.array([T.WALL_X + _side_sign(agent_room) * WAYPOINT_OFFSET, T.DOOR_Y])
    if _in_doorway(x) and not _in_doorway(tx):
        return exit_point
    return np.array([tx, ty])


@dataclass(frozen=True)
class TwoRoomExpert:
    """Door-then-target expert; `act` draws its noise from the Generator it is given."""

    noise_std: float = DEFAULT_NOISE_STD
    gain: float = 1.0

    def clean_action(self, state: Any, target: Any) -> np.ndarray:
        """The noise-free action: unit direction to the current waypoint times the gain."""
        s = np.asarray(state, dtype=np.float64).reshape(2)
        delta = waypoint(s, target) - s
        norm = float(np.hypot(delta[0], delta[1]))
        if norm < 1e-9:
            return np.zeros(2, dtype=np.float64)
        return delta / norm * self.gain

    def act(self, state: Any, target: Any, rng: np.random.Generator) -> np.ndarray:
        """A noisy action in [-1, 1]^2 as float32 (the dtype stored in datasets)."""
        a = self.clean_action(state, target)
        if self.noise_std > 0.0:
            a = a + rng.normal(0.0, self.noise_std, size=2)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


@dataclass
class ExpertEpisode:
    """One rollout: states has one more row than actions (the final state has no action)."""

    states: np.ndarray  # (T + 1, 2) float64, float32-exact
    actions: np.ndarray  # (T, 2) float32
    target: np.ndarray  # (2,) float64
    success: bool

    @property
    def num_actions(self) -> int:
        return int(self.actions.shape[0])


def rollout(
    start: Any,
    target: Any,
    rng: np.random.Generator,
    expert: TwoRoomExpert | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> ExpertEpisode:
    """Run the expert from `start` until the official predicate holds or `max_steps` actions.

    Uses the task's own `move`, so the states are exactly those `TwoRoomEnv.step` produces."""
    expert = expert or TwoRoomExpert()
    state = T.quantize(start)
    goal = T.quantize(target)
    states = [state]
    actions: list[np.ndarray] = []
    reached = T.success(state, goal)
    while not reached and len(actions) < max_steps:
        a = expert.act(state, goal, rng)
        state = T.move(state, a)
        actions.append(a)
        states.append(state)
        reached = T.success(state, goal)
    return ExpertEpisode(
        states=np.stack(states),
        actions=np.stack(actions) if actions else np.zeros((0, 2), np.float32),
        target=goal,
        success=bool(reached),
    )


def sample_task(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """An independent uniform start and target over the free area (either room).

    The target is redrawn while the pair is already solved, so every episode has at least one
    transition."""
    start = T.sample_free_state(rng)
    while True:
        target = T.sample_free_state(rng)
        if not T.success(start, target):
            return start, target
