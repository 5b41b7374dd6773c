from dataclasses import replace

import pytest
import torch

from intact.models.world import WorldModel
from intact.planners import (
    InferenceIdentityError,
    PlanningContext,
    episode_generator,
    make_planner,
)


def _ctx(model, b=3, n=2):
    d, blk = model.cfg.latent_dim, model.cfg.block_dim
    g = torch.Generator().manual_seed(0)
    return PlanningContext(
        model=model,
        z_hist=torch.randn(b, n, d, generator=g),
        a_hist=torch.randn(b, n - 1, blk, generator=g),
        a_prev=torch.randn(b, blk, generator=g),
        z_goal=torch.randn(b, d, generator=g),
        generators=[episode_generator(1, i) for i in range(b)],
        action_low=-torch.ones(model.cfg.action_dim),
        action_high=torch.ones(model.cfg.action_dim),
    )


def test_direct_scores_no_candidate_and_calls_no_cost(tiny_cfg):
    model = WorldModel(tiny_cfg).eval()
    ctx = _ctx(model)
    plan = make_planner("direct").plan(ctx)
    assert plan.shape == (3, 5, tiny_cfg.block_dim)
    assert (ctx.trace.candidates, ctx.trace.cost_calls, ctx.trace.planner_calls) == (0, 0, 1)


def test_direct_plan_is_the_actor_mean_rollout(tiny_cfg):
    model = WorldModel(tiny_cfg).eval()
    ctx = _ctx(model, b=1, n=1)
    plan = make_planner("direct", horizon=2).plan(ctx)
    z0 = ctx.z_hist[:, -1]
    a0, _ = model.act(z0, ctx.z_goal - z0, ctx.a_prev)
    z1 = model.predict_next(ctx.z_hist, a0.unsqueeze(1))
    a1, _ = model.act(z1, ctx.z_goal - z1, a0)
    assert torch.allclose(plan[:, 0], a0) and torch.allclose(plan[:, 1], a1, atol=1e-6)


def test_direct_raises_when_its_trace_shows_a_candidate(tiny_cfg, monkeypatch):
    from intact.planners.direct import DirectPlanner

    model = WorldModel(tiny_cfg).eval()
    ctx = _ctx(model)
    original = DirectPlanner._plan

    def cheating(self, c):
        c.score(torch.zeros(c.batch, 1, self.horizon, c.a_prev.shape[-1]))
        return original(self, c)

    monkeypatch.setattr(DirectPlanner, "_plan", cheating)
    with pytest.raises(InferenceIdentityError, match="candidates"):
        make_planner("direct").plan(ctx)


def test_direct_refuses_a_model_without_actor(tiny_cfg):
    model = WorldModel(replace(tiny_cfg, has_actor=False)).eval()
    with pytest.raises(InferenceIdentityError, match="actor"):
        make_planner("direct").plan(_ctx(model))


class _QuadraticWorld:
    """A 'world model' whose last predicted latent is the flattened action sequence, so the
    LeWM cost is ||A - target||^2 with a known minimum at the target."""

    class cfg:
        action_dim, action_block, history = 1, 2, 3

    actor = None

    def imagine(self, z_hist, a_hist, candidates):
        flat = candidates.flatten(2)
        return flat.unsqueeze(2).expand(-1, -1, candidates.shape[2], -1)


def test_cem_finds_the_minimum_of_a_known_quadratic():
    target = torch.tensor([[0.5, -0.3, 0.8, -1.0, 0.2, 0.0]])
    ctx = PlanningContext(
        model=_QuadraticWorld(),
        z_hist=torch.zeros(1, 1, 6),
        a_hist=torch.zeros(1, 0, 2),
        a_prev=torch.zeros(1, 2),
        z_goal=target,
        generators=[episode_generator(0, 0)],
        action_low=-torch.ones(1),
        action_high=torch.ones(1),
    )
    planner = make_planner("pure_cem", samples=300, iterations=30, elites=30, horizon=3)
    plan = planner.plan(ctx)
    assert torch.allclose(plan.flatten(1), target, atol=0.05)
    assert ctx.trace.candidates == 300 * 30 and ctx.trace.cost_calls == 30
    assert planner.execute_blocks == 3  # LeWM: all planned blocks run before replanning


def test_cem_candidate_zero_is_the_mean(tiny_cfg):
    """With one iteration and one elite equal to the mean when the mean is optimal."""
    ctx = PlanningContext(
        model=_QuadraticWorld(),
        z_hist=torch.zeros(1, 1, 4),
        a_hist=torch.zeros(1, 0, 2),
        a_prev=torch.zeros(1, 2),
        z_goal=torch.zeros(1, 4),
        generators=[episode_generator(0, 0)],
        action_low=-torch.ones(1),
        action_high=torch.ones(1),
    )
    plan = make_planner("pure_cem", samples=8, iterations=1, elites=1, horizon=2).plan(ctx)
    assert torch.all(plan == 0)


def test_random_planner_stays_in_the_action_box(tiny_cfg):
    model = WorldModel(tiny_cfg).eval()
    ctx = _ctx(model)
    plan = make_planner("random", horizon=4).plan(ctx)
    raw = model.denormalize_block(plan)
    assert raw.min() >= -1 - 1e-5 and raw.max() <= 1 + 1e-5
    assert ctx.trace.candidates == 0


def test_unknown_planner_and_bad_params_are_clear():
    with pytest.raises(ValueError, match="allowed"):
        make_planner("nope")
    with pytest.raises(ValueError, match="elites"):
        make_planner("pure_cem", samples=10, elites=20)
    with pytest.raises(ValueError, match="bad parameters"):
        make_planner("direct", samples=3)
