"""What every planner shares: the planning context that counts candidates and cost calls,
and the trace that proves a planner's budget.

The counters live in the context, not in the planner, so a planner cannot under-report:
every candidate sequence goes through `score`, and `score` is the only way to a cost.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from torch import Tensor

from intact.models.world import WorldModel


class InferenceIdentityError(RuntimeError):
    """A planner's trace contradicts its declared budget (e.g. Direct scored a candidate)."""


@dataclass
class PlanTrace:
    """Per-episode totals: calls, candidate sequences scored, cost calls, milliseconds."""

    planner_calls: int = 0
    candidates: int = 0
    cost_calls: int = 0
    ms: float = 0.0

    def add(self, other: PlanTrace) -> None:
        self.planner_calls += other.planner_calls
        self.candidates += other.candidates
        self.cost_calls += other.cost_calls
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

    def score(self, candidates: Tensor) -> Tensor:
        """LeWM cost of (B, K, H, block) candidates: ||z_hat_H - z_goal||^2 on the last
        predicted step only. Counts K candidates per episode and one cost call."""
        b, k = candidates.shape[:2]
        z_pred = self.model.imagine(self.z_hist, self.a_hist, candidates)
        cost = (z_pred[:, :, -1] - self.z_goal.unsqueeze(1)).pow(2).sum(dim=-1)
        self.trace.candidates += k
        self.trace.cost_calls += 1
        return cost


class Planner:
    """A planner returns (B, horizon, block) z-scored action blocks; the evaluator executes
    the first `execute_blocks` of them before replanning."""

    name: ClassVar[str] = "planner"
    needs_actor: ClassVar[bool] = False

    def __init__(self, horizon: int = 5, execute_blocks: int = 1) -> None:
        if horizon < 1 or not 1 <= execute_blocks <= horizon:
            raise ValueError(
                "need horizon >= 1 and 1 <= execute_blocks <= horizon, "
                f"got horizon={horizon}, execute_blocks={execute_blocks}"
            )
        self.horizon = horizon
        self.execute_blocks = execute_blocks

    def params(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "execute_blocks": self.execute_blocks}

    def _plan(self, ctx: PlanningContext) -> Tensor:
        raise NotImplementedError

    def check_trace(self, trace: PlanTrace) -> None:
        """Override to assert the planner's inference identity from its trace."""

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
