"""Cube's data source for the generator (`intact.data.collect`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from intact.data.collect import Episode
from intact.tasks.cube import expert as E
from intact.tasks.cube import sim as T


class CubeSource:
    """OGBench's Markov cube oracle with its noise schedule (`intact.tasks.cube.expert`).

    style "play" is the public data's collection (a fixed number of steps, a new target each
    time the oracle finishes one); style "goal" rolls out one start/goal task until the
    oracle is done or `max_steps` (shorter episodes, cheaper to render)."""

    task = "cube"

    def __init__(self, style: str = "play", noise: float = 0.1) -> None:
        if style not in ("play", "goal"):
            raise ValueError(f"cube data style {style!r}; allowed: goal, play")
        self.protocols = T.PROTOCOLS
        self.style, self.noise = style, float(noise)

    def config(self) -> dict[str, Any]:
        return {"style": self.style, "noise": self.noise, "oracle": "ogbench-markov"}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        expert = E.CubeExpert(noise=self.noise)
        if self.style == "play":
            ep = E.collect_episode(rng, steps=max_steps, expert=expert)
            goal = np.full(ep.states.shape[1], np.nan, np.float32)
            ok = ep.targets_reached == ep.targets
            return Episode(ep.states.astype(np.float32), ep.actions, goal, bool(ok))
        start, target = E.sample_task(rng)
        roll = E.rollout(start, target, rng, expert, max_steps=max_steps)
        return Episode(
            roll.states.astype(np.float32), roll.actions, roll.goal.astype(np.float32), roll.reached
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return T.pair_ok(start, goal, protocol)
