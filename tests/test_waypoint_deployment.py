"""A waypoint checkpoint deploys the coordinate it was trained on (issue 12, items 1-2).

Training feeds the waypoint actor (sg(z_g) - z_k) / (H - k); every planner that calls the
actor must feed the same, with the 1/h phase restarting at each re-plan, read from the
checkpoint's own objective and window length."""

from __future__ import annotations

import pytest
import torch

from intact.cells import get_objective
from intact.jobs import dataset_job, train_job
from intact.objectives import goal_intent
from intact.planners import PlanningContext, make_planner
from intact.planners.base import actor_nll_trust
from intact.train import load_checkpoint


@pytest.fixture(scope="module")
def waypoint_checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("waypoint")
    dataset_job(root / "data", preset="smoke", seed=0)
    res = train_job(
        out_dir=root / "ckpt",
        dataset_dir=root / "data",
        preset="smoke",
        objective="waypoint_intact",
        seed=0,
    )
    return res.checkpoints[-1].path


def _latents(model, b: int = 4, w: int = 6, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(b, w, model.cfg.latent_dim, generator=g)


def test_waypoint_cells_default_to_the_endpoint_grammar():
    for name in ("waypoint_intent", "waypoint_intact"):
        o = get_objective(name)
        assert (o.actor_condition, o.actor_interaction) == ("endpoint", "matched")
    assert get_objective("goal_intact").actor_condition == "displacement"


def test_deployed_condition_equals_the_training_condition(waypoint_checkpoint):
    model, meta = load_checkpoint(waypoint_checkpoint)
    assert (model.goal_intent, model.intent_horizon) == ("waypoint", meta["train"]["frames"] - 1)
    z = _latents(model, w=meta["train"]["frames"])
    h = z.shape[1] - 1
    trained = goal_intent(z[:, :h], z[:, -1], "waypoint")  # (B, H, d), what the loss feeds
    for k in range(h):
        deployed = model.goal_intent_at(z[:, k], z[:, -1], k)
        assert torch.allclose(deployed, trained[:, k]), k
    # at the first block the deployed intent is 1/H of the raw displacement, not all of it
    raw = z[:, -1] - z[:, 0]
    assert torch.allclose(model.goal_intent_at(z[:, 0], z[:, -1], 0) * h, raw, atol=1e-6)


def _spy(model, monkeypatch) -> list[tuple[torch.Tensor, torch.Tensor]]:
    calls: list[tuple[torch.Tensor, torch.Tensor]] = []
    act = model.act

    def spying(z, m, a_prev, call="goal"):
        calls.append((z.clone(), m.clone()))
        return act(z, m, a_prev, call)

    monkeypatch.setattr(model, "act", spying)
    return calls


def _ctx(model, b: int = 3) -> PlanningContext:
    g = torch.Generator().manual_seed(3)
    d, blk = model.cfg.latent_dim, model.cfg.block_dim
    return PlanningContext(
        model=model,
        z_hist=torch.randn(b, 2, d, generator=g),
        a_hist=torch.randn(b, 1, blk, generator=g),
        a_prev=torch.randn(b, blk, generator=g),
        z_goal=torch.randn(b, d, generator=g),
        generators=[torch.Generator().manual_seed(1 + i) for i in range(b)],
        action_low=-torch.ones(model.cfg.action_dim),
        action_high=torch.ones(model.cfg.action_dim),
    )


def test_direct_rollout_feeds_the_waypoint_share_at_every_step(waypoint_checkpoint, monkeypatch):
    model, _ = load_checkpoint(waypoint_checkpoint)
    ctx = _ctx(model)
    calls = _spy(model, monkeypatch)
    make_planner("direct").plan(ctx)
    horizon = model.intent_horizon
    assert len(calls) == 5
    for k, (z, m) in enumerate(calls):
        want = (ctx.z_goal - z) / (horizon - k)
        assert torch.allclose(m, want, atol=1e-6), k


def test_actor_nll_trust_judges_each_block_with_its_own_phase(waypoint_checkpoint, monkeypatch):
    model, _ = load_checkpoint(waypoint_checkpoint)
    ctx = _ctx(model, b=2)
    k, horizon, blk = 3, 5, model.cfg.block_dim
    cand = torch.randn(2, k, horizon, blk, generator=torch.Generator().manual_seed(5))
    z_pred = model.imagine(ctx.z_hist, ctx.a_hist, cand)
    calls = _spy(model, monkeypatch)
    actor_nll_trust(ctx, 1.0)(cand, z_pred)
    ((z, m),) = calls
    steps = torch.arange(horizon).repeat(2 * k)  # rows are (B, K, H) flattened
    remaining = (model.intent_horizon - steps).clamp_min(1).unsqueeze(1).float()
    goal = ctx.z_goal.repeat_interleave(k * horizon, dim=0)
    assert torch.allclose(m, (goal - z) / remaining, atol=1e-6)


def test_displacement_models_deploy_the_raw_displacement(tiny_cfg):
    from intact.models.world import WorldModel

    model = WorldModel(tiny_cfg).eval()
    model.set_goal_intent("displacement", 5)
    z = _latents(model)
    for k in range(5):
        assert torch.equal(model.goal_intent_at(z[:, k], z[:, -1], k), z[:, -1] - z[:, k])
