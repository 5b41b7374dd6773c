"""Policies for Reacher: the uniform random policy of the public data and a joint-space expert.

* `RandomPolicy`: actions uniform in [-1, 1]^2, as the public Reacher data was collected
  (NOTES sec. 6: 10,000 episodes x 200 steps). It ignores the goal; the official pairs take the
  goal 25 steps later in the same episode.
* `ReacherExpert`: a saturated PD controller in joint space that drives the arm to a goal
  configuration. The goal is a configuration, so no inverse kinematics is needed; the shoulder
  error is taken the short way round the circle, the wrist error as a plain difference (the
  wrist cannot pass through its +/-160 degree limit, so wrapping it would push it into the
  stop). action = clip(kp * error - kd * velocity, -1, 1), plus optional Gaussian noise.

Measured with `measure` (1,000 `sample_task` pairs per row, seed 0; a pair is solved at its
first hit; "final" is the share whose last state still satisfies the predicate), by
`python -m intact.tasks.reacher.expert`:

| policy                        | protocol | steps | success | mean steps to hit | final  |
|-------------------------------|----------|-------|---------|-------------------|--------|
| ReacherExpert (kp 4, kd 0.1)  | official | 50    | 100.0 % | 15.8              | 100 %  |
| ReacherExpert (kp 4, kd 0.1)  | official | 200   | 100.0 % | 15.8              | 100 %  |
| ReacherExpert (kp 4, kd 0.1)  | strict   | 50    | 100.0 % | 15.0              | 100 %  |
| RandomPolicy                  | official | 50    | 1.1 %   | 26.6              | 0.0 %  |
| RandomPolicy                  | official | 200   | 3.5 %   | 76.6              | 0.0 %  |
| RandomPolicy                  | strict   | 200   | 12.6 %  | 82.9              | 0.2 %  |

The gains were chosen on a grid (kp 2..32, kd 0.05..2, 200-500 pairs each). With 0.04 s per
action and light links the loop is sensitive: kd >= 0.5 caps the speed and misses the 50-step
budget (kp 4, kd 0.5: 19 %), while kp >= 8 or kd >= 0.2 still hit the goal but then oscillate
around it (26-74 % settled after 100 steps). kp 4, kd 0.1 hits in ~16 steps and settles in
every episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from intact.tasks.reacher import sim as T

DEFAULT_MAX_STEPS = 200  # the public episodes are 200 steps long


class Policy(Protocol):
    def __call__(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray: ...


@dataclass(frozen=True)
class RandomPolicy:
    """Uniform random torques in [-1, 1]^2 (float32); the goal is ignored."""

    def __call__(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, size=2).astype(np.float32)

    act = __call__


@dataclass(frozen=True)
class ReacherExpert:
    """Saturated joint-space PD to the goal configuration; noise from the caller's Generator."""

    kp: float = 4.0
    kd: float = 0.1
    noise_std: float = 0.0

    def clean_action(self, state: Any, goal_state: Any) -> np.ndarray:
        s = T.quantize(state)
        g = T.quantize(goal_state)
        err = g[:2] - s[:2]
        err[T.SHOULDER] = float(np.remainder(err[T.SHOULDER] + np.pi, 2 * np.pi) - np.pi)
        return np.clip(self.kp * err - self.kd * s[2:], -1.0, 1.0)

    def __call__(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray:
        a = self.clean_action(state, goal_state)
        if self.noise_std > 0.0:
            a = a + rng.normal(0.0, self.noise_std, size=2)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    act = __call__


@dataclass
class ReacherEpisode:
    """One rollout: states has one more row than actions (the final state has no action)."""

    states: np.ndarray  # (T + 1, 4) float64, float32-exact
    actions: np.ndarray  # (T, 2) float32
    target: np.ndarray | None  # (4,) float64, or None for an untargeted rollout
    success: bool  # the official predicate held at some row (False without a target)
    first_hit: int | None = field(default=None)  # row of the first success

    @property
    def num_actions(self) -> int:
        return int(self.actions.shape[0])


def rollout(
    start: Any,
    target: Any | None,
    rng: np.random.Generator,
    policy: Policy | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    stop_on_success: bool = False,
    protocol: str = "official",
) -> ReacherEpisode:
    """Run `policy` (default: `RandomPolicy`) from `start` for `max_steps` actions.

    With `stop_on_success` the rollout ends at the first row where the protocol's per-step
    predicate holds for `target` (the data collection of the random policy runs all steps).
    Uses the task's own `step_state`, so the states are exactly those `ReacherEnv.step`
    produces."""
    policy = policy or RandomPolicy()
    state = T.quantize(start)
    goal = None if target is None else T.quantize(target)
    states = [state]
    actions: list[np.ndarray] = []
    first_hit = 0 if goal is not None and T.success(state, goal, protocol) else None
    while len(actions) < max_steps and not (stop_on_success and first_hit is not None):
        a = np.asarray(policy(state, goal, rng), dtype=np.float32)
        state = T.step_state(state, a)
        actions.append(a)
        states.append(state)
        if first_hit is None and goal is not None and T.success(state, goal, protocol):
            first_hit = len(actions)
    return ReacherEpisode(
        states=np.stack(states),
        actions=np.stack(actions) if actions else np.zeros((0, 2), np.float32),
        target=goal,
        success=first_hit is not None,
        first_hit=first_hit,
    )


def sample_task(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal configuration, both at rest and drawn like the suite's initialisation.

    The goal is redrawn while the pair is already solved (official predicate). For data
    collection only the start matters: the random policy ignores the goal and the evaluation
    pairs take their goal 25 steps later in the episode."""
    start = T.sample_configuration(rng)
    while True:
        goal = T.sample_configuration(rng)
        if not T.success(start, goal):
            return start, goal


def measure(
    policy: Policy, episodes: int, max_steps: int, seed: int = 0, protocol: str = "official"
) -> dict[str, float]:
    """How well `policy` reaches `sample_task` goals within `max_steps` actions.

    Returns the first-hit success rate ("success", the evaluation rule), the mean number of
    actions to the first hit ("mean_steps") and the share of episodes whose *last* state
    still satisfies the predicate ("final_success": the arm settled on the goal)."""
    rng = np.random.default_rng(seed)
    hits: list[int] = []
    final = 0
    for _ in range(episodes):
        start, goal = sample_task(rng)
        ep = rollout(start, goal, rng, policy, max_steps, protocol=protocol)
        if ep.first_hit is not None:
            hits.append(ep.first_hit)
        final += T.success(ep.states[-1], goal, protocol)
    return {
        "success": len(hits) / episodes,
        "mean_steps": float(np.mean(hits)) if hits else float("nan"),
        "final_success": final / episodes,
    }


if __name__ == "__main__":  # the table in the module docstring
    for name, pol in (("ReacherExpert", ReacherExpert()), ("RandomPolicy", RandomPolicy())):
        for protocol in ("official", "strict"):
            for steps in (50, 200):
                m = measure(pol, 1000, steps, protocol=protocol)
                print(
                    f"{name:14s} {protocol:8s} steps={steps:3d} success={m['success']:.1%} "
                    f"mean_steps={m['mean_steps']:.1f} final={m['final_success']:.1%}"
                )
