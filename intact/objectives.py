"""The objective as one explicit definition of which calls and weights are on.

A cell of the paper's factorial is a named `Objective`; the loss code reads only its fields,
so adding a cell (inverse-only, waypoint or goal intent only, waypoint INTACT) is one entry
in `CELLS`, never a branch in the training loop.

Gradient routing, as the paper states it:
- local call: m = z_{k+1} - z_k, fully attached (the successor is a real physical frame);
- goal call: m = sg(z_g) - z_k, stop-gradient on the goal occurrence only; the current
  latent, the actor and the action embedder still receive gradient;
- waypoint goal call: m = (sg(z_g) - z_k) / (H - k);
- there is no loss pulling the two intents together.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Literal

import torch
from torch import Tensor

from intact.models.actor import gaussian_nll
from intact.models.sigreg import sigreg
from intact.models.world import WorldModel

GoalIntent = Literal["displacement", "waypoint"]


@dataclass(frozen=True)
class Objective:
    name: str
    forward_weight: float = 1.0
    sigreg_weight: float = 0.02
    local_weight: float = 0.0
    goal_weight: float = 0.0
    goal_intent: GoalIntent = "displacement"

    @property
    def has_actor(self) -> bool:
        """LeWM has no actor at all: no parameters, no calls."""
        return self.local_weight > 0 or self.goal_weight > 0

    def to_dict(self) -> dict:
        return asdict(self)

    def with_overrides(self, **weights: float) -> Objective:
        known = {f.name for f in fields(self)} - {"name"}
        bad = set(weights) - known
        if bad:
            raise ValueError(f"unknown objective keys {sorted(bad)}; allowed {sorted(known)}")
        return replace(self, **weights)


CELLS: dict[str, Objective] = {
    "lewm": Objective("lewm"),
    "goal_intact": Objective("goal_intact", local_weight=0.1, goal_weight=0.05),
}


def get_objective(name: str) -> Objective:
    try:
        return CELLS[name]
    except KeyError:
        raise ValueError(f"unknown objective {name!r}; allowed: {sorted(CELLS)}") from None


@dataclass
class LossTerms:
    total: Tensor
    terms: dict[str, Tensor]


def forward_loss(model: WorldModel, z: Tensor, actions: Tensor) -> Tensor:
    """Teacher-forced next-latent MSE / d over every history-long sub-window of the window.

    z (B, W, d); actions (B, W-1, block). Each sub-window of n = min(history, W-1) latents
    predicts its n successors causally, so early positions train the short-history case
    that planning meets at an episode start.
    """
    b, w, d = z.shape
    n = min(model.cfg.history, w - 1)
    starts = range(w - n)
    z_in = torch.cat([z[:, s : s + n] for s in starts], dim=0)
    a_in = torch.cat([actions[:, s : s + n] for s in starts], dim=0)
    target = torch.cat([z[:, s + 1 : s + n + 1] for s in starts], dim=0)
    pred = model.predict(z_in, a_in)
    return (pred - target).pow(2).mean()


def intent_inputs(
    z: Tensor, actions: Tensor, a_prev0: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Flatten the H teacher steps: current latents, successors, previous and target blocks."""
    b, w, d = z.shape
    h = w - 1
    z_k = z[:, :h]
    z_next = z[:, 1:]
    prev = torch.cat([a_prev0.unsqueeze(1), actions[:, : h - 1]], dim=1)
    return z_k, z_next, prev, actions[:, :h]


def local_intent(z_k: Tensor, z_next: Tensor) -> Tensor:
    return z_next - z_k


def goal_intent(z_k: Tensor, z_goal: Tensor, kind: GoalIntent) -> Tensor:
    """Goal displacement with the goal occurrence detached (and divided by the remaining
    steps for the waypoint ablation)."""
    m = z_goal.detach().unsqueeze(1) - z_k
    if kind == "waypoint":
        h = z_k.shape[1]
        remaining = torch.arange(h, 0, -1, device=z_k.device, dtype=z_k.dtype).view(1, h, 1)
        m = m / remaining
    return m


def _nll(model: WorldModel, z_k: Tensor, m: Tensor, prev: Tensor, target: Tensor) -> Tensor:
    mean, log_std = model.act(z_k.flatten(0, 1), m.flatten(0, 1), prev.flatten(0, 1))
    return gaussian_nll(mean, log_std, target.flatten(0, 1))


def compute_losses(
    model: WorldModel,
    objective: Objective,
    z: Tensor,
    actions: Tensor,
    a_prev0: Tensor,
    generator: torch.Generator | None = None,
    sigreg_projections: int = 1024,
) -> LossTerms:
    """All active terms from the window's latents z (B, W, d), its W-1 z-scored action
    blocks and the block before the window (zeros-normalised at an episode start)."""
    terms: dict[str, Tensor] = {}
    total = z.new_zeros(())
    if objective.forward_weight > 0:
        terms["forward"] = forward_loss(model, z, actions)
        total = total + objective.forward_weight * terms["forward"]
    if objective.sigreg_weight > 0:
        terms["sigreg"] = sigreg(
            z.transpose(0, 1), num_projections=sigreg_projections, generator=generator
        )
        total = total + objective.sigreg_weight * terms["sigreg"]
    if objective.has_actor:
        z_k, z_next, prev, target = intent_inputs(z, actions, a_prev0)
        if objective.local_weight > 0:
            terms["local_nll"] = _nll(model, z_k, local_intent(z_k, z_next), prev, target)
            total = total + objective.local_weight * terms["local_nll"]
        if objective.goal_weight > 0:
            m = goal_intent(z_k, z[:, -1], objective.goal_intent)
            terms["goal_nll"] = _nll(model, z_k, m, prev, target)
            total = total + objective.goal_weight * terms["goal_nll"]
    terms["total"] = total
    return LossTerms(total=total, terms=terms)
