"""What every planner shares: the planning context that counts what a planner spends, the
trace that proves its budget, and the actor rollout that the actor-based planners start from.

The counters live in the context, not in the planner, so a planner cannot under-report:
every candidate sequence goes through `score` (the only way to a cost) and every sampled
sequence through `noise` (the only source of search randomness). Each planner declares its
budget per solve from its parameters, and `check_trace` turns any disagreement between that
declaration and the trace into an error, never a warning.

Randomness is per episode: the context holds one generator per episode row, and `noise` and
`uniform` draw each row from its own episode's stream, so what an episode samples does not
depend on which other episodes share the batched call (`episode_generator` derives each
episode's stream from the evaluation seed, the episode index and the planner's seed).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, TypeAlias

import numpy as np

# torch is imported inside the functions that compute: resolving a matrix constructs
# planners (their parameters and budgets) and must not load it
if TYPE_CHECKING:
    import torch
    from torch import Tensor

    from intact.models.world import WorldModel

# A penalty added to the latent cost: (candidates (B, K, H, block), predicted latents
# (B, K, H, d)) -> (B, K). Trust regions around a reference plan are penalties.
Penalty: TypeAlias = "Callable[[Tensor, Tensor], Tensor]"


class InferenceIdentityError(RuntimeError):
    """A planner's trace contradicts its declared budget (e.g. Direct scored a candidate)."""


@dataclass(frozen=True)
class Budget:
    """What one solve (one planner call) spends per episode.

    candidates: sequences scored by the cost; cost_calls: batched cost evaluations;
    sampled: sequences drawn from a search distribution (the paper's "sampled candidate
    sequences": 384 for Guarded A, 9,000 for pure CEM 300x30)."""

    candidates: int = 0
    cost_calls: int = 0
    sampled: int = 0


@dataclass
class PlanTrace:
    """Per-episode totals: calls, candidate sequences scored, cost calls, sequences
    sampled, milliseconds."""

    planner_calls: int = 0
    candidates: int = 0
    cost_calls: int = 0
    sampled: int = 0
    ms: float = 0.0

    def add(self, other: PlanTrace) -> None:
        self.planner_calls += other.planner_calls
        self.candidates += other.candidates
        self.cost_calls += other.cost_calls
        self.sampled += other.sampled
        self.ms += other.ms


def episode_seed(eval_seed: int, episode: int, planner_seed: int = 0) -> int:
    """The 64-bit seed of one episode's sampling stream: numpy's SeedSequence hash of
    (evaluation seed, episode index in the manifest's pair list, planner seed), so nearby
    keys (episode 3 vs 4, seed 0 vs 1) give unrelated streams and the stream depends on
    nothing else (not on the batch, not on the number of episodes in the job)."""
    key = [
        check_int("eval_seed", int(eval_seed), 0),
        check_int("episode", int(episode), 0),
        check_int("seed", int(planner_seed), 0),
    ]
    return int(np.random.SeedSequence(key).generate_state(1, dtype=np.uint64)[0])


def episode_generator(
    eval_seed: int, episode: int, planner_seed: int = 0, device: str | torch.device = "cpu"
) -> torch.Generator:
    """A fresh torch generator on `device` seeded by `episode_seed`: one per episode,
    created once and drawn from by every planning call of that episode."""
    import torch

    seed = episode_seed(eval_seed, episode, planner_seed)
    return torch.Generator(device=device).manual_seed(seed)


@dataclass
class PlanningContext:
    """One batched planning call for B episodes.

    z_hist (B, n, d) ends with the current latent; a_hist (B, n-1, block) holds the
    executed blocks between them; a_prev (B, block) is the last executed block (the
    z-scored zero block at an episode start); z_goal (B, d). generators holds one generator
    per row, the row's episode's own stream (see `episode_generator`): row b of every draw
    comes from generators[b] alone.
    """

    model: WorldModel
    z_hist: Tensor
    a_hist: Tensor
    a_prev: Tensor
    z_goal: Tensor
    generators: list[torch.Generator]
    action_low: Tensor  # raw bounds (action_dim,)
    action_high: Tensor
    trace: PlanTrace = field(default_factory=PlanTrace)

    def __post_init__(self) -> None:
        if len(self.generators) != self.batch:
            raise ValueError(
                f"need one generator per episode row: {self.batch} rows, "
                f"{len(self.generators)} generators"
            )

    @property
    def batch(self) -> int:
        return self.z_hist.shape[0]

    @property
    def block(self) -> int:
        return self.a_prev.shape[-1]

    def score(self, candidates: Tensor, penalty: Penalty | None = None) -> Tensor:
        """LeWM cost of (B, K, H, block) candidates: ||z_hat_H - z_goal||^2 on the last
        predicted step only, plus `penalty` when given. The K candidates of all episodes
        roll out in one batched `imagine` call; counts K candidates per episode and one
        cost call."""
        k = candidates.shape[1]
        z_pred = self.model.imagine(self.z_hist, self.a_hist, candidates)
        cost = (z_pred[:, :, -1] - self.z_goal.unsqueeze(1)).pow(2).sum(dim=-1)
        if penalty is not None:
            cost = cost + penalty(candidates, z_pred)
        self.trace.candidates += k
        self.trace.cost_calls += 1
        return cost

    def _per_row(self, draw: Callable[..., Tensor], shape: tuple[int, ...]) -> Tensor:
        """(B, *shape): row b drawn by `draw` from generators[b] alone."""
        import torch

        dev = self.z_hist.device
        if not self.generators:
            return torch.empty(0, *shape, device=dev)
        return torch.stack([draw(*shape, generator=g, device=dev) for g in self.generators])

    def noise(self, k: int, horizon: int) -> Tensor:
        """Standard-normal noise for k sequences per episode, (B, k, horizon, block), each
        episode's (k, horizon, block) drawn from its own generator; counts k sampled
        sequences."""
        import torch

        out = self._per_row(torch.randn, (k, horizon, self.block))
        self.trace.sampled += k
        return out

    def uniform(self, shape: tuple[int, ...]) -> Tensor:
        """U[0, 1) draws of `shape` per episode, (B, *shape), each episode's from its own
        generator. Counts nothing: no search distribution is sampled (the random policy's
        floor draws its actions here and declares a zero budget)."""
        import torch

        return self._per_row(torch.rand, tuple(shape))

    def clip(self, blocks: Tensor) -> Tensor:
        """z-scored blocks (..., block) moved into the raw action box, as executed."""
        model = self.model
        raw = model.denormalize_block(blocks).clamp(self.action_low, self.action_high)
        return model.normalize_block(raw)


@dataclass(frozen=True)
class ActorRollout:
    """An actor-driven rollout: executed blocks, and the actor's Gaussian at each step."""

    actions: Tensor  # (N, H, block)
    means: Tensor  # (N, H, block)
    log_stds: Tensor  # (N, H, block)


def actor_rollout(
    model: WorldModel,
    z_hist: Tensor,
    a_hist: Tensor,
    a_prev: Tensor,
    z_goal: Tensor,
    horizon: int,
    noise: Tensor | None = None,
) -> ActorRollout:
    """The Direct recursion for N rows at once: z~_0 = z_t; for k < H, m_k = the model's
    trained goal intent at step k (z_g - z~_k; for a waypoint model (z_g - z~_k) / (H - k),
    the phase restarting at every re-plan), (mu_k, log_std_k) = actor(z~_k, m_k, a_{k-1}),
    a_k = mu_k (+ exp(log_std_k) * noise_k), z~_{k+1} = F(history, a_k).

    With `noise` (N, H, block) every row samples its own action from the actor's Gaussian
    at its own imagined state (actor particles); without, the plan is the sequence of means
    (Direct). Each step is one batched actor call and one batched Forward call."""
    import torch

    hist = model.cfg.history
    zs, acts = z_hist, a_hist
    z_tilde = zs[:, -1]
    actions, means, log_stds = [], [], []
    for k in range(horizon):
        mean, log_std = model.act(z_tilde, model.goal_intent_at(z_tilde, z_goal, k), a_prev)
        a = mean if noise is None else mean + log_std.exp() * noise[:, k]
        actions.append(a)
        means.append(mean)
        log_stds.append(log_std)
        if k + 1 < horizon:
            acts = torch.cat([acts, a.unsqueeze(1)], dim=1)
            z_tilde = model.predict_next(zs, acts)
            zs = torch.cat([zs, z_tilde.unsqueeze(1)], dim=1)[:, -hist:]
            acts = acts[:, -(zs.shape[1] - 1) :] if zs.shape[1] > 1 else acts[:, :0]
        a_prev = a
    return ActorRollout(
        torch.stack(actions, dim=1), torch.stack(means, dim=1), torch.stack(log_stds, dim=1)
    )


def direct_rollout(ctx: PlanningContext, horizon: int) -> ActorRollout:
    """The Direct plan of every episode of the context (no candidate, no cost call)."""
    return actor_rollout(ctx.model, ctx.z_hist, ctx.a_hist, ctx.a_prev, ctx.z_goal, horizon)


def l2_trust(reference: Tensor, weight: float) -> Penalty:
    """weight * ||A - reference||^2 over all blocks of a (B, H, block) reference plan: zero
    at the reference, so a search that keeps the reference can never do worse than it."""

    def penalty(candidates: Tensor, z_pred: Tensor) -> Tensor:
        return weight * (candidates - reference.unsqueeze(1)).pow(2).sum(dim=(-2, -1))

    return penalty


def actor_nll_trust(ctx: PlanningContext, weight: float) -> Penalty:
    """weight * the actor's negative log-likelihood of each candidate's blocks, each block
    judged at the state the candidate itself reaches (z~_k from its own imagined rollout,
    m_k = the model's goal intent at step k, the candidate's previous block): a trust region
    in the actor's own coordinates. One batched actor call over all B x K x H blocks."""
    import torch

    def penalty(candidates: Tensor, z_pred: Tensor) -> Tensor:
        b, k, h, blk = candidates.shape
        model = ctx.model
        z_now = ctx.z_hist[:, -1].unsqueeze(1).expand(b, k, -1).unsqueeze(2)
        states = torch.cat([z_now, z_pred[:, :, :-1]], dim=2)  # (B, K, H, d)
        first = ctx.a_prev.unsqueeze(1).expand(b, k, -1).unsqueeze(2)
        prevs = torch.cat([first, candidates[:, :, :-1]], dim=2)  # (B, K, H, block)
        goal = ctx.z_goal[:, None, None]
        intents = torch.stack(
            [model.goal_intent_at(states[:, :, s], goal[:, :, 0], s) for s in range(h)], dim=2
        )
        flat = states.reshape(-1, states.shape[-1])
        mean, log_std = model.act(flat, intents.reshape(flat.shape), prevs.reshape(-1, blk))
        z = (candidates.reshape(-1, blk) - mean) * torch.exp(-log_std)
        nll = (0.5 * z.pow(2) + log_std + 0.5 * math.log(2 * math.pi)).sum(dim=-1)
        return weight * nll.view(b, k, h).sum(dim=-1)

    return penalty


# -- parameter validation: a matrix value that is wrong fails with a ValueError naming it ---
def check_int(name: str, value: Any, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return value


def check_float(name: str, value: Any, low: float = 0.0, *, high: float | None = None) -> float:
    """A number in [low, high] (high None: unbounded); ints are accepted and stored as floats
    so `1` and `1.0` in a matrix give the same job id."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if value < low or (high is not None and value > high):
        bound = f"in [{low}, {high}]" if high is not None else f">= {low}"
        raise ValueError(f"{name} must be {bound}, got {value!r}")
    return float(value)


def check_choice(name: str, value: Any, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return str(value)


class Planner:
    """A planner returns (B, horizon, block) z-scored action blocks; the evaluator executes
    the first `execute_blocks` of them before it re-encodes the next observation and
    replans (so `execute_blocks` is the re-encode interval).

    A planner that draws random numbers (`draws`) takes a `seed` (int >= 0, default 0): the
    third key of every episode's stream (`episode_generator`), so repeated searches of the
    same episodes can be told apart. It is one of its `params()`; at its default it stays
    out of job ids like every other default. A planner that draws nothing has no seed."""

    name: ClassVar[str] = "planner"
    needs_actor: ClassVar[bool] = False
    draws: ClassVar[bool] = False  # samples from the context's per-episode streams

    def __init__(self, horizon: int = 5, execute_blocks: int = 1, seed: int = 0) -> None:
        check_int("horizon", horizon)
        check_int("execute_blocks", execute_blocks)
        if not 1 <= execute_blocks <= horizon:
            raise ValueError(
                "need horizon >= 1 and 1 <= execute_blocks <= horizon, "
                f"got horizon={horizon}, execute_blocks={execute_blocks}"
            )
        check_int("seed", seed, 0)
        if seed and not self.draws:
            raise ValueError(f"planner {self.name!r} draws no random numbers: it takes no seed")
        self.horizon = horizon
        self.execute_blocks = execute_blocks
        self.seed = seed

    def params(self) -> dict[str, Any]:
        p: dict[str, Any] = {"horizon": self.horizon, "execute_blocks": self.execute_blocks}
        if self.draws:
            p["seed"] = self.seed
        return p

    def budget(self) -> Budget:
        """The spend of one solve per episode, from the parameters alone."""
        return Budget()

    def _plan(self, ctx: PlanningContext) -> Tensor:
        raise NotImplementedError

    def check_trace(self, trace: PlanTrace) -> None:
        """Raises InferenceIdentityError unless the trace is exactly `planner_calls` times the
        declared budget (works for one call's trace and for an episode's total)."""
        b, n = self.budget(), trace.planner_calls
        want = (b.candidates * n, b.cost_calls * n, b.sampled * n)
        got = (trace.candidates, trace.cost_calls, trace.sampled)
        if got != want:
            raise InferenceIdentityError(
                f"planner {self.name!r} {self.params()} declares per solve {b.candidates} "
                f"candidates, {b.cost_calls} cost calls and {b.sampled} sampled sequences; "
                f"after {n} solve(s) its trace shows {got[0]} candidates, {got[1]} cost calls "
                f"and {got[2]} sampled (expected {want[0]}, {want[1]}, {want[2]})"
            )

    def plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        if self.needs_actor and ctx.model.actor is None:
            raise InferenceIdentityError(
                f"planner {self.name!r} needs an actor; this checkpoint has none"
            )
        t0 = time.perf_counter()
        with torch.inference_mode():
            out = self._plan(ctx)
        ctx.trace.planner_calls += 1
        ctx.trace.ms += (time.perf_counter() - t0) * 1000.0
        self.check_trace(ctx.trace)
        return out
