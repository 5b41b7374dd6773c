"""Reference-preserving verifiers around the Direct plan: `guarded` (A-D) and `one_shot`.

Both score the Direct plan itself and return the best sequence they observed, so neither
can return a sequence whose model cost is worse than the Direct plan's: a search that only
ever keeps improvements is a verifier of the plan, never a replacement for it.

Guarded A (paper, algorithm `alg:control`): mean and best start at the Direct plan, std
sigma0 = 0.25; 3 iterations each score 128 samples plus the Direct plan and the best so
far; refit on 16 elites; the final mean is scored once more; the best observed is
returned. That is 384 sampled sequences, 3 x 130 + 1 = 391 scored, 4 cost calls per solve.
B doubles the samples (K256-I3); C runs 5 iterations and smooths each refit with the
previous distribution; D samples with the actor's own standard deviation along the plan and
adds an L2 trust penalty to the plan (zero at the plan, so the guarantee holds).

One-shot: the Direct plan and `samples` perturbations of it, clipped to the action box,
scored once; the cheapest is returned.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from intact.planners.base import (
    Budget,
    Planner,
    PlanningContext,
    check_choice,
    check_float,
    check_int,
    direct_rollout,
)
from intact.planners.cem import STD_SOURCES, cem_search, trust_penalty

if TYPE_CHECKING:
    from torch import Tensor

# Each variant's settings; a parameter given explicitly overrides its variant's value.
VARIANTS: dict[str, dict[str, Any]] = {
    "A": {"samples": 128, "iterations": 3, "sigma0": 0.25},
    "B": {"samples": 256, "iterations": 3, "sigma0": 0.25},
    "C": {"samples": 128, "iterations": 5, "sigma0": 0.25, "smoothing": 0.5},
    "D": {"samples": 128, "iterations": 3, "std_source": "actor", "trust": "l2"},
}
_COMMON: dict[str, Any] = {
    "elites": 16,
    "sigma0": 0.25,
    "smoothing": 0.0,
    "std_source": "fixed",
    "trust": "none",
    "trust_weight": 1.0,
}
# Trusts a guarded search may use: penalties that are >= 0 and zero at the plan, so the
# best penalised sequence never has a worse model cost than the plan (the actor NLL can be
# negative and is left to plan_cem).
GUARDED_TRUSTS: tuple[str, ...] = ("none", "l2")


class GuardedPlanner(Planner):
    """`variant` picks the defaults of every other search parameter (VARIANTS); a parameter
    given explicitly overrides it. With `std_source: actor` the sampling std is the actor's
    own std along the plan and `sigma0` is not used."""

    name: ClassVar[str] = "guarded"
    needs_actor: ClassVar[bool] = True
    draws: ClassVar[bool] = True

    def __init__(
        self,
        variant: str = "A",
        samples: int | None = None,
        iterations: int | None = None,
        elites: int | None = None,
        sigma0: float | None = None,
        smoothing: float | None = None,
        std_source: str | None = None,
        trust: str | None = None,
        trust_weight: float | None = None,
        horizon: int = 5,
        execute_blocks: int = 1,
        seed: int = 0,
    ) -> None:
        super().__init__(horizon, execute_blocks, seed)
        self.variant = check_choice("variant", variant, tuple(VARIANTS))
        given = {
            "samples": samples,
            "iterations": iterations,
            "elites": elites,
            "sigma0": sigma0,
            "smoothing": smoothing,
            "std_source": std_source,
            "trust": trust,
            "trust_weight": trust_weight,
        }
        s = {
            **_COMMON,
            **VARIANTS[self.variant],
            **{k: v for k, v in given.items() if v is not None},
        }
        self.samples = check_int("samples", s["samples"])
        self.iterations = check_int("iterations", s["iterations"])
        self.elites = check_int("elites", s["elites"])
        if self.elites > self.samples + 2:
            raise ValueError(
                f"need elites <= samples + 2 (the plan and the best are scored too), "
                f"got elites={self.elites}, samples={self.samples}"
            )
        self.sigma0 = check_float("sigma0", s["sigma0"], 0.0)
        self.smoothing = check_float("smoothing", s["smoothing"], 0.0, high=0.99)
        self.std_source = check_choice("std_source", s["std_source"], STD_SOURCES)
        self.trust = check_choice("trust", s["trust"], GUARDED_TRUSTS)
        self.trust_weight = check_float("trust_weight", s["trust_weight"], 0.0)

    def params(self) -> dict[str, Any]:
        return {
            **super().params(),
            "variant": self.variant,
            "samples": self.samples,
            "iterations": self.iterations,
            "elites": self.elites,
            "sigma0": self.sigma0,
            "smoothing": self.smoothing,
            "std_source": self.std_source,
            "trust": self.trust,
            "trust_weight": self.trust_weight,
        }

    def budget(self) -> Budget:
        return Budget(
            candidates=self.iterations * (self.samples + 2) + 1,
            cost_calls=self.iterations + 1,
            sampled=self.samples * self.iterations,
        )

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        ref = direct_rollout(ctx, self.horizon)
        plan = ref.actions
        if self.std_source == "actor":
            std = ref.log_stds.exp()
        else:
            std = torch.full_like(plan, self.sigma0)
        return cem_search(
            ctx,
            plan,
            std,
            samples=self.samples,
            iterations=self.iterations,
            elites=self.elites,
            mean_candidate=False,
            references=(plan,),
            keep_best=True,
            rescore_mean=True,
            smoothing=self.smoothing,
            penalty=trust_penalty(ctx, self.trust, self.trust_weight, plan),
        ).best


class OneShotPlanner(Planner):
    name: ClassVar[str] = "one_shot"
    needs_actor: ClassVar[bool] = True
    draws: ClassVar[bool] = True

    def __init__(
        self,
        samples: int = 128,
        sigma: float = 0.25,
        horizon: int = 5,
        execute_blocks: int = 1,
        seed: int = 0,
    ) -> None:
        super().__init__(horizon, execute_blocks, seed)
        self.samples = check_int("samples", samples)
        self.sigma = check_float("sigma", sigma, 0.0)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "samples": self.samples, "sigma": self.sigma}

    def budget(self) -> Budget:
        return Budget(candidates=self.samples + 1, cost_calls=1, sampled=self.samples)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        plan = direct_rollout(ctx, self.horizon).actions
        local = ctx.clip(plan.unsqueeze(1) + self.sigma * ctx.noise(self.samples, self.horizon))
        cand = torch.cat([plan.unsqueeze(1), local], dim=1)
        i = ctx.score(cand).argmin(dim=1)
        return cand[torch.arange(ctx.batch, device=cand.device), i]
