"""The floor: uniformly random raw actions within the action space, no model call."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor

from intact.planners.base import Planner, PlanningContext


class RandomPlanner(Planner):
    name: ClassVar[str] = "random"

    def __init__(self, horizon: int = 1, execute_blocks: int = 1) -> None:
        super().__init__(horizon, execute_blocks)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        cfg = ctx.model.cfg
        u = torch.rand(
            ctx.batch,
            self.horizon,
            cfg.action_block,
            cfg.action_dim,
            generator=ctx.generator,
            device=ctx.z_hist.device,
        )
        raw = ctx.action_low + (ctx.action_high - ctx.action_low) * u
        return ctx.model.normalize_block(raw)
