"""OpenRoom's data source: a straight-line expert with Gaussian action noise."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.data.collect import Episode

from . import sim


class OpenRoomSource:
    task = "openroom"

    def __init__(self, noise_std: float | None = None) -> None:
        self.protocols = sim.PROTOCOLS
        self.noise_std = 0.3 if noise_std is None else float(noise_std)

    def config(self) -> dict[str, Any]:
        return {"noise_std": self.noise_std}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        state, target = sim.sample_free_state(rng), sim.sample_free_state(rng)
        states, actions = [state], []
        for _ in range(max_steps):
            if sim.success(state, target):
                break
            direction = (target - state) / max(sim.distance(state, target), 1e-9)
            action = np.clip(direction + self.noise_std * rng.normal(size=2), -1, 1)
            state = sim.move(state, action)
            actions.append(action)
            states.append(state)
        return Episode(
            states=np.asarray(states, np.float32),
            actions=np.asarray(actions, np.float32).reshape(-1, 2),
            goal=target.astype(np.float32),
            success=bool(sim.success(state, target)),
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return sim.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return sim.pair_ok(start, goal, protocol)
