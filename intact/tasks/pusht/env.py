"""`PushTEnv`: the PushT simulator (`intact.tasks.pusht.sim`) behind `TaskEnv`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces

from intact.tasks.base import FLOAT32_MAX, TaskEnv
from intact.tasks.pusht import sim

# Bounds of the state entries: positions lie on the 512 px canvas (a restored agent within
# 1e-3 px of its free box, a block origin inside the walls), the angle is canonical in
# [-pi, pi); velocities have no useful bound.
_POS = (0.0, sim.WORLD_SIZE)
_VEL = (-FLOAT32_MAX, FLOAT32_MAX)
_STATE_BOUNDS = (_POS, _POS, _VEL, _VEL, _POS, _POS, (-sim.PI32, sim.PI32), _VEL, _VEL, _VEL)


class PushTEnv(TaskEnv):
    """Gymnasium environment for PushT; observations are the frame, the state and the
    agent's proprioception (x, y, vx, vy).

    The goal is never drawn in the observation; planners get a goal *image* from
    `render_state(goal_state)`. `reset(options={"state": s, "goal_state": g})` restores a
    dataset pair exactly; missing entries are drawn with `sample_state` (a goal is redrawn
    while the pair is already solved under the env's protocol)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    NAME = "PushT"
    SIM = sim
    HOLDS = sim.HOLDS  # consecutive successful steps per protocol (read by the evaluator)
    PROTOCOLS = sim.PROTOCOLS
    STATE_LOW = np.array([lo for lo, _ in _STATE_BOUNDS], np.float32)
    STATE_HIGH = np.array([hi for _, hi in _STATE_BOUNDS], np.float32)

    def __init__(
        self,
        resolution: int = 64,
        protocol: str = "official",
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        super().__init__(resolution, protocol, max_episode_steps, render_mode)
        self._state = sim.make_state((256.0, 400.0), (256.0, 300.0, 0.0))
        self._goal = sim.make_state((256.0, 400.0), (256.0, 256.0, math.pi / 4))

    def _check_resolution(self, resolution: int) -> None:
        sim.background(resolution)  # validates the resolution and warms the cache

    def _validate(self, state: Any, role: str) -> np.ndarray:
        """Restore a state (10 or 7 elements); the agent must be inside the walls. Contact
        penetrations of a stored row are kept as they are. A goal is a full state too (only
        agent xy and the block pose are scored)."""
        s = sim.quantize(state)
        if not sim.agent_in_world(s):
            where = "agent" if role == "state" else "goal agent"
            raise ValueError(f"PushT {where} {s[sim.AGENT_POS].tolist()} is outside the walls")
        return s

    def _sample(
        self, state: np.ndarray | None, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if state is None:
            state = sim.sample_state(self.np_random)
        if goal is None:
            goal = sim.sample_state(self.np_random)
            while sim.success(state, goal, self.protocol):
                goal = sim.sample_state(self.np_random)
        return state, goal

    def _advance(self, action: Any) -> None:
        self._state = sim.move(self._state, action)

    def _extras(self, state: np.ndarray, goal: np.ndarray) -> dict[str, Any]:
        return {
            "angle_error": sim.angle_error(state, goal),
            "block_error": sim.block_error(state, goal),
        }

    def _extra_spaces(self) -> dict[str, spaces.Space[Any]]:
        return {"proprio": spaces.Box(self.STATE_LOW[:4], self.STATE_HIGH[:4], dtype=np.float32)}

    def _extra_obs(self, state32: np.ndarray) -> dict[str, np.ndarray]:
        return {"proprio": state32[0:4].copy()}
