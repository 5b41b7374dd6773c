"""The cross-entropy method over z-scored action sequences, and the CEM planners built on it.

- `pure_cem`: LeWM's planner with the actor disabled. Samples from N(0, 1); candidate 0 is
  the current mean; refits mean and std on the top elites; returns the final mean. LeWM
  executes all planned blocks before replanning (receding horizon 5), the default here.
- `actor_cem`: the same search started from the actor: mean at the Direct plan, std at the
  actor's own standard deviation along that plan (or a fixed `init_std`).
- `plan_cem`: "Plan + raw CEM": the Direct plan initialises a factorised raw-action
  Gaussian of fixed radius `sigma0`, with an optional trust penalty (`l2` to the plan or the
  actor's `actor_nll`) added to the cost; returns the final mean, so it may drift from the
  plan (the unguarded rule).

The cost is the squared latent distance of the last predicted step to the goal (plus the
penalty). One cost call scores all K candidates of all episodes in one batched rollout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from intact.planners.base import (
    Budget,
    Penalty,
    Planner,
    PlanningContext,
    actor_nll_trust,
    check_choice,
    check_float,
    check_int,
    direct_rollout,
    l2_trust,
)

if TYPE_CHECKING:
    from torch import Tensor

TRUSTS: tuple[str, ...] = ("none", "l2", "actor_nll")
STD_SOURCES: tuple[str, ...] = ("fixed", "actor")


def elite_std(elite: Tensor) -> Tensor:
    """The refit standard deviation of (B, E, H, block) elites over the E axis: the sample
    std (Bessel-corrected, divisor E - 1), as the public LeWM / stable-worldmodel CEM solver
    refits it (`Tensor.std`'s default), so our pure CEM 300x30 reproduces the baseline the
    paper compares against; with E = 30 it is 1.7% wider than the population std. Every
    refit in this package (CEM, guarded, actor particles) uses it. Needs E >= 2."""
    return elite.std(dim=1, correction=1)


@dataclass(frozen=True)
class SearchResult:
    mean: Tensor  # (B, H, block) the final refit mean
    best: Tensor  # (B, H, block) the lowest-cost sequence scored
    best_cost: Tensor  # (B,)


def cem_search(
    ctx: PlanningContext,
    mean: Tensor,
    std: Tensor,
    *,
    samples: int,
    iterations: int,
    elites: int,
    mean_candidate: bool = True,
    references: tuple[Tensor, ...] = (),
    keep_best: bool = False,
    rescore_mean: bool = False,
    smoothing: float = 0.0,
    min_std: float = 0.0,
    penalty: Penalty | None = None,
) -> SearchResult:
    """CEM from (B, H, block) `mean` and `std`, batched over episodes and candidates.

    Per iteration: draw `samples` sequences mean + std * noise (candidate 0 replaced by the
    mean when `mean_candidate`), append the `references` and (with `keep_best`) the best
    sequence so far, score them all in one call, and refit on the `elites` cheapest of
    everything scored. `smoothing` s blends the refit with the previous distribution
    (new = s * old + (1 - s) * elite statistic). `rescore_mean` scores the final mean once
    more so it can become the best observed. Scored in order, ties keep the earlier one."""
    import torch

    b, horizon, blk = mean.shape
    best, best_cost = mean, torch.full((b,), float("inf"), device=mean.device)
    rows = torch.arange(b, device=mean.device)

    def observe(cand: Tensor, cost: Tensor) -> None:
        nonlocal best, best_cost
        i = cost.argmin(dim=1)
        c = cost[rows, i]
        better = c < best_cost
        best = torch.where(better[:, None, None], cand[rows, i], best)
        best_cost = torch.where(better, c, best_cost)

    for _ in range(iterations):
        cand = mean.unsqueeze(1) + std.unsqueeze(1) * ctx.noise(samples, horizon)
        if mean_candidate:
            cand[:, 0] = mean
        extra = [r.unsqueeze(1) for r in references] + ([best.unsqueeze(1)] if keep_best else [])
        if extra:
            cand = torch.cat([cand, *extra], dim=1)
        cost = ctx.score(cand, penalty)
        observe(cand, cost)
        idx = cost.topk(elites, dim=1, largest=False).indices
        elite = torch.gather(cand, 1, idx[:, :, None, None].expand(-1, -1, horizon, blk))
        new_mean = elite.mean(dim=1)
        new_std = elite_std(elite).clamp_min(min_std) if elites > 1 else std
        if smoothing > 0.0:
            new_mean = smoothing * mean + (1.0 - smoothing) * new_mean
            new_std = smoothing * std + (1.0 - smoothing) * new_std
        mean, std = new_mean, new_std
    if rescore_mean:
        cand = mean.unsqueeze(1)
        observe(cand, ctx.score(cand, penalty))
    return SearchResult(mean, best, best_cost)


def trust_penalty(
    ctx: PlanningContext, trust: str, weight: float, reference: Tensor
) -> Penalty | None:
    """The penalty a `trust` setting names, around the (B, H, block) reference plan."""
    if trust == "l2":
        return l2_trust(reference, weight)
    if trust == "actor_nll":
        return actor_nll_trust(ctx, weight)
    return None


class _CEMBase(Planner):
    """Samples, iterations and elites, validated; the budget of a CEM that scores exactly its
    samples each iteration (candidate 0 being the mean)."""

    draws: ClassVar[bool] = True

    def __init__(
        self,
        samples: int,
        iterations: int,
        elites: int,
        horizon: int,
        execute_blocks: int,
        seed: int = 0,
    ) -> None:
        super().__init__(horizon, execute_blocks, seed)
        check_int("samples", samples)
        check_int("iterations", iterations)
        check_int("elites", elites)
        if not 1 <= elites <= samples:
            raise ValueError(f"need 1 <= elites <= samples, got elites={elites}, samples={samples}")
        self.samples, self.iterations, self.elites = samples, iterations, elites

    def params(self) -> dict[str, Any]:
        return {
            **super().params(),
            "samples": self.samples,
            "iterations": self.iterations,
            "elites": self.elites,
        }

    def budget(self) -> Budget:
        n = self.samples * self.iterations
        return Budget(candidates=n, cost_calls=self.iterations, sampled=n)


class PureCEMPlanner(_CEMBase):
    name: ClassVar[str] = "pure_cem"

    def __init__(
        self,
        samples: int = 300,
        iterations: int = 30,
        elites: int = 30,
        horizon: int = 5,
        execute_blocks: int | None = None,
        init_std: float = 1.0,
        min_std: float = 0.0,
        seed: int = 0,
    ) -> None:
        super().__init__(
            samples,
            iterations,
            elites,
            horizon,
            horizon if execute_blocks is None else execute_blocks,
            seed,
        )
        self.init_std = check_float("init_std", init_std, 0.0)
        self.min_std = check_float("min_std", min_std, 0.0)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "init_std": self.init_std, "min_std": self.min_std}

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        mean = torch.zeros(ctx.batch, self.horizon, ctx.block, device=ctx.z_hist.device)
        std = torch.full_like(mean, self.init_std)
        return cem_search(
            ctx,
            mean,
            std,
            samples=self.samples,
            iterations=self.iterations,
            elites=self.elites,
            min_std=self.min_std,
        ).mean


class ActorCEMPlanner(PureCEMPlanner):
    """LeWM's CEM with the actor switched on: it only moves the starting distribution."""

    name: ClassVar[str] = "actor_cem"
    needs_actor: ClassVar[bool] = True

    def __init__(
        self,
        samples: int = 300,
        iterations: int = 30,
        elites: int = 30,
        horizon: int = 5,
        execute_blocks: int | None = None,
        std_source: str = "actor",
        init_std: float = 1.0,
        min_std: float = 0.0,
        seed: int = 0,
    ) -> None:
        super().__init__(
            samples, iterations, elites, horizon, execute_blocks, init_std, min_std, seed
        )
        self.std_source = check_choice("std_source", std_source, STD_SOURCES)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "std_source": self.std_source}

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        ref = direct_rollout(ctx, self.horizon)
        if self.std_source == "actor":
            std = ref.log_stds.exp()
        else:
            std = torch.full_like(ref.actions, self.init_std)
        return cem_search(
            ctx,
            ref.actions,
            std,
            samples=self.samples,
            iterations=self.iterations,
            elites=self.elites,
            min_std=self.min_std,
        ).mean


class PlanCEMPlanner(_CEMBase):
    name: ClassVar[str] = "plan_cem"
    needs_actor: ClassVar[bool] = True

    def __init__(
        self,
        sigma0: float = 0.25,
        samples: int = 128,
        iterations: int = 3,
        elites: int = 16,
        trust: str = "none",
        trust_weight: float = 1.0,
        horizon: int = 5,
        execute_blocks: int = 1,
        min_std: float = 0.0,
        seed: int = 0,
    ) -> None:
        super().__init__(samples, iterations, elites, horizon, execute_blocks, seed)
        self.sigma0 = check_float("sigma0", sigma0, 0.0)
        self.trust = check_choice("trust", trust, TRUSTS)
        self.trust_weight = check_float("trust_weight", trust_weight, 0.0)
        self.min_std = check_float("min_std", min_std, 0.0)

    def params(self) -> dict[str, Any]:
        return {
            **super().params(),
            "sigma0": self.sigma0,
            "trust": self.trust,
            "trust_weight": self.trust_weight,
            "min_std": self.min_std,
        }

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        plan = direct_rollout(ctx, self.horizon).actions
        return cem_search(
            ctx,
            plan,
            torch.full_like(plan, self.sigma0),
            samples=self.samples,
            iterations=self.iterations,
            elites=self.elites,
            min_std=self.min_std,
            penalty=trust_penalty(ctx, self.trust, self.trust_weight, plan),
        ).mean
