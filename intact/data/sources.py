"""Each task's `DataSource` for the generator (`intact.data.collect`): its expert, its
renderer and its pair filters, behind one interface, looked up by task name.

Sources are built from picklable factories (a class and its keyword arguments), because
the generator's worker processes are spawned and build their own."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from intact.data.collect import DataSource, Episode, SourceFactory


class TwoRoomSource:
    """The door-then-target expert with Gaussian action noise (`intact.experts.tworoom`)."""

    task = "tworoom"

    def __init__(self, noise_std: float | None = None) -> None:
        from intact.experts.tworoom import DEFAULT_NOISE_STD, TwoRoomExpert
        from intact.tasks import tworoom as T

        self._T = T
        self.protocols = T.PROTOCOLS
        self.expert = TwoRoomExpert(
            noise_std=DEFAULT_NOISE_STD if noise_std is None else float(noise_std)
        )

    def config(self) -> dict[str, Any]:
        return {"noise_std": float(self.expert.noise_std), "gain": float(self.expert.gain)}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        from intact.experts.tworoom import rollout, sample_task

        start, target = sample_task(rng)
        roll = rollout(start, target, rng, self.expert, max_steps)
        return Episode(
            states=roll.states.astype(np.float32),
            actions=roll.actions.astype(np.float32),
            goal=roll.target.astype(np.float32),
            success=roll.success,
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return self._T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return self._T.pair_ok(start, goal, protocol)


class ReacherSource:
    """The public data's uniform random policy (NOTES section 6); `policy="expert"` uses the
    joint-space PD expert instead (with optional noise). Episodes run all their steps; the
    evaluation pairs take their goal 25 steps later, so no target is stored (NaN)."""

    task = "reacher"

    def __init__(self, policy: str = "random", noise_std: float = 0.0) -> None:
        from intact.experts import reacher as E
        from intact.tasks import reacher as T

        if policy not in ("random", "expert"):
            raise ValueError(f"reacher policy {policy!r}; allowed: expert, random")
        self._E, self._T = E, T
        self.protocols = T.PROTOCOLS
        self.policy_name, self.noise_std = policy, float(noise_std)
        self.policy = (
            E.RandomPolicy() if policy == "random" else E.ReacherExpert(noise_std=noise_std)
        )

    def config(self) -> dict[str, Any]:
        return {
            "policy": self.policy_name,
            "noise_std": self.noise_std,
            "action_repeat": int(self._T.ACTION_REPEAT),
        }

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        start, goal = self._E.sample_task(rng)
        target = None if self.policy_name == "random" else goal
        roll = self._E.rollout(start, target, rng, self.policy, max_steps=max_steps)
        return Episode(
            states=roll.states.astype(np.float32),
            actions=roll.actions.astype(np.float32),
            goal=np.full(4, np.nan, np.float32) if target is None else goal.astype(np.float32),
            success=roll.success,
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return self._T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return self._T.pair_ok(start, goal, protocol)


class CubeSource:
    """OGBench's Markov cube oracle with its noise schedule (`intact.experts.cube`).

    style "play" is the public data's collection (a fixed number of steps, a new target each
    time the oracle finishes one); style "goal" rolls out one start/goal task until the
    oracle is done or `max_steps` (shorter episodes, cheaper to render)."""

    task = "cube"

    def __init__(self, style: str = "play", noise: float = 0.1) -> None:
        from intact.experts import cube as E
        from intact.tasks import cube as T

        if style not in ("play", "goal"):
            raise ValueError(f"cube data style {style!r}; allowed: goal, play")
        self._E, self._T = E, T
        self.protocols = T.PROTOCOLS
        self.style, self.noise = style, float(noise)

    def config(self) -> dict[str, Any]:
        return {"style": self.style, "noise": self.noise, "oracle": "ogbench-markov"}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        expert = self._E.CubeExpert(noise=self.noise)
        if self.style == "play":
            ep = self._E.collect_episode(rng, steps=max_steps, expert=expert)
            goal = np.full(ep.states.shape[1], np.nan, np.float32)
            ok = ep.targets_reached == ep.targets
            return Episode(ep.states.astype(np.float32), ep.actions, goal, bool(ok))
        start, target = self._E.sample_task(rng)
        ep = self._E.rollout(start, target, rng, expert, max_steps=max_steps)
        return Episode(
            ep.states.astype(np.float32), ep.actions, ep.goal.astype(np.float32), ep.reached
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return self._T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return self._T.pair_ok(start, goal, protocol)


class PushTSource:
    """The contact-point pushing expert with Gaussian action noise (`intact.experts.pusht`)."""

    task = "pusht"

    def __init__(self, noise_std: float | None = None) -> None:
        from intact.experts.pusht import DEFAULT_NOISE_STD, PushTExpert
        from intact.tasks import pusht as T

        self._T = T
        self.protocols = T.PROTOCOLS
        self.expert = PushTExpert(
            noise_std=DEFAULT_NOISE_STD if noise_std is None else float(noise_std)
        )

    def config(self) -> dict[str, Any]:
        return {"noise_std": float(self.expert.noise_std)}

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode:
        from intact.experts.pusht import rollout, sample_task

        start, target = sample_task(rng)
        roll = rollout(start, target, rng, self.expert, max_steps)
        states = roll.states.astype(np.float32)
        return Episode(
            states=states,
            actions=roll.actions.astype(np.float32),
            goal=roll.target.astype(np.float32),
            success=roll.success,
            columns={"proprio": states[:, 0:4].copy(), "block_pose": states[:, 4:7].copy()},
        )

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        return self._T.render_states(states, resolution)

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool:
        return self._T.pair_ok(start, goal, protocol)


SOURCES: dict[str, type] = {
    "pusht": PushTSource,
    "tworoom": TwoRoomSource,
    "reacher": ReacherSource,
    "cube": CubeSource,
}


def source_factory(task: str, **kwargs: Any) -> SourceFactory:
    """A picklable factory of `task`'s source; unknown names are a clear error."""
    try:
        cls = SOURCES[task]
    except KeyError:
        raise ValueError(f"no data source for task {task!r}; allowed: {sorted(SOURCES)}") from None
    return partial(cls, **kwargs)


def make_source(task: str, **kwargs: Any) -> DataSource:
    return source_factory(task, **kwargs)()
