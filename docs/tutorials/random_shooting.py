"""Random shooting: K sequences from N(0, sigma^2) in z-scored action space, scored once;
the cheapest is the plan. No actor, so it runs on LeWM checkpoints too."""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor

from intact.planners.base import Budget, Planner, PlanningContext, check_float, check_int


class RandomShootingPlanner(Planner):
    name: ClassVar[str] = "random_shooting"
    needs_actor: ClassVar[bool] = False
    draws: ClassVar[bool] = True  # it samples, so it takes a `seed`

    def __init__(
        self,
        samples: int = 256,
        sigma: float = 1.0,
        horizon: int = 5,
        execute_blocks: int = 5,
        seed: int = 0,
    ) -> None:
        super().__init__(horizon, execute_blocks, seed)
        self.samples = check_int("samples", samples)
        self.sigma = check_float("sigma", sigma, 0.0)

    def params(self) -> dict[str, Any]:
        return {**super().params(), "samples": self.samples, "sigma": self.sigma}

    def budget(self) -> Budget:
        return Budget(candidates=self.samples, cost_calls=1, sampled=self.samples)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        candidates = ctx.clip(self.sigma * ctx.noise(self.samples, self.horizon))
        best = ctx.score(candidates).argmin(dim=1)
        return candidates[torch.arange(ctx.batch, device=candidates.device), best]
