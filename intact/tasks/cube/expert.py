"""Scripted Cube expert: OGBench's Markov cube oracle with the public data's action noise.

The policy is OGBench's own `CubeMarkovOracle` (`ogbench.manipspace.oracles.markov`), the
closed-loop oracle behind OGBench's "noisy" datasets and the public LeWM Cube data (NOTES
section 6): move above the cube, descend, grasp, lift, carry above the target, descend,
release, then retreat to a random final effector pose. Around it this module adds what the
project needs:

* Seeded, process-independent randomness. The oracle draws its final pose from numpy's
  global RNG; here it is drawn from the episode's Generator, as is the noise, so an episode
  is a function of (start, goal, Generator).
* The public data's noise. OGBench's generator draws one noise level xi ~ U(0, noise) per
  episode (noise = 0.1) and adds Gaussian noise of standard deviations (xi, xi, xi, 3 xi,
  10 xi) to every action before clipping to [-1, 1]; `CubeExpert` does the same (and keeps
  OGBench's min_norm 0.4).
* States in, actions out. The oracle reads OGBench's observation info; `oracle_info` rebuilds
  it from a 75-D state and the goal's cube pose, so `__call__(state, goal_state, rng)` works
  on dataset rows.

`rollout` runs one goal; `collect_episode` reproduces OGBench's data collection (a fixed
number of steps, a new random target whenever the oracle has finished the previous one).

Measured on the 2-core machine: 200 episodes, episode e drawing its task, retreat pose and
noise from `np.random.default_rng([0, e])`, `rollout(..., until="done")` with noise 0.1:
the official predicate was hit in 99.5 % of them (one time-out, noise level 0.095, cube
pushed to the workspace edge), the cube rested within 4 cm of the target at the oracle's end
in 99.5 % (strict predicate 94.5 %), 73.5 actions per episode on average (first hit after
49.6), 884 steps/s without rendering. OGBench's own loop (its `step`, the same oracle and
noise) hit the goal in 100 of 100 episodes with 75.8 actions on average.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle

from intact.tasks.cube import sim as C
from intact.tasks.cube.env import CubeEnv

DEFAULT_NOISE = 0.1  # the maximum per-episode noise level (OGBench's --noise)
NOISE_SCALE = np.array([1.0, 1.0, 1.0, 3.0, 10.0])  # per action component, times xi
DEFAULT_MIN_NORM = 0.4  # OGBench's --min_norm for Markov oracles
ORACLE_MAX_STEPS = 200  # the oracle declares itself done after this many actions per target
DEFAULT_MAX_STEPS = 200  # rollout budget (one public Cube episode is 200 steps)


class _SeededCubeOracle(CubeMarkovOracle):
    """OGBench's cube oracle with its per-target reset drawn from a given Generator."""

    def begin(self, rng: np.random.Generator) -> None:
        bounds = self._env.unwrapped._arm_sampling_bounds
        self._done = False
        self._step = 0
        self._max_step = ORACLE_MAX_STEPS
        self._final_pos = rng.uniform(bounds[0], bounds[1])
        self._final_yaw = float(rng.uniform(-math.pi, math.pi))


class CubeExpert:
    """The noisy Markov oracle; call `begin(rng)` at each new episode or target.

    `__call__(state, goal_state, rng)` returns a float32 action in [-1, 1]^5. The oracle is
    Markov in the state except for its retreat pose (drawn at `begin`) and its step counter;
    a call before any `begin` begins an episode first."""

    def __init__(self, noise: float = DEFAULT_NOISE, min_norm: float = DEFAULT_MIN_NORM):
        if noise < 0.0:
            raise ValueError(f"noise must be >= 0, got {noise}")
        self.noise = float(noise)
        self.min_norm = float(min_norm)
        self._oracle = _SeededCubeOracle(env=C.engine().ogb, min_norm=self.min_norm)
        self._xi: float | None = None

    @property
    def xi(self) -> float | None:
        """The current episode's noise level (None before the first `begin`)."""
        return self._xi

    @property
    def done(self) -> bool:
        """Whether the oracle has placed the cube and reached its retreat pose (or timed out)."""
        return bool(self._oracle.done)

    def begin(self, rng: np.random.Generator, new_noise: bool = True) -> None:
        """Start a new target: a new retreat pose and, with `new_noise`, a new noise level."""
        if new_noise or self._xi is None:
            self._xi = float(rng.uniform(0.0, self.noise)) if self.noise > 0.0 else 0.0
        self._oracle.begin(rng)

    def clean_action(self, state: Any, goal_state: Any) -> np.ndarray:
        """The oracle's noise-free action (float64 (5,)); advances its step counter."""
        info = C.oracle_info(state, goal_state)
        return np.asarray(self._oracle.select_action(None, info), dtype=np.float64)

    def __call__(self, state: Any, goal_state: Any, rng: np.random.Generator) -> np.ndarray:
        if self._xi is None:
            self.begin(rng)
        a = self.clean_action(state, goal_state)
        if self._xi:
            a = a + rng.normal(0.0, 1.0, size=C.ACTION_DIM) * (self._xi * NOISE_SCALE)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


@dataclass
class ExpertEpisode:
    """One rollout: states has one more row than actions (the final state has no action)."""

    states: np.ndarray  # (T + 1, 75) float64, float32-exact
    actions: np.ndarray  # (T, 5) float32
    goal: np.ndarray  # (75,) the goal state
    reached: bool  # the official predicate held at some step (first hit), start included
    success: bool  # the official predicate holds at the final state
    first_hit: int | None  # index of the first state that satisfies it

    @property
    def num_actions(self) -> int:
        return int(self.actions.shape[0])


_SIM: CubeEnv | None = None


def _sim() -> CubeEnv:
    """A private env used for expert rollouts (no rendering)."""
    global _SIM
    if _SIM is None:
        _SIM = CubeEnv(resolution=64)
    return _SIM


def rollout(
    start: Any,
    target: Any,
    rng: np.random.Generator,
    expert: CubeExpert | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
    until: str = "done",
) -> ExpertEpisode:
    """Run the expert from `start` towards the goal state `target` (states only).

    `until="done"` stops when the oracle has released the cube and retreated (its own end of
    a target), `"success"` at the first step where the official predicate holds (TwoRoom's
    rule), `"max_steps"` runs the whole budget. Uses the task's own step, so the states are
    exactly those `CubeEnv.step` produces."""
    if until not in ("done", "success", "max_steps"):
        raise ValueError(f"until must be 'done', 'success' or 'max_steps', got {until!r}")
    expert = expert or CubeExpert()
    sim = _sim()
    sim.set_state(start)
    sim.set_goal_state(target)
    goal = sim.get_goal_state()
    state = sim.get_state()
    expert.begin(rng)
    states = [state]
    actions: list[np.ndarray] = []
    first_hit = 0 if C.success(state, goal) else None
    while len(actions) < max_steps:
        if until == "success" and first_hit is not None:
            break
        if until == "done" and expert.done:
            break
        a = expert(state, goal, rng)
        state = sim.simulate(a)
        actions.append(a)
        states.append(state)
        if first_hit is None and C.success(state, goal):
            first_hit = len(states) - 1
    return ExpertEpisode(
        states=np.stack(states),
        actions=np.stack(actions) if actions else np.zeros((0, C.ACTION_DIM), np.float32),
        goal=goal,
        reached=first_hit is not None,
        success=C.success(states[-1], goal),
        first_hit=first_hit,
    )


def sample_task(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal state drawn as OGBench's data collection draws them (`sample_pair`).

    The pair is redrawn while it is already solved, so every episode has work to do."""
    while True:
        start, goal = C.sample_pair(rng)
        if not C.success(start, goal):
            return start, goal


def sample_target(rng: np.random.Generator) -> np.ndarray:
    """A new target cube pose (7,) as OGBench's `set_new_target` draws it for one cube."""
    bounds = C.engine().ogb._target_sampling_bounds
    xy = rng.uniform(bounds[0], bounds[1])
    yaw = float(rng.uniform(0.0, 2.0 * math.pi))
    return np.array([xy[0], xy[1], C.CUBE_HALF, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


@dataclass
class PlayEpisode:
    """A data-collection episode; each state's target fields hold the oracle's current target."""

    states: np.ndarray  # (steps + 1, 75)
    actions: np.ndarray  # (steps, 5) float32
    targets_reached: int  # targets whose cube the oracle brought within 4 cm
    targets: int  # targets set during the episode


def collect_episode(
    rng: np.random.Generator,
    steps: int = DEFAULT_MAX_STEPS,
    expert: CubeExpert | None = None,
) -> PlayEpisode:
    """One episode as OGBench's generator collects its noisy Cube data.

    A start and target from `sample_task`, one noise level for the episode, and a new random
    target (`sample_target`) with a new retreat pose whenever the oracle reports done; exactly
    `steps` actions."""
    expert = expert or CubeExpert()
    start, goal = sample_task(rng)
    sim = _sim()
    sim.set_state(start)
    sim.set_goal_state(goal)
    goal, state = sim.get_goal_state(), sim.get_state()
    expert.begin(rng)
    states, actions = [state], []
    targets, reached, hit = 1, 0, False
    for _ in range(steps):
        a = expert(state, goal, rng)
        state = sim.simulate(a)
        actions.append(a)
        hit = hit or C.success(state, goal)
        if expert.done:
            reached += int(hit)
            pose = sample_target(rng)
            goal = goal.copy()
            goal[C.CUBE_POS] = pose[:3]
            goal[C.CUBE_QUAT] = pose[3:]
            sim.set_goal_state(goal)
            state = sim.get_state()
            expert.begin(rng, new_noise=False)
            targets, hit = targets + 1, False
        states.append(state)
    return PlayEpisode(
        states=np.stack(states),
        actions=np.stack(actions),
        targets_reached=reached + int(hit),
        targets=targets,
    )
