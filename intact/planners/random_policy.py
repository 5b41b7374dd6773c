"""The floor: uniformly random raw actions within the action space, no model call. Each
episode's actions come from its own stream (`PlanningContext.uniform`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from intact.planners.base import Planner, PlanningContext

if TYPE_CHECKING:
    from torch import Tensor


class RandomPlanner(Planner):
    name: ClassVar[str] = "random"
    draws: ClassVar[bool] = True

    def __init__(self, horizon: int = 1, execute_blocks: int = 1, seed: int = 0) -> None:
        super().__init__(horizon, execute_blocks, seed)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        cfg = ctx.model.cfg
        u = ctx.uniform((self.horizon, cfg.action_block, cfg.action_dim))
        raw = ctx.action_low + (ctx.action_high - ctx.action_low) * u
        return ctx.model.normalize_block(raw)
