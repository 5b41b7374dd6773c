"""Mechanism measurements of the actor-sharing study (paper table
`actor_sharing_diagnostics`), taken on a fixed batch at the end of every training epoch.

- shared_fraction: the fraction of actor parameters (elements) that both the local and the
  goal (deployment) likelihood give a non-zero gradient: 1 for one shared network, the
  trunk's share for two heads, 0 for independent networks;
- grad_cosine: the cosine between those two gradients in the actor's full parameter
  coordinates (0 by construction when the networks are disjoint);
- shuffle_goal_mae: the mean absolute change of the goal call's mean action (z-scored
  units) when goals are permuted across the batch: how much the actor uses its condition;
- consistency_mse: ||F(z_t, mu(z_t, q_t)) - q_t||^2 averaged over latent dimensions, with
  q_t = z_t + m_goal the deployment endpoint, F the Forward Predictor from z_t alone.

Both likelihoods are measured whatever the cell trains (a goal-only cell still has a
local-call gradient to compare), as the paper does. Everything runs on detached latents
with the model in eval mode, and touches no random generator, so taking the measurements
never changes a checkpoint.
"""

from __future__ import annotations

import torch
from torch import Tensor

from intact.models.world import WorldModel
from intact.objectives import (
    Objective,
    action_nll,
    goal_intent,
    intent_inputs,
    local_intent,
)

DIAGNOSTICS: tuple[str, ...] = (
    "shared_fraction",
    "grad_cosine",
    "shuffle_goal_mae",
    "consistency_mse",
    "local_nll",
    "goal_nll",
)


def _flat(grads: tuple[Tensor | None, ...], params: list[torch.nn.Parameter]) -> Tensor:
    return torch.cat(
        [
            (g if g is not None else torch.zeros_like(p)).reshape(-1)
            for g, p in zip(grads, params, strict=True)
        ]
    )


def actor_diagnostics(
    model: WorldModel, objective: Objective, z: Tensor, actions: Tensor, a_prev0: Tensor
) -> dict[str, float]:
    """The four sharing diagnostics plus both likelihoods on one batch of windows.

    z (B, W, d) latents, actions (B, W-1, block), a_prev0 (B, block), all z-scored. Returns
    {} for a model without an actor (LeWM)."""
    if model.actor is None:
        return {}
    z = z.detach()
    z_k, z_next, prev, target = intent_inputs(z, actions, a_prev0)
    m_local = local_intent(z_k, z_next)
    m_goal = goal_intent(z_k, z[:, -1], objective.goal_intent)
    params = [p for p in model.actor.parameters() if p.requires_grad]
    with torch.enable_grad():
        l_local = action_nll(model, z_k, m_local, prev, target, "local")
        l_goal = action_nll(model, z_k, m_goal, prev, target, "goal")
        g_local = _flat(torch.autograd.grad(l_local, params, allow_unused=True), params)
        g_goal = _flat(torch.autograd.grad(l_goal, params, allow_unused=True), params)
    both = ((g_local != 0) & (g_goal != 0)).sum().item()
    norm = g_local.norm() * g_goal.norm()
    cosine = float((g_local @ g_goal) / norm) if norm > 0 else 0.0

    with torch.no_grad():
        zf, prevf = z_k.flatten(0, 1), prev.flatten(0, 1)
        mean, _ = model.act(zf, m_goal.flatten(0, 1), prevf, "goal")
        # every window gets another window's goal (a fixed derangement: roll by one)
        m_shuffled = goal_intent(z_k, z[:, -1].roll(1, dims=0), objective.goal_intent)
        mean_shuffled, _ = model.act(zf, m_shuffled.flatten(0, 1), prevf, "goal")
        q = zf + m_goal.flatten(0, 1)
        pred = model.predict(zf.unsqueeze(1), mean.unsqueeze(1))[:, 0]
    return {
        "shared_fraction": both / g_local.numel(),
        "grad_cosine": cosine,
        "shuffle_goal_mae": float((mean - mean_shuffled).abs().mean()),
        "consistency_mse": float((pred - q).pow(2).mean()),
        "local_nll": float(l_local.detach()),
        "goal_nll": float(l_goal.detach()),
    }
