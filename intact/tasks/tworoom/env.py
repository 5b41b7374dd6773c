"""`TwoRoomEnv`: the TwoRoom simulator (`intact.tasks.tworoom.sim`) behind `TaskEnv`."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.tasks.base import TaskEnv
from intact.tasks.tworoom import sim


class TwoRoomEnv(TaskEnv):
    """Gymnasium environment for TwoRoom; observations are the frame and the agent xy.

    The goal is never drawn in the observation; planners get a goal *image* from
    `render_state(goal_state)`. `reset(options={"state": xy, "goal_state": xy})` restores a
    dataset pair exactly; missing entries are drawn uniformly over the free area."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    NAME = "TwoRoom"
    SIM = sim
    HOLDS = sim.HOLDS
    PROTOCOLS = sim.PROTOCOLS
    # The centre stays within the room (up to the float32 penetration tolerance).
    STATE_LOW = np.zeros(2, np.float32)
    STATE_HIGH = np.full(2, sim.WORLD_SIZE, np.float32)

    def __init__(
        self,
        resolution: int = 64,
        protocol: str = "official",
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        super().__init__(resolution, protocol, max_episode_steps, render_mode)
        self._state = np.array([sim.FREE_MIN, sim.FREE_MIN], dtype=np.float64)
        self._goal = np.array([sim.FREE_MAX, sim.FREE_MAX], dtype=np.float64)

    def _check_resolution(self, resolution: int) -> None:
        sim.background(resolution)  # validates the resolution and warms the cache

    def _validate(self, state: Any, role: str) -> np.ndarray:
        s = sim.quantize(state)
        if not sim.is_free(s):
            raise ValueError(f"TwoRoom {role} {s.tolist()} overlaps the wall or the border")
        return s

    def _sample(
        self, state: np.ndarray | None, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if state is None:
            state = sim.sample_free_state(self.np_random)
        if goal is None:
            goal = sim.sample_free_state(self.np_random)
        return state, goal

    def _advance(self, action: Any) -> None:
        self._state = sim.move(self._state, action)
