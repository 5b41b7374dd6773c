"""Actor particles: K sequences sampled from the INTACT Predictor's own Gaussian along their
own imagined rollouts, scored by the LeWM cost; the best observed one is returned.

Each particle runs the Direct recursion with a_k = mu_k + sigma_k * e_k, where (mu_k,
sigma_k) is the actor's Gaussian at the particle's own imagined state. With more than one
iteration the standardised noises e of the elite particles are refit (CEM in the actor's
noise coordinates, starting from e ~ N(0, 1), i.e. from the actor itself): the search stays
inside what the actor considers plausible, step by step, rather than in raw action space.
The paper's K128-I1 and K128-I3 are `samples: 128` with `iterations: 1` and `3`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from intact.planners.base import (
    Budget,
    Planner,
    PlanningContext,
    actor_rollout,
    check_int,
)
from intact.planners.cem import elite_std

if TYPE_CHECKING:
    from torch import Tensor


class ActorParticlesPlanner(Planner):
    name: ClassVar[str] = "actor_particles"
    needs_actor: ClassVar[bool] = True
    draws: ClassVar[bool] = True

    def __init__(
        self,
        samples: int = 128,
        iterations: int = 1,
        elites: int = 16,
        horizon: int = 5,
        execute_blocks: int = 1,
        seed: int = 0,
    ) -> None:
        super().__init__(horizon, execute_blocks, seed)
        self.samples = check_int("samples", samples)
        self.iterations = check_int("iterations", iterations)
        self.elites = check_int("elites", elites)
        if self.elites > self.samples:
            raise ValueError(f"need 1 <= elites <= samples, got elites={elites}, samples={samples}")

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

    def _plan(self, ctx: PlanningContext) -> Tensor:
        import torch

        b, k, h, blk = ctx.batch, self.samples, self.horizon, ctx.block
        dev = ctx.z_hist.device
        rows = torch.arange(b, device=dev)

        def rep(x: Tensor) -> Tensor:  # every episode's row once per particle
            return x.repeat_interleave(k, dim=0)

        z_hist, a_hist, a_prev, z_goal = (
            rep(t) for t in (ctx.z_hist, ctx.a_hist, ctx.a_prev, ctx.z_goal)
        )
        nu = torch.zeros(b, h, blk, device=dev)
        tau = torch.ones(b, h, blk, device=dev)
        best = torch.zeros(b, h, blk, device=dev)
        best_cost = torch.full((b,), float("inf"), device=dev)
        for it in range(self.iterations):
            e = nu.unsqueeze(1) + tau.unsqueeze(1) * ctx.noise(k, h)  # (B, K, H, block)
            roll = actor_rollout(
                ctx.model, z_hist, a_hist, a_prev, z_goal, h, noise=e.reshape(b * k, h, blk)
            )
            cand = roll.actions.view(b, k, h, blk)
            cost = ctx.score(cand)
            i = cost.argmin(dim=1)
            better = cost[rows, i] < best_cost
            best = torch.where(better[:, None, None], cand[rows, i], best)
            best_cost = torch.where(better, cost[rows, i], best_cost)
            if it + 1 < self.iterations:
                idx = cost.topk(self.elites, dim=1, largest=False).indices
                elite = torch.gather(e, 1, idx[:, :, None, None].expand(-1, -1, h, blk))
                nu = elite.mean(dim=1)
                if self.elites > 1:
                    tau = elite_std(elite)
        return best
