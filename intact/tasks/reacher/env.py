"""`ReacherEnv`: the Reacher simulator (`intact.tasks.reacher.sim`) behind `TaskEnv`."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from intact.tasks.base import FLOAT32_MAX, TaskEnv
from intact.tasks.reacher import sim

# The shoulder is unbounded (its angle is not wrapped) and so are the velocities; the wrist
# stays within +/-pi: a restored one within its limit plus WRIST_SLACK (3.04 rad), a
# simulated one within the measured soft-limit overshoot (< 0.18 rad past 2.79 rad).
_STATE_HIGH = (FLOAT32_MAX, math.pi, FLOAT32_MAX, FLOAT32_MAX)


class ReacherEnv(TaskEnv):
    """Gymnasium environment for Reacher; observations are the frame and the state (4,).

    The goal is never drawn; planners get a goal *image* from `render_state(goal_state)`.
    `reset(options={"state": s, "goal_state": g})` restores a dataset pair exactly (a goal may
    be given as qpos only); missing entries are drawn like the suite's initialisation.
    `info["success"]` is the protocol's per-step predicate, `info["distance"]` the quantity it
    thresholds, `info["hold"]` the number of consecutive steps it has held; `terminated`
    becomes true once it has held HOLDS[protocol] steps."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    NAME = "Reacher"
    SIM = sim
    HOLDS = sim.HOLDS
    PROTOCOLS = sim.PROTOCOLS
    STATE_LOW = -np.array(_STATE_HIGH, np.float32)
    STATE_HIGH = np.array(_STATE_HIGH, np.float32)

    def __init__(
        self,
        resolution: int = 64,
        protocol: str = "official",
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        super().__init__(resolution, protocol, max_episode_steps, render_mode)
        self._data = mujoco.MjData(sim.MODEL)
        self._state = sim.quantize([0.0, 0.0])
        self._goal = sim.quantize([math.pi / 2, 0.0])

    def _check_resolution(self, resolution: int) -> None:
        sim.renderer(resolution)  # validates the resolution and opens the shared context

    def _validate(self, state: Any, role: str) -> np.ndarray:
        s = sim.quantize(state)
        if not sim.is_valid(s):
            where = "wrist" if role == "state" else "goal wrist"
            raise ValueError(f"Reacher {where} {s[sim.WRIST]:.4f} rad is outside its range")
        return s

    def _sample(
        self, state: np.ndarray | None, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if state is None:
            state = sim.sample_configuration(self.np_random)
        if goal is None:
            goal = sim.sample_configuration(self.np_random)
        return state, goal

    def _advance(self, action: Any) -> None:
        self._state = sim.advance(self._data, self._state, action)

    def _extras(self, state: np.ndarray, goal: np.ndarray) -> dict[str, Any]:
        return {"fingertip_distance": sim.fingertip_distance(state, goal)}
