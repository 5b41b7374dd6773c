"""Pure CEM with LeWM semantics (actor disabled).

Samples in z-scored action space from N(0, 1); candidate 0 is the current mean; refits
mean and std on the top elites; returns the final mean. The cost is the squared latent
distance of the last predicted step to the goal. LeWM executes all planned blocks before
replanning (receding horizon 5), the default here.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import Tensor

from intact.planners.base import Planner, PlanningContext


class PureCEMPlanner(Planner):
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
    ) -> None:
        super().__init__(horizon, horizon if execute_blocks is None else execute_blocks)
        if not 1 <= elites <= samples:
            raise ValueError(f"need 1 <= elites <= samples, got elites={elites}, samples={samples}")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        self.samples, self.iterations, self.elites = samples, iterations, elites
        self.init_std, self.min_std = init_std, min_std

    def params(self) -> dict[str, Any]:
        return {
            **super().params(),
            "samples": self.samples,
            "iterations": self.iterations,
            "elites": self.elites,
            "init_std": self.init_std,
            "min_std": self.min_std,
        }

    def _plan(self, ctx: PlanningContext) -> Tensor:
        b, blk = ctx.batch, ctx.a_prev.shape[-1]
        dev = ctx.z_hist.device
        mean = torch.zeros(b, self.horizon, blk, device=dev)
        std = torch.full_like(mean, self.init_std)
        for _ in range(self.iterations):
            noise = torch.randn(
                b, self.samples, self.horizon, blk, generator=ctx.generator, device=dev
            )
            cand = mean.unsqueeze(1) + std.unsqueeze(1) * noise
            cand[:, 0] = mean
            cost = ctx.score(cand)
            idx = cost.topk(self.elites, dim=1, largest=False).indices
            elite = torch.gather(cand, 1, idx[:, :, None, None].expand(-1, -1, self.horizon, blk))
            mean = elite.mean(dim=1)
            std = (
                elite.std(dim=1, unbiased=False).clamp_min(self.min_std) if self.elites > 1 else std
            )
        return mean
