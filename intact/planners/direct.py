"""Direct: the INTACT deployment route with zero candidates and zero cost calls.

z~_0 = z_t; for k < H: m_k = z_g - z~_k, a_k = mu(z~_k, m_k, a_{k-1}),
z~_{k+1} = F(history, a_k). The plan is the sequence of Gaussian means.
"""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor

from intact.planners.base import InferenceIdentityError, Planner, PlanningContext, PlanTrace


class DirectPlanner(Planner):
    name: ClassVar[str] = "direct"
    needs_actor: ClassVar[bool] = True

    def __init__(self, horizon: int = 5, execute_blocks: int = 1) -> None:
        super().__init__(horizon, execute_blocks)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        model = ctx.model
        hist = model.cfg.history
        zs, acts, a_prev = ctx.z_hist, ctx.a_hist, ctx.a_prev
        z_tilde = zs[:, -1]
        plan = []
        for k in range(self.horizon):
            mean, _ = model.act(z_tilde, ctx.z_goal - z_tilde, a_prev)
            plan.append(mean)
            if k + 1 < self.horizon:
                acts = torch.cat([acts, mean.unsqueeze(1)], dim=1)
                z_tilde = model.predict_next(zs, acts)
                zs = torch.cat([zs, z_tilde.unsqueeze(1)], dim=1)[:, -hist:]
                acts = acts[:, -(zs.shape[1] - 1) :] if zs.shape[1] > 1 else acts[:, :0]
            a_prev = mean
        return torch.stack(plan, dim=1)

    def check_trace(self, trace: PlanTrace) -> None:
        if trace.candidates or trace.cost_calls:
            raise InferenceIdentityError(
                f"Direct must score no candidate and call no cost; trace shows "
                f"{trace.candidates} candidates and {trace.cost_calls} cost calls"
            )
