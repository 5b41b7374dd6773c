"""What every planner shares: the planning context that counts what a planner spends, the
trace that proves its budget, and the actor rollout that the actor-based planners start from.

The counters live in the context, not in the planner, so a planner cannot under-report:
every candidate sequence goes through `score` (the only way to a cost) and every sampled
sequence through `noise` (the only source of search randomness). Each planner declares its
budget per solve from its parameters, and `check_trace` turns any disagreement between that
declaration and the trace into an error, never a warning.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from torch import Tensor

from intact.models.world import WorldModel

# A penalty added to the latent cost: (candidates (B, K, H, block), predicted latents
# (B, K, H, d)) -> (B, K). Trust regions around a reference plan are penalties.
Penalty = Callable[[Tensor, Tensor], Tensor]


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


@dataclass
class PlanningContext:
    """One batched planning call for B episodes.

    z_hist (B, n, d) ends with the current latent; a_hist (B, n-1, block) holds the
    executed blocks between them; a_prev (B, block) is the last executed block (the
    z-scored zero block at an episode start); z_goal (B, d).
    """

    model: WorldModel
    z_hist: Tensor
    a_hist: Tensor
    a_prev: Tensor
    z_goal: Tensor
    generator: torch.Generator
    action_low: Tensor  # raw bounds (action_dim,)
    action_high: Tensor
    trace: PlanTrace = field(default_factory=PlanTrace)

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

    def noise(self, k: int, horizon: int) -> Tensor:
        """Standard-normal noise for k sequences per episode, (B, k, horizon, block), drawn
        from the call's generator; counts k sampled sequences."""
        out = torch.randn(
            self.batch, k, horizon, self.block, generator=self.generator, device=self.z_hist.device
        )
        self.trace.sampled += k
        return out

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
    """The Direct recursion for N rows at once: z~_0 = z_t; for k < H, m_k = z_g - z~_k,
    (mu_k, log_std_k) = actor(z~_k, m_k, a_{k-1}), a_k = mu_k (+ exp(log_std_k) * noise_k),
    z~_{k+1} = F(history, a_k).

    With `noise` (N, H, block) every row samples its own action from the actor's Gaussian
    at its own imagined state (actor particles); without, the plan is the sequence of means
    (Direct). Each step is one batched actor call and one batched Forward call."""
    hist = model.cfg.history
    zs, acts = z_hist, a_hist
    z_tilde = zs[:, -1]
    actions, means, log_stds = [], [], []
    for k in range(horizon):
        mean, log_std = model.act(z_tilde, z_goal - z_tilde, a_prev)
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
    m_k = z_g - z~_k, the candidate's previous block): a trust region in the actor's own
    coordinates. One batched actor call over all B x K x H blocks."""

    def penalty(candidates: Tensor, z_pred: Tensor) -> Tensor:
        b, k, h, blk = candidates.shape
        z_now = ctx.z_hist[:, -1].unsqueeze(1).expand(b, k, -1).unsqueeze(2)
        states = torch.cat([z_now, z_pred[:, :, :-1]], dim=2)  # (B, K, H, d)
        first = ctx.a_prev.unsqueeze(1).expand(b, k, -1).unsqueeze(2)
        prevs = torch.cat([first, candidates[:, :, :-1]], dim=2)  # (B, K, H, block)
        goal = ctx.z_goal[:, None, None].expand_as(states)
        flat = states.reshape(-1, states.shape[-1])
        mean, log_std = ctx.model.act(flat, goal.reshape(flat.shape) - flat, prevs.reshape(-1, blk))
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
    replans (so `execute_blocks` is the re-encode interval)."""

    name: ClassVar[str] = "planner"
    needs_actor: ClassVar[bool] = False

    def __init__(self, horizon: int = 5, execute_blocks: int = 1) -> None:
        check_int("horizon", horizon)
        check_int("execute_blocks", execute_blocks)
        if not 1 <= execute_blocks <= horizon:
            raise ValueError(
                "need horizon >= 1 and 1 <= execute_blocks <= horizon, "
                f"got horizon={horizon}, execute_blocks={execute_blocks}"
            )
        self.horizon = horizon
        self.execute_blocks = execute_blocks

    def params(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "execute_blocks": self.execute_blocks}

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

    @torch.inference_mode()
    def plan(self, ctx: PlanningContext) -> Tensor:
        if self.needs_actor and ctx.model.actor is None:
            raise InferenceIdentityError(
                f"planner {self.name!r} needs an actor; this checkpoint has none"
            )
        t0 = time.perf_counter()
        out = self._plan(ctx)
        ctx.trace.planner_calls += 1
        ctx.trace.ms += (time.perf_counter() - t0) * 1000.0
        self.check_trace(ctx.trace)
        return out
