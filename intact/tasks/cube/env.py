"""`CubeEnv`: OGBench cube-single (`intact.tasks.cube.sim`) behind `TaskEnv`.

Unlike the other tasks, the live state is the env's own MjData (OGBench's controller reads
site poses from it), so the state hooks read and write that instead of `self._state`."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from intact.tasks.base import FLOAT32_MAX, TaskEnv
from intact.tasks.cube import sim


class CubeEnv(TaskEnv):
    """Gymnasium environment for OGBench cube-single; observations are the frame and state.

    The target is never drawn; planners get a goal *image* from `render_state(goal_state)`.
    `reset(options={"state": s, "goal_state": g})` restores a dataset pair exactly (the goal's
    cube pose becomes the target); missing entries are drawn as OGBench's data collection
    draws them (`sample_pair`). The episode terminates once the protocol's predicate has held
    `HOLDS[protocol]` consecutive rows (three under "strict")."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1.0 / sim.CONTROL_DT))}
    NAME = "Cube"
    SIM = sim
    HOLDS = sim.HOLD_STEPS
    PROTOCOLS = sim.PROTOCOLS
    ACTION_DIM = sim.ACTION_DIM
    # 75 values of joint positions, velocities, solver accelerations, controls and the target
    # pose: most have no useful bound, so all get the finite float32 range.
    STATE_LOW = np.full(sim.STATE_DIM, -FLOAT32_MAX, np.float32)
    STATE_HIGH = np.full(sim.STATE_DIM, FLOAT32_MAX, np.float32)

    def __init__(
        self,
        resolution: int = 64,
        protocol: str = "official",
        max_episode_steps: int | None = None,
        render_mode: str | None = "rgb_array",
    ) -> None:
        super().__init__(resolution, protocol, max_episode_steps, render_mode)
        self._data = mujoco.MjData(sim.engine().model)
        start, goal = sim.sample_pair(np.random.default_rng(0))
        sim.write_state(self._data, start)
        self._goal = goal

    def _check_resolution(self, resolution: int) -> None:
        if resolution < 8:
            raise ValueError(f"resolution must be >= 8, got {resolution}")

    def _validate(self, state: Any, role: str) -> np.ndarray:
        return sim.quantize(state)

    def _sample(
        self, state: np.ndarray | None, goal: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if state is None or goal is None:
            start, sampled_goal = sim.sample_pair(self.np_random)
            state = start if state is None else state
            goal = sampled_goal if goal is None else goal
        return state, goal

    def _current(self) -> np.ndarray:
        return sim.read_state(self._data)

    def _load_state(self, state: np.ndarray) -> None:
        sim.write_state(self._data, state)

    def _load_goal(self, goal: np.ndarray) -> None:
        """The goal's cube pose becomes the live state's target pose."""
        self._goal = goal
        pose = sim.cube_pose(goal)
        self._data.mocap_pos[0] = pose[:3]
        self._data.mocap_quat[0] = pose[3:]
        mujoco.mj_forward(sim.engine().model, self._data)

    def _advance(self, action: Any) -> None:
        sim.physics_step(self._data, action)

    def simulate(self, action: Any) -> np.ndarray:
        """Advance one action without rendering or counting steps; returns the new state."""
        return sim.physics_step(self._data, action)

    def _frame(self) -> np.ndarray:
        return sim.engine().render(self._data, self.resolution)

    def _extras(self, state: np.ndarray, goal: np.ndarray) -> dict[str, Any]:
        pose, target = sim.cube_pose(state), sim.cube_pose(goal)
        return {"orientation_error": sim.orientation_error(pose[3:], target[3:])}
