"""Reacher's data source for the generator (`intact.data.collect`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.data.collect import Episode
from intact.tasks.reacher import expert as E
from intact.tasks.reacher import sim as T


class ReacherSource:
    """The public data's uniform random policy (NOTES section 6); `policy="expert"` uses the
    joint-space PD expert instead (with optional noise). Episodes run all their steps; the
    evaluation pairs take their goal 25 steps later, so no target is stored (NaN)."""

    task = "reacher"

    def __init__(self, policy: str = "random", noise_std: float = 0.0) -> None:
        if policy not in ("random", "expert"):
            raise ValueError(f"reacher policy {policy!r}; allowed: expert, random")
        self.protocols = T.PROTOCOLS
        self.policy_name, self.noise_std = policy, float(noise_std)
        self.policy = (
            E.RandomPolicy() if policy == "random" else E.ReacherExpert(noise_std=noise_std)
        )

    def config(self) -> dict[str, Any]:
        return {
            "policy": self.policy_name,
            "noise_std": self.noise_std,
            "action_repeat": int(T.ACTION_REPEAT),
        }

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        start, goal = E.sample_task(rng)
        target = None if self.policy_name == "random" else goal
        roll = E.rollout(start, target, rng, self.policy, max_steps=max_steps)
        return Episode(
            states=roll.states.astype(np.float32),
            actions=roll.actions.astype(np.float32),
            goal=np.full(4, np.nan, np.float32) if target is None else goal.astype(np.float32),
            success=roll.success,
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return T.pair_ok(start, goal, protocol)
