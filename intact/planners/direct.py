"""Direct: the INTACT deployment route with zero candidates and zero cost calls.

z~_0 = z_t; for k < H: m_k = z_g - z~_k, a_k = mu(z~_k, m_k, a_{k-1}),
z~_{k+1} = F(history, a_k). The plan is the sequence of Gaussian means. `execute_blocks`
is the re-encode interval: the paper's Direct executes 1 block and replans from the next
observation; 2 and 5 execute more of the imagined plan open-loop.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from intact.planners.base import Budget, Planner, PlanningContext, direct_rollout

if TYPE_CHECKING:
    from torch import Tensor


class DirectPlanner(Planner):
    name: ClassVar[str] = "direct"
    needs_actor: ClassVar[bool] = True

    def __init__(self, horizon: int = 5, execute_blocks: int = 1) -> None:
        super().__init__(horizon, execute_blocks)

    def budget(self) -> Budget:
        return Budget(candidates=0, cost_calls=0, sampled=0)

    def _plan(self, ctx: PlanningContext) -> Tensor:
        return direct_rollout(ctx, self.horizon).actions
