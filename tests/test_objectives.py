from dataclasses import replace

import pytest
import torch

from intact.cells import CELLS, get_objective
from intact.models.world import WorldModel
from intact.objectives import Objective, compute_losses


def _window(cfg, b=4, w=6):
    g = torch.Generator().manual_seed(0)
    z = torch.randn(b, w, cfg.latent_dim, generator=g, requires_grad=True)
    a = torch.randn(b, w - 1, cfg.block_dim, generator=g)
    prev = torch.randn(b, cfg.block_dim, generator=g)
    return z, a, prev


def test_cells_declare_their_calls():
    lewm, intact = get_objective("lewm"), get_objective("goal_intact")
    assert not lewm.has_actor and lewm.local_weight == 0 and lewm.goal_weight == 0
    assert intact.has_actor
    assert (intact.forward_weight, intact.local_weight, intact.goal_weight) == (1.0, 0.1, 0.05)
    assert intact.goal_intent == "displacement"
    with pytest.raises(ValueError, match="allowed"):
        get_objective("nope")


def test_lewm_losses_have_no_actor_terms(tiny_cfg):
    model = WorldModel(replace(tiny_cfg, has_actor=False))
    z, a, prev = _window(tiny_cfg)
    terms = compute_losses(model, CELLS["lewm"], z, a, prev).terms
    assert set(terms) == {"forward", "sigreg", "total"}


def test_goal_call_gives_no_gradient_to_the_goal_occurrence(tiny_cfg):
    model = WorldModel(tiny_cfg)
    z, a, prev = _window(tiny_cfg)
    goal_only = Objective("g", forward_weight=0, sigreg_weight=0, goal_weight=1.0)
    compute_losses(model, goal_only, z, a, prev).total.backward()
    assert torch.all(z.grad[:, -1] == 0), "goal occurrence must be stop-gradient"
    assert torch.all(z.grad[:, :-1].abs().sum(-1) > 0), "current-state latents must get gradient"
    assert all(p.grad is not None for p in model.actor.parameters())


def test_waypoint_goal_call_is_also_stop_gradient(tiny_cfg):
    model = WorldModel(tiny_cfg)
    z, a, prev = _window(tiny_cfg)
    obj = Objective("w", forward_weight=0, sigreg_weight=0, goal_weight=1.0, goal_intent="waypoint")
    compute_losses(model, obj, z, a, prev).total.backward()
    assert torch.all(z.grad[:, -1] == 0)


def test_local_call_gives_gradient_to_the_successor(tiny_cfg):
    model = WorldModel(tiny_cfg)
    z, a, prev = _window(tiny_cfg)
    local_only = Objective("l", forward_weight=0, sigreg_weight=0, local_weight=1.0)
    compute_losses(model, local_only, z, a, prev).total.backward()
    assert torch.all(z.grad[:, 1:].abs().sum(-1) > 0), "every successor, the last frame too"


def test_goal_call_blocks_the_goal_frames_encoder_path(tiny_cfg):
    """Through the real encoder: only the goal frame is encoded with gradient, so any
    encoder gradient from the goal loss would have to come through the goal occurrence."""
    model = WorldModel(tiny_cfg)
    px = torch.randint(0, 255, (2, 6, 32, 32, 3), dtype=torch.uint8)
    _, a, prev = _window(tiny_cfg, b=2)
    with torch.no_grad():
        z_ctx = model.encode(px[:, :-1])
    z = torch.cat([z_ctx, model.encode(px[:, -1:])], dim=1)
    goal_only = Objective("g", forward_weight=0, sigreg_weight=0, goal_weight=1.0)
    compute_losses(model, goal_only, z, a, prev).total.backward()
    enc_grads = [p.grad for p in model.encoder.parameters()]
    assert all(g is None or torch.all(g == 0) for g in enc_grads)

    model.zero_grad()
    z = torch.cat([z_ctx, model.encode(px[:, -1:])], dim=1)
    local_only = Objective("l", forward_weight=0, sigreg_weight=0, local_weight=1.0)
    compute_losses(model, local_only, z, a, prev).total.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())


def test_no_term_ties_the_two_intents(tiny_cfg):
    obj = get_objective("goal_intact")
    model = WorldModel(tiny_cfg)
    z, a, prev = _window(tiny_cfg)
    terms = compute_losses(model, obj, z, a, prev).terms
    assert set(terms) == {"forward", "sigreg", "local_nll", "goal_nll", "total"}
    expected = (
        terms["forward"]
        + 0.02 * terms["sigreg"]
        + 0.1 * terms["local_nll"]
        + 0.05 * terms["goal_nll"]
    )
    assert torch.allclose(terms["total"], expected)


def test_overrides_are_validated():
    obj = get_objective("goal_intact").with_overrides(goal_weight=0.2)
    assert obj.goal_weight == 0.2
    with pytest.raises(ValueError, match="allowed"):
        get_objective("goal_intact").with_overrides(bogus=1.0)
