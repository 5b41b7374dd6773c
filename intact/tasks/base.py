"""`TaskEnv`, the Gymnasium environment every task shares (issue 13).

The four tasks differ in their simulator, renderer, state checks and per-step predicates, and
in nothing else. Everything an evaluator, a planner or Gymnasium relies on is therefore here,
written once, so that the tasks cannot drift apart again (they had: holds were counted in two
different places, and Cube ended its episodes at the first success although its strict
protocol asks for three):

* the spaces: a Dict of `pixels` (uint8, R x R x 3) and `state` (float32, with the finite
  bounds the task declares) and a Box action space in [-1, 1];
* the argument checks (resolution, protocol, render mode);
* getting and setting the state and the goal through the task's validation hook;
* `reset(options={"state": s, "goal_state": g})`, which restores a dataset pair exactly;
* one hold counter: the number of consecutive rows, the reset row included, on which the
  protocol's predicate held, counted in `_score` for reset and step alike (the evaluator
  reads it from `info["hold"]`);
* termination once the hold reaches `HOLDS[protocol]`, truncation after `max_episode_steps`;
* the info dict: `success`, `distance`, `hold`, `state`, `goal_state` and the task's extras.

Observations always carry pixels, whatever the render mode: the planners read frames, while
`render()` follows Gymnasium's convention (None without a render mode).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

Obs = dict[str, np.ndarray]
Info = dict[str, Any]

# A finite stand-in for "no useful bound" (velocities, an unbounded joint): Gymnasium's checker
# warns about infinite bounds, and every float32 observation lies within these.
FLOAT32_MAX = float(np.finfo(np.float32).max)


class TaskEnv(gymnasium.Env[Obs, np.ndarray]):
    """The shared environment; a task subclass sets the class attributes and the hooks.

    Class attributes: `NAME` (for messages), `SIM` (the simulator module, whose
    `render_state(state, resolution)`, `success(state, goal, protocol)` and
    `distance(state, goal, protocol)` answer for the env), `PROTOCOLS`, `HOLDS` (the task
    module's own dict, so that patching it reaches the env), `ACTION_DIM`, `STATE_LOW` /
    `STATE_HIGH` (finite) and `metadata`. Hooks: `_check_resolution`, `_validate`,
    `_sample`, `_advance`; optionally `_extras`, `_extra_spaces`,
    `_extra_obs`, and `_current` / `_load_state` / `_load_goal` / `_frame` for a task whose
    state lives in its simulator rather than in `self._state`."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    NAME: ClassVar[str] = "task"
    SIM: ClassVar[ModuleType]
    PROTOCOLS: ClassVar[tuple[str, ...]] = ()
    HOLDS: ClassVar[dict[str, int]] = {}
    ACTION_DIM: ClassVar[int] = 2
    STATE_LOW: ClassVar[np.ndarray] = np.zeros(0, np.float32)
    STATE_HIGH: ClassVar[np.ndarray] = np.zeros(0, np.float32)

    def __init__(
        self,
        resolution: int = 64,
        protocol: str = "official",
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if protocol not in self.PROTOCOLS:
            raise ValueError(
                f"unknown {self.NAME} protocol {protocol!r}; allowed: {', '.join(self.PROTOCOLS)}"
            )
        if max_episode_steps is not None and int(max_episode_steps) < 1:
            raise ValueError(f"max_episode_steps must be >= 1 or None, got {max_episode_steps}")
        self.resolution = int(resolution)
        self._check_resolution(self.resolution)
        self.protocol = protocol
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        frame = (self.resolution, self.resolution, 3)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(0, 255, frame, np.uint8),
                "state": spaces.Box(self.STATE_LOW, self.STATE_HIGH, dtype=np.float32),
                **self._extra_spaces(),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.ACTION_DIM,), np.float32)
        self._state = np.zeros(self.STATE_LOW.shape, np.float64)
        self._goal = np.zeros(self.STATE_LOW.shape, np.float64)
        self._steps = 0
        self._hold = 0

    # --- hooks every task supplies ---------------------------------------------------------
    def _check_resolution(self, resolution: int) -> None:
        """Raise ValueError for a resolution the renderer cannot produce."""
        raise NotImplementedError

    def _validate(self, state: Any, role: str) -> np.ndarray:
        """The canonical (float32-exact, float64) copy of a state or goal (`role` names which
        in messages); raise ValueError for one the simulator must not be put in."""
        raise NotImplementedError

    def _sample(
        self, state: np.ndarray | None, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Complete a reset pair: draw whichever of state and goal is None from np_random."""
        raise NotImplementedError

    def _advance(self, action: Any) -> None:
        """Apply one action to the live state (the simulator step)."""
        raise NotImplementedError

    # --- what the task's simulator module (`SIM`) answers, for every task alike ------------
    def render_state(self, state: Any) -> np.ndarray:
        """Render any state at this env's resolution without touching the env (goal images)."""
        return self.SIM.render_state(state, self.resolution)

    def _succeeds(self, state: Any, goal: Any) -> bool:
        """The protocol's per-step predicate."""
        return bool(self.SIM.success(state, goal, self.protocol))

    def _distance(self, state: Any, goal: Any) -> float:
        """The protocol's progress measure (`info["distance"]`, the negated reward)."""
        return float(self.SIM.distance(state, goal, self.protocol))

    # --- optional hooks ---------------------------------------------------------------------
    def _extras(self, state: np.ndarray, goal: np.ndarray) -> Info:
        """Task-specific info entries (error components)."""
        return {}

    def _extra_spaces(self) -> dict[str, spaces.Space[Any]]:
        """Observation entries beyond pixels and state."""
        return {}

    def _extra_obs(self, state32: np.ndarray) -> Obs:
        """Values of the `_extra_spaces` entries for the current float32 state."""
        return {}

    def _current(self) -> np.ndarray:
        """The live state (not a copy)."""
        return self._state

    def _load_state(self, state: np.ndarray) -> None:
        """Make a validated state the live one."""
        self._state = state

    def _load_goal(self, goal: np.ndarray) -> None:
        """Make a validated goal the env's goal."""
        self._goal = goal

    def _frame(self) -> np.ndarray:
        """The frame of the live state."""
        return self.render_state(self._current())

    # --- state access -----------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The current state as float64, float32-exact (a copy)."""
        return self._current().copy()

    def set_state(self, state: Any) -> None:
        """Restore a state exactly (raises ValueError if the task rejects it); the hold
        restarts, as the next row is not a continuation of the previous ones."""
        self._load_state(self._validate(state, "state"))
        self._hold = 0

    def get_goal_state(self) -> np.ndarray:
        """The goal state (a copy)."""
        return self._goal.copy()

    def set_goal_state(self, goal_state: Any) -> None:
        """Set the goal (raises ValueError if the task rejects it); the hold restarts."""
        self._load_goal(self._validate(goal_state, "goal"))
        self._hold = 0

    def success(self, state: Any | None = None, goal_state: Any | None = None) -> bool:
        """The protocol's per-step predicate, by default on the current state and goal."""
        s = self._current() if state is None else state
        g = self._goal if goal_state is None else goal_state
        return bool(self._succeeds(s, g))

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Obs, Info]:
        """Start an episode; `options={"state": s, "goal_state": g}` restores a pair exactly,
        and a missing (or None) entry is drawn by the task from the seeded np_random."""
        super().reset(seed=seed)
        options = options or {}
        given_state, given_goal = options.get("state"), options.get("goal_state")
        state = None if given_state is None else self._validate(given_state, "state")
        goal = None if given_goal is None else self._validate(given_goal, "goal")
        state, goal = self._sample(state, goal)
        self._load_state(state)
        self._load_goal(goal)
        self._steps = 0
        self._hold = 0
        info = self._score()
        return self._observation(), info

    def step(self, action: Any) -> tuple[Obs, float, bool, bool, Info]:
        """One action; terminated once the predicate has held HOLDS[protocol] consecutive
        rows, truncated after max_episode_steps steps; the reward is -info["distance"]."""
        self._advance(action)
        self._steps += 1
        info = self._score()
        terminated = self._hold >= self.HOLDS[self.protocol]
        truncated = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        return self._observation(), -info["distance"], bool(terminated), bool(truncated), info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """The current frame in "rgb_array" mode, None without a render mode."""
        if self.render_mode is None:
            return None
        return self._frame()

    # --- internals --------------------------------------------------------------------------
    def _score(self) -> Info:
        """Evaluate the current row and count the hold: the one place it is counted."""
        state = self.get_state()
        goal = self.get_goal_state()
        ok = bool(self._succeeds(state, goal))
        self._hold = self._hold + 1 if ok else 0
        return {
            "success": ok,
            "distance": float(self._distance(state, goal)),
            "hold": self._hold,
            "state": state,
            "goal_state": goal,
            **self._extras(state, goal),
        }

    def _observation(self) -> Obs:
        state32 = self._current().astype(np.float32)
        return {"pixels": self._frame(), "state": state32, **self._extra_obs(state32)}
