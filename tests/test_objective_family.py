"""The six factorial cells, the actor ablations and the sharing diagnostics: which losses
are on, where gradients flow, parameter counts and the grammar's feature vectors."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from intact.cells import CELLS, resolve_objective
from intact.diagnostics import actor_diagnostics
from intact.models.actor import SHARING, IntactPredictor
from intact.models.world import WorldModel
from intact.objectives import (
    Objective,
    compute_losses,
    endpoint_nll,
    intent_inputs,
    linearity_loss,
    local_intent,
)
from intact.presets import get_preset

SIX = ["lewm", "inverse", "waypoint_intent", "goal_intent", "waypoint_intact", "goal_intact"]


def _window(cfg, b=4, w=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(b, w, cfg.latent_dim, generator=g, requires_grad=True)
    a = torch.randn(b, w - 1, cfg.block_dim, generator=g)
    prev = torch.randn(b, cfg.block_dim, generator=g)
    return z, a, prev


def _model(cfg, obj: Objective) -> WorldModel:
    torch.manual_seed(0)
    return WorldModel(replace(cfg, has_actor=obj.has_actor, **obj.model_options()))


def test_the_six_cells_and_their_default_weights():
    assert sorted(CELLS) == sorted(SIX)
    w = {
        n: (c.forward_weight, c.sigreg_weight, c.local_weight, c.goal_weight)
        for n, c in CELLS.items()
    }
    assert w["lewm"] == (1.0, 0.02, 0.0, 0.0)
    assert w["inverse"] == (1.0, 0.02, 0.1, 0.0)
    assert w["waypoint_intent"] == w["goal_intent"] == (1.0, 0.02, 0.0, 0.05)
    assert w["waypoint_intact"] == w["goal_intact"] == (1.0, 0.02, 0.1, 0.05)
    assert (
        CELLS["waypoint_intent"].goal_intent == CELLS["waypoint_intact"].goal_intent == ("waypoint")
    )
    assert CELLS["goal_intent"].goal_intent == CELLS["goal_intact"].goal_intent == "displacement"


@pytest.mark.parametrize(
    "cell, expected",
    [
        ("lewm", {"forward", "sigreg"}),
        ("inverse", {"forward", "sigreg", "local_nll"}),
        ("waypoint_intent", {"forward", "sigreg", "goal_nll"}),
        ("goal_intent", {"forward", "sigreg", "goal_nll"}),
        ("waypoint_intact", {"forward", "sigreg", "local_nll", "goal_nll"}),
        ("goal_intact", {"forward", "sigreg", "local_nll", "goal_nll"}),
    ],
)
def test_each_cell_turns_on_exactly_its_losses(tiny_cfg, cell, expected):
    obj = CELLS[cell]
    model = _model(tiny_cfg, obj)
    z, a, prev = _window(tiny_cfg)
    terms = compute_losses(model, obj, z, a, prev).terms
    assert set(terms) - {"total"} == expected
    total = sum(
        getattr(obj, f"{k.removesuffix('_nll')}_weight") * v
        for k, v in terms.items()
        if k != "total"
    )
    assert torch.allclose(terms["total"], total)
    if cell == "lewm":  # no actor at all: no parameters, and no call is possible
        assert model.actor is None and model.actor_parameters() == 0
        with pytest.raises(RuntimeError, match="without an INTACT Predictor"):
            model.act(z[:, 0], z[:, 0], prev)
    if "goal_nll" in terms:  # the goal occurrence never gets gradient through the goal call
        (g,) = torch.autograd.grad(terms["goal_nll"], z, retain_graph=True)
        assert torch.all(g[:, -1] == 0) and torch.all(g[:, :-1].abs().sum(-1) > 0)
    if "local_nll" in terms:  # the physical successor is attached, the last frame too
        (g,) = torch.autograd.grad(terms["local_nll"], z, retain_graph=True)
        assert torch.all(g[:, 1:].abs().sum(-1) > 0)


def test_inverse_cell_never_makes_a_goal_call(tiny_cfg, monkeypatch):
    obj = CELLS["inverse"]
    model = _model(tiny_cfg, obj)
    calls = []
    real = model.act
    monkeypatch.setattr(model, "act", lambda *a, **k: calls.append(a[3]) or real(*a, **k))
    z, a, prev = _window(tiny_cfg)
    compute_losses(model, obj, z, a, prev)
    assert calls == ["local"]


def test_goal_branch_controls(tiny_cfg):
    z, a, prev = _window(tiny_cfg)
    goal_only = Objective("g", forward_weight=0, sigreg_weight=0, goal_weight=1.0)
    model = _model(tiny_cfg, goal_only)
    joint = replace(goal_only, goal_branch="joint")
    (g,) = torch.autograd.grad(compute_losses(model, joint, z, a, prev).total, z)
    assert torch.all(g[:, -1].abs().sum(-1) > 0), "joint: the goal occurrence is attached"
    detached = replace(goal_only, goal_branch="detached")
    total = compute_losses(model, detached, z, a, prev).total
    assert not total.requires_grad or torch.autograd.grad(total, z, allow_unused=True)[0] is None
    grads = torch.autograd.grad(total, list(model.actor.parameters()))
    assert any(gr.abs().sum() > 0 for gr in grads), "the actor still learns"


# -- actor sharing ----------------------------------------------------------------------------
@pytest.mark.parametrize("block_dim", [10, 25])
@pytest.mark.parametrize("preset", ["paper", "laptop"])
def test_sharing_variants_parameter_counts(preset, block_dim):
    cfg = get_preset(preset).model
    counts = {
        s: sum(
            p.numel()
            for p in IntactPredictor(
                cfg.latent_dim, block_dim, cfg.actor_width, cfg.actor_layers, sharing=s
            ).parameters()
        )
        for s in SHARING
    }
    shared = counts["shared"]
    for s in ("condition_token", "two_outputs", "independent_matched"):
        assert abs(counts[s] / shared - 1) < 0.0012, (s, counts[s], shared)
    assert counts["independent_double"] == 2 * shared
    if preset == "paper" and block_dim == 10:  # the paper's 3.11M, within 2%
        assert shared == pytest.approx(3.11e6, rel=0.02)


def test_sharing_variants_route_the_two_calls(tiny_cfg):
    d, b = tiny_cfg.latent_dim, tiny_cfg.block_dim
    g = torch.Generator().manual_seed(0)
    z, m, prev = (torch.randn(5, n, generator=g) for n in (d, d, b))
    outs = {}
    for s in SHARING:
        torch.manual_seed(0)
        actor = IntactPredictor(d, b, 32, 2, sharing=s)
        with torch.no_grad():
            for p in actor.parameters():  # break LayerNorm/zero symmetry
                p.add_(0.1 * torch.randn(p.shape, generator=g))
        outs[s] = [actor(z, m, prev, call)[0] for call in ("local", "goal")]
        if s == "two_outputs":
            assert actor.net.trunk is not None and len(actor.net.heads) == 2
        if s.startswith("independent"):
            shared_ids = {id(p) for p in actor.net.parameters()}
            assert not shared_ids & {id(p) for p in actor.local_net.parameters()}
    assert torch.equal(*outs["shared"])
    for s in SHARING[1:]:
        assert not torch.allclose(*outs[s]), s


# -- intent grammar ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    "cid, condition, interaction",
    [
        ("A", "endpoint", "matched"),
        ("B", "endpoint", "omitted"),
        ("G", "endpoint", "centred"),
        ("C", "displacement", "matched"),
        ("D", "displacement", "omitted"),
    ],
)
def test_grammar_variants_build_the_papers_feature_vectors(cid, condition, interaction):
    """Table intent_grammar: A-D and G on the waypoint displacement m = q - z (E and F are
    C and D with the full goal displacement as m)."""
    d, b = 3, 4
    actor = IntactPredictor(d, b, 8, 1, condition=condition, interaction=interaction)
    z = torch.tensor([[1.0, 2.0, 3.0]])
    m = torch.tensor([[0.5, -1.0, 2.0]])
    q = z + m
    emb = torch.tensor([[9.0, 9.0, 9.0]])
    expected = {
        "A": [z, q, z * q, emb],
        "B": [z, q, emb],
        "G": [z, q, z * (q - z), emb],
        "C": [z, m, z * m, emb],
        "D": [z, m, emb],
    }[cid]
    assert torch.allclose(actor.features(z, m, emb), torch.cat(expected, dim=-1))
    assert actor.net.trunk[0].in_features == len(expected) * d


def test_unknown_ablation_values_name_the_allowed_ones():
    with pytest.raises(ValueError, match="independent_matched"):
        Objective("x", actor_sharing="indep")
    with pytest.raises(ValueError, match="endpoint"):
        Objective("x", actor_condition="q")
    with pytest.raises(ValueError, match="probability"):
        Objective("x", local_weight=0.1, endpoint_p=1.5)
    with pytest.raises(ValueError, match="need local or goal"):
        Objective("x", endpoint_p=0.5)
    with pytest.raises(ValueError, match=">= 0"):
        resolve_objective("goal_intact", None, {"sigreg_weight": -1})


# -- linearity and Bernoulli endpoints ---------------------------------------------------------
def test_linearity_penalties():
    t = torch.linspace(0, 1, 6).view(1, 6, 1)
    start, goal = torch.tensor([0.0, 0.0]), torch.tensor([4.0, 2.0])
    straight = start + t * (goal - start)
    assert linearity_loss(straight, "strict") == 0
    assert linearity_loss(straight, "flexible") < 1e-12
    uneven = start + t.pow(2) * (goal - start)  # on the chord, unequal progress
    assert linearity_loss(uneven, "flexible") < 1e-12
    assert linearity_loss(uneven, "strict") > 0
    detour = straight.clone()
    detour[:, 2:4] += torch.tensor([1.0, -2.0])
    z = detour.clone().requires_grad_(True)
    loss = linearity_loss(z, "flexible")
    assert loss > 0
    (g,) = torch.autograd.grad(loss, z)
    assert g[:, 2:4].abs().sum() > 0, "the penalty shapes the latents (the encoder)"


def test_linearity_term_joins_the_objective(tiny_cfg):
    obj = replace(CELLS["inverse"], linearity_weight=0.3, linearity_kind="strict")
    model = _model(tiny_cfg, obj)
    z, a, prev = _window(tiny_cfg)
    terms = compute_losses(model, obj, z, a, prev).terms
    assert "linearity" in terms
    assert torch.allclose(
        terms["total"],
        terms["forward"]
        + 0.02 * terms["sigreg"]
        + 0.1 * terms["local_nll"]
        + 0.3 * terms["linearity"],
    )


def test_bernoulli_endpoints_pick_one_call_per_transition(tiny_cfg):
    obj = CELLS["goal_intact"]
    model = _model(tiny_cfg, obj)
    z, a, prev = _window(tiny_cfg)
    z_k, z_next, p, target = intent_inputs(z, a, prev)
    m_local = local_intent(z_k, z_next)
    m_goal = z[:, -1:].detach() - z_k
    full = compute_losses(model, replace(obj, forward_weight=0, sigreg_weight=0), z, a, prev)
    gen = torch.Generator().manual_seed(0)
    at0 = endpoint_nll(model, z_k, m_local, m_goal, p, target, 0.0, gen)
    at1 = endpoint_nll(model, z_k, m_local, m_goal, p, target, 1.0, gen)
    assert torch.allclose(at0, full.terms["local_nll"])
    assert torch.allclose(at1, full.terms["goal_nll"])
    terms = compute_losses(model, replace(obj, endpoint_p=0.3), z, a, prev, gen).terms
    assert "endpoint_nll" in terms and "local_nll" not in terms and "goal_nll" not in terms


# -- sharing diagnostics ---------------------------------------------------------------------
def test_sharing_diagnostics_by_construction(tiny_cfg):
    z, a, prev = _window(tiny_cfg, b=8)
    got = {}
    for s in ("shared", "two_outputs", "independent_matched"):
        obj = replace(CELLS["waypoint_intact"], actor_sharing=s)
        model = _model(tiny_cfg, obj).eval()
        got[s] = actor_diagnostics(model, obj, z, a, prev)
        if s == "two_outputs":  # the trunk (and embedder) share over all actor parameters
            heads = sum(p.numel() for p in model.actor.net.heads.parameters())
            frac = 1 - heads / model.actor_parameters()
            assert got[s]["shared_fraction"] == pytest.approx(frac, abs=0.01)
    assert got["shared"]["shared_fraction"] > 0.95
    assert got["independent_matched"]["shared_fraction"] == 0
    assert got["independent_matched"]["grad_cosine"] == 0
    assert -1 <= got["shared"]["grad_cosine"] <= 1 and got["shared"]["grad_cosine"] != 0
    for d in got.values():
        assert d["shuffle_goal_mae"] > 0 and d["consistency_mse"] > 0
    assert z.grad is None, "diagnostics never reach the latents"


def test_diagnostics_do_not_exist_without_an_actor(tiny_cfg):
    z, a, prev = _window(tiny_cfg)
    assert actor_diagnostics(_model(tiny_cfg, CELLS["lewm"]), CELLS["lewm"], z, a, prev) == {}
