"""`OpenRoomEnv`: the OpenRoom simulator (`sim`) behind `TaskEnv`."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.tasks.base import TaskEnv

from . import sim


class OpenRoomEnv(TaskEnv):
    NAME = "OpenRoom"
    SIM = sim
    HOLDS = sim.HOLDS
    PROTOCOLS = sim.PROTOCOLS
    STATE_LOW = np.zeros(2, np.float32)
    STATE_HIGH = np.full(2, sim.SIZE, np.float32)

    def _check_resolution(self, resolution: int) -> None:
        if resolution < 8:
            raise ValueError(f"OpenRoom renders at 8 px or more, got {resolution}")

    def _validate(self, state: Any, role: str) -> np.ndarray:
        s = sim.quantize(state)
        if not sim.is_free(s):
            raise ValueError(f"OpenRoom {role} {s.tolist()} leaves the room")
        return s

    def _sample(self, state, goal):
        if state is None:
            state = sim.sample_free_state(self.np_random)
        if goal is None:
            goal = sim.sample_free_state(self.np_random)
        return state, goal

    def _advance(self, action: Any) -> None:
        self._state = sim.move(self._state, action)
