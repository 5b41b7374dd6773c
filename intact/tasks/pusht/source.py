"""PushT's data source for the generator (`intact.data.collect`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.data.collect import Episode
from intact.tasks.pusht import expert as E
from intact.tasks.pusht import sim as T


class PushTSource:
    """The contact-point pushing expert with Gaussian action noise (`intact.tasks.pusht.expert`)."""

    task = "pusht"

    def __init__(self, noise_std: float | None = None) -> None:
        self.protocols = T.PROTOCOLS
        self.expert = E.PushTExpert(
            noise_std=E.DEFAULT_NOISE_STD if noise_std is None else float(noise_std)
        )

    def config(self) -> dict[str, Any]:
        return {"noise_std": float(self.expert.noise_std)}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        start, target = E.sample_task(rng)
        roll = E.rollout(start, target, rng, self.expert, max_steps)
        states = roll.states.astype(np.float32)
        return Episode(
            states=states,
            actions=roll.actions.astype(np.float32),
            goal=roll.target.astype(np.float32),
            success=roll.success,
            columns={"proprio": states[:, 0:4].copy(), "block_pose": states[:, 4:7].copy()},
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return T.pair_ok(start, goal, protocol)
