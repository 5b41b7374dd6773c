"""The losses of the objective, one explicit definition of which calls and weights are on
(`Objective` and the paper's cells live in `intact.cells`, which imports no torch).

A cell of the paper's factorial is a named `Objective`; the loss code reads only its fields,
so a cell or an ablation (actor sharing, intent grammar, a linearity penalty, Bernoulli
endpoints, a detached goal branch, a weight sweep) is a value of these fields, never a
branch in the training loop.

Gradient routing, as the paper states it:
- local call: m = z_{k+1} - z_k, fully attached (the successor is a real physical frame);
- goal call: m = sg(z_g) - z_k, stop-gradient on the goal occurrence only; the current
  latent, the actor and the action embedder still receive gradient;
- waypoint goal call: m = (sg(z_g) - z_k) / (H - k);
- there is no loss pulling the two intents together.

`goal_branch` changes that routing for two controls: "joint" leaves the goal occurrence
attached; "detached" detaches the whole goal branch (current latents too), so the goal
likelihood trains the actor but never shapes the encoder (the paper's negative control).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from intact.cells import GoalBranch, GoalIntent, Linearity, Objective
from intact.models.actor import (
    gaussian_nll,
    goal_coordinate,
    steps_left,
)
from intact.models.sigreg import sigreg
from intact.models.world import WorldModel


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


def goal_intent(
    z_k: Tensor, z_goal: Tensor, kind: GoalIntent, branch: GoalBranch = "anchor_detached"
) -> Tensor:
    """Goal displacement of the H teacher steps z_k (B, H, d) towards z_goal (B, d), the
    goal occurrence detached unless `branch` is "joint"; "detached" cuts the branch from the
    encoder entirely. The coordinate itself (displacement, or the waypoint's share divided by
    the steps left) is `goal_coordinate`, the same function planners deploy."""
    if branch == "detached":
        z_k, z_goal = z_k.detach(), z_goal.detach()
    elif branch == "anchor_detached":
        z_goal = z_goal.detach()
    h = z_k.shape[1]
    remaining = torch.tensor(
        [steps_left(h, k) for k in range(h)], device=z_k.device, dtype=z_k.dtype
    ).view(1, h, 1)
    return goal_coordinate(z_k, z_goal.unsqueeze(1), kind, remaining)


def _act(
    model: WorldModel, z_k: Tensor, m: Tensor, prev: Tensor, call: str
) -> tuple[Tensor, Tensor]:
    return model.act(z_k.flatten(0, 1), m.flatten(0, 1), prev.flatten(0, 1), call)  # type: ignore[arg-type]


def action_nll(
    model: WorldModel, z_k: Tensor, m: Tensor, prev: Tensor, target: Tensor, call: str
) -> Tensor:
    mean, log_std = _act(model, z_k, m, prev, call)
    return gaussian_nll(mean, log_std, target.flatten(0, 1))


def endpoint_nll(
    model: WorldModel,
    z_k: Tensor,
    m_local: Tensor,
    m_goal: Tensor,
    prev: Tensor,
    target: Tensor,
    p: float,
    generator: torch.Generator | None,
) -> Tensor:
    """The Bernoulli endpoint likelihood: per transition b ~ Bernoulli(p) picks the goal
    endpoint z + m_goal (b = 1) or the physical successor; one call per transition, whose
    expectation is (1 - p) L_local + p L_goal."""
    b = torch.rand(z_k.shape[:2], generator=generator, device=z_k.device) < p
    pick = b.unsqueeze(-1)
    m = torch.where(pick, m_goal, m_local)
    if model.actor is not None and model.actor.sharing == "shared":
        mean, log_std = _act(model, z_k, m, prev, "goal")
    else:  # each row through the network of its own call
        flat = pick.flatten(0, 1)
        g_mean, g_log = _act(model, z_k, m, prev, "goal")
        l_mean, l_log = _act(model, z_k, m, prev, "local")
        mean, log_std = torch.where(flat, g_mean, l_mean), torch.where(flat, g_log, l_log)
    return gaussian_nll(mean, log_std, target.flatten(0, 1))


def linearity_loss(z: Tensor, kind: Linearity) -> Tensor:
    """The latent-linearity penalty on the window's interior latents z_1..z_{H-1}.

    strict: SmoothL1 to the equal-progress chord points (1 - k/H) z_0 + (k/H) z_H, the
    paper's Euclidean-waypoint target. flexible: the squared distance to the chord's line,
    so progress along the chord is free and only the detour is penalised (our reading of
    the paper's "learned local adjustment"). Both are averaged over latent dimensions and
    reach the encoder: straightening the trajectory is the penalty's whole point."""
    b, w, d = z.shape
    h = w - 1
    if h < 2:
        return z.new_zeros(())
    z0, zg, mid = z[:, :1], z[:, -1:], z[:, 1:h]
    if kind == "strict":
        alpha = torch.arange(1, h, device=z.device, dtype=z.dtype).view(1, h - 1, 1) / h
        return F.smooth_l1_loss(mid, (1 - alpha) * z0 + alpha * zg)
    chord, rel = zg - z0, mid - z0
    along = (rel * chord).sum(-1, keepdim=True) / chord.pow(2).sum(-1, keepdim=True).clamp_min(1e-8)
    return (rel - along * chord).pow(2).mean()


def skip_draws(
    objective: Objective,
    shape: tuple[int, int, int],
    generator: torch.Generator,
    sigreg_projections: int,
    device: str | torch.device = "cpu",
) -> None:
    """Draws from `generator` exactly what `compute_losses` draws for latents of `shape`
    (B, W, d), in its order, computing nothing: a rank that does not train a task keeps
    the generator where one process would be (`intact.distributed`)."""
    b, w, d = shape
    if objective.sigreg_weight > 0:  # sigreg's projections
        torch.randn(d, sigreg_projections, generator=generator, device=device)
    if objective.has_actor and objective.endpoint_p is not None:  # endpoint_nll's b
        torch.rand((b, w - 1), generator=generator, device=device)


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
    o = objective
    terms: dict[str, Tensor] = {}
    total = z.new_zeros(())
    if o.forward_weight > 0:
        terms["forward"] = forward_loss(model, z, actions)
        total = total + o.forward_weight * terms["forward"]
    if o.sigreg_weight > 0:
        terms["sigreg"] = sigreg(
            z.transpose(0, 1), num_projections=sigreg_projections, generator=generator
        )
        total = total + o.sigreg_weight * terms["sigreg"]
    if o.linearity_weight > 0:
        terms["linearity"] = linearity_loss(z, o.linearity_kind)
        total = total + o.linearity_weight * terms["linearity"]
    if o.has_actor:
        z_k, z_next, prev, target = intent_inputs(z, actions, a_prev0)
        m_local = local_intent(z_k, z_next)
        if o.endpoint_p is not None:
            m_goal = goal_intent(z_k, z[:, -1], o.goal_intent, o.goal_branch)
            terms["endpoint_nll"] = endpoint_nll(
                model, z_k, m_local, m_goal, prev, target, float(o.endpoint_p), generator
            )
            total = total + (o.local_weight + o.goal_weight) * terms["endpoint_nll"]
        else:
            if o.local_weight > 0:
                terms["local_nll"] = action_nll(model, z_k, m_local, prev, target, "local")
                total = total + o.local_weight * terms["local_nll"]
            if o.goal_weight > 0:
                m_goal = goal_intent(z_k, z[:, -1], o.goal_intent, o.goal_branch)
                zk_goal = z_k.detach() if o.goal_branch == "detached" else z_k
                terms["goal_nll"] = action_nll(model, zk_goal, m_goal, prev, target, "goal")
                total = total + o.goal_weight * terms["goal_nll"]
    terms["total"] = total
    return LossTerms(total=total, terms=terms)
