"""The planner matrix's planners: each one's trace identity, the guarded planners' guarantee
(never worse than the Direct plan under the model's own cost), CEM and plan-CEM on a
quadratic whose minimum is known, and seeded reproducibility."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from intact.models.world import WorldModel
from intact.planners import (
    PLANNERS,
    Budget,
    InferenceIdentityError,
    PlanningContext,
    episode_generator,
    make_planner,
    resolve_setting,
)
from intact.planners.base import direct_rollout

# (setting, entry, per-solve budget): the paper's identities are spelled out, not derived.
IDENTITIES: list[tuple[str, dict, Budget]] = [
    ("direct", {}, Budget(0, 0, 0)),
    ("random", {}, Budget(0, 0, 0)),
    ("pure_cem", {}, Budget(9000, 30, 9000)),  # LeWM 300 x 30
    ("pure_cem", {"samples": 128, "iterations": 3, "elites": 16}, Budget(384, 3, 384)),
    ("actor_cem", {"samples": 30, "iterations": 2, "elites": 5}, Budget(60, 2, 60)),
    ("plan_cem", {}, Budget(384, 3, 384)),
    ("plan_cem", {"trust": "l2", "sigma0": 0.5}, Budget(384, 3, 384)),
    ("plan_cem", {"trust": "actor_nll", "sigma0": 0.5}, Budget(384, 3, 384)),
    ("actor_particles", {}, Budget(128, 1, 128)),
    ("actor_particles", {"iterations": 3}, Budget(384, 3, 384)),
    ("guarded", {"variant": "A"}, Budget(3 * 130 + 1, 4, 384)),  # 384 sampled per solve
    ("guarded", {"variant": "B"}, Budget(3 * 258 + 1, 4, 768)),
    ("guarded", {"variant": "C"}, Budget(5 * 130 + 1, 6, 640)),
    ("guarded", {"variant": "D"}, Budget(3 * 130 + 1, 4, 384)),
    ("one_shot", {}, Budget(129, 1, 128)),
]
SAMPLING: list[tuple[str, dict]] = [(n, e) for n, e, b in IDENTITIES if b.sampled and n != "random"]
GUARDS: list[tuple[str, dict]] = [("guarded", {"variant": v}) for v in "ABCD"] + [("one_shot", {})]


def _ctx(model, b: int = 2, n: int = 2, seed: int = 0, gen_seed: int = 1) -> PlanningContext:
    d, blk = model.cfg.latent_dim, model.cfg.block_dim
    g = torch.Generator().manual_seed(seed)
    return PlanningContext(
        model=model,
        z_hist=torch.randn(b, n, d, generator=g),
        a_hist=torch.randn(b, n - 1, blk, generator=g),
        a_prev=torch.randn(b, blk, generator=g),
        z_goal=torch.randn(b, d, generator=g),
        generators=[episode_generator(gen_seed, i) for i in range(b)],
        action_low=-torch.ones(model.cfg.action_dim),
        action_high=torch.ones(model.cfg.action_dim),
    )


@pytest.fixture(scope="module")
def model(tiny_cfg):
    torch.manual_seed(0)
    return WorldModel(tiny_cfg).eval()


def test_every_registered_planner_has_an_identity():
    assert {n for n, _, _ in IDENTITIES} == set(PLANNERS)


@pytest.mark.parametrize(("name", "entry", "budget"), IDENTITIES)
def test_trace_identity(model, name, entry, budget):
    planner = make_planner(name, **entry)
    assert planner.budget() == budget
    ctx = _ctx(model)
    plan = planner.plan(ctx)
    assert plan.shape == (2, planner.horizon, model.cfg.block_dim)
    t = ctx.trace
    assert (t.planner_calls, t.candidates, t.cost_calls, t.sampled) == (
        1,
        budget.candidates,
        budget.cost_calls,
        budget.sampled,
    )
    planner.plan(ctx)  # the identity holds for a trace summed over solves too
    assert (ctx.trace.candidates, ctx.trace.sampled) == (2 * budget.candidates, 2 * budget.sampled)


@pytest.mark.parametrize(("name", "entry"), [("guarded", {}), ("plan_cem", {}), ("one_shot", {})])
def test_a_trace_that_disagrees_is_an_error(model, name, entry, monkeypatch):
    planner = make_planner(name, **entry)
    original = type(planner)._plan

    def one_more(self, c):
        out = original(self, c)
        c.score(out.unsqueeze(1))
        return out

    monkeypatch.setattr(type(planner), "_plan", one_more)
    with pytest.raises(InferenceIdentityError, match="declares per solve"):
        planner.plan(_ctx(model))


def test_planners_that_need_an_actor_refuse_a_model_without_one(tiny_cfg):
    from dataclasses import replace

    lewm = WorldModel(replace(tiny_cfg, has_actor=False)).eval()
    for name in ("actor_cem", "plan_cem", "actor_particles", "guarded", "one_shot"):
        with pytest.raises(InferenceIdentityError, match="actor"):
            make_planner(name).plan(_ctx(lewm))
    make_planner("pure_cem", samples=8, iterations=1, elites=2).plan(_ctx(lewm))


def _cost(ctx: PlanningContext, plan: torch.Tensor) -> torch.Tensor:
    """The model's own LeWM cost of one plan per episode (no penalty)."""
    return ctx.score(plan.unsqueeze(1))[:, 0]


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 3))
@pytest.mark.parametrize(("name", "entry"), GUARDS)
def test_guarded_never_returns_worse_than_direct(tiny_cfg, name, entry, seed, n):
    torch.manual_seed(seed)
    model = WorldModel(tiny_cfg).eval()
    ctx = _ctx(model, b=3, n=n, seed=seed, gen_seed=seed + 1)
    planner = make_planner(name, **entry)
    plan = planner.plan(ctx)
    with torch.inference_mode():
        direct = direct_rollout(ctx, planner.horizon).actions
        got, ref = _cost(ctx, plan), _cost(ctx, direct)
    assert torch.all(got <= ref + 1e-5 * (1 + ref.abs()))


class LinearWorld:
    """A fake world whose last predicted latent is W vec(A) + c, so the LeWM cost
    ||W vec(A) + c - z_goal||^2 is a quadratic with a known minimum. Its 'actor' proposes the
    same block at every step with std 0.5 (the plan planners start from)."""

    def __init__(self, horizon: int, proposal: torch.Tensor, seed: int = 0) -> None:
        g = torch.Generator().manual_seed(seed)
        self.block = proposal.numel()
        d = horizon * self.block
        self.w = torch.eye(d) + 0.1 * torch.randn(d, d, generator=g)
        self.c = torch.randn(d, generator=g)
        self.proposal = proposal
        self.actor = object()

        class cfg:
            action_dim, action_block, history = 1, proposal.numel(), 1
            block_dim, latent_dim = proposal.numel(), d

        self.cfg = cfg

    def imagine(self, z_hist, a_hist, candidates):
        z = candidates.flatten(2) @ self.w.T + self.c
        return z.unsqueeze(2).expand(-1, -1, candidates.shape[2], -1)

    def predict_next(self, z_hist, a_hist):
        return z_hist[:, -1]

    def goal_intent_at(self, z, z_goal, step):
        return z_goal - z

    def act(self, z, m, a_prev):
        mean = self.proposal.expand(z.shape[0], -1)
        return mean, torch.full_like(mean, 0.5).log()

    def optimum(self, goal: torch.Tensor) -> torch.Tensor:
        return torch.linalg.solve(self.w, goal - self.c)


def _linear_ctx(world: LinearWorld, goal: torch.Tensor, seed: int = 0) -> PlanningContext:
    d = world.cfg.latent_dim
    return PlanningContext(
        model=world,
        z_hist=torch.zeros(1, 1, d),
        a_hist=torch.zeros(1, 0, world.block),
        a_prev=torch.zeros(1, world.block),
        z_goal=goal.unsqueeze(0),
        generators=[episode_generator(seed, 0)],
        action_low=-torch.ones(1),
        action_high=torch.ones(1),
    )


@pytest.mark.parametrize(
    ("name", "entry"),
    [
        ("pure_cem", {"samples": 300, "iterations": 30, "elites": 30, "horizon": 3}),
        ("plan_cem", {"sigma0": 0.5, "samples": 128, "iterations": 25, "elites": 16, "horizon": 3}),
        ("actor_cem", {"samples": 128, "iterations": 25, "elites": 16, "horizon": 3}),
    ],
)
def test_cem_minimises_a_known_quadratic(name, entry):
    """The optimum is put one search radius or so from where each planner starts (CEM's
    std shrinks every refit, so a far optimum is a test of the radius, not of the search)."""
    world = LinearWorld(horizon=3, proposal=torch.tensor([0.3, -0.2]))
    optimum = torch.tensor([0.3, -0.2] * 3) + torch.tensor([0.4, -0.3, 0.2, 0.5, -0.4, 0.1])
    goal = world.w @ optimum + world.c
    plan = make_planner(name, **entry).plan(_linear_ctx(world, goal))
    assert torch.allclose(world.optimum(goal), optimum, atol=1e-5)
    assert torch.allclose(plan.flatten(), optimum, atol=0.05)


def test_l2_trust_pulls_plan_cem_to_the_penalised_minimum():
    """With W = I the penalised cost ||A - t||^2 + w ||A - P||^2 is minimal at
    (t + w P) / (1 + w): the trust term is part of what the search minimises."""
    world = LinearWorld(horizon=2, proposal=torch.tensor([0.5, 0.5]))
    world.w, world.c = torch.eye(4), torch.zeros(4)
    target = torch.tensor([-1.0, 1.0, 0.0, 2.0])
    planner = make_planner(
        "plan_cem", sigma0=0.5, trust="l2", trust_weight=1.0, iterations=25, horizon=2
    )
    plan = planner.plan(_linear_ctx(world, target))
    expected = (target + torch.full((4,), 0.5)) / 2
    assert torch.allclose(plan.flatten(), expected, atol=0.05)


def test_guarded_on_the_quadratic_improves_on_the_plan():
    world = LinearWorld(horizon=3, proposal=torch.tensor([0.3, -0.2]))
    ctx = _linear_ctx(world, world.c + 0.5)
    plan = make_planner("guarded", variant="A", horizon=3).plan(ctx)
    direct = direct_rollout(ctx, 3).actions
    assert _cost(ctx, plan) < _cost(ctx, direct)


@pytest.mark.parametrize(("name", "entry"), SAMPLING)
def test_seeds_make_sampling_planners_reproducible(model, name, entry):
    """Same seed: the same candidates scored and the same plan; another seed: other
    candidates (a guarded plan may still be the Direct plan under both)."""

    def run(seed: int) -> tuple[torch.Tensor, list[torch.Tensor]]:
        ctx, seen = _ctx(model, gen_seed=seed), []
        score = ctx.score

        def spy(cand, penalty=None):
            seen.append(cand.clone())
            return score(cand, penalty)

        ctx.score = spy
        return make_planner(name, **entry).plan(ctx), seen

    (a, sa), (b, sb), (_, sc) = run(5), run(5), run(6)
    assert torch.equal(a, b) and all(torch.equal(x, y) for x, y in zip(sa, sb, strict=True))
    assert not torch.equal(sa[0], sc[0])


def test_direct_plan_is_shared_by_the_plan_centred_planners(model):
    """With zero radius the plan-centred searches return the Direct plan itself."""
    direct = make_planner("direct").plan(_ctx(model))
    for name, entry in [("plan_cem", {"sigma0": 0.0}), ("guarded", {"sigma0": 0.0})]:
        assert torch.allclose(make_planner(name, **entry).plan(_ctx(model)), direct, atol=1e-6)


def test_one_shot_perturbations_stay_in_the_action_box(model):
    ctx = _ctx(model)
    captured = {}
    score = ctx.score

    def spy(cand, penalty=None):
        captured["cand"] = cand
        return score(cand, penalty)

    ctx.score = spy
    make_planner("one_shot", sigma=3.0).plan(ctx)
    raw = model.denormalize_block(captured["cand"][:, 1:])
    assert raw.min() >= -1 - 1e-5 and raw.max() <= 1 + 1e-5


@pytest.mark.parametrize(
    ("name", "entry", "match"),
    [
        ("guarded", {"variant": "E"}, "variant"),
        ("guarded", {"trust": "actor_nll"}, "trust"),
        ("guarded", {"smoothing": 1.5}, "smoothing"),
        ("plan_cem", {"sigma0": -0.1}, "sigma0"),
        ("plan_cem", {"trust": "l1"}, "trust"),
        ("plan_cem", {"samples": 0}, "samples"),
        ("actor_particles", {"elites": 200}, "elites"),
        ("one_shot", {"samples": 2.5}, "samples"),
        ("actor_cem", {"std_source": "prior"}, "std_source"),
        ("direct", {"execute_blocks": 6}, "execute_blocks"),
        ("direct", {"horizon": True}, "horizon"),
    ],
)
def test_bad_parameters_are_clear_value_errors(name, entry, match):
    with pytest.raises(ValueError, match=match):
        make_planner(name, **entry)


def test_named_settings_resolve_to_their_class():
    assert resolve_setting("plan_cem_s005", {"planner": "plan_cem", "sigma0": 0.05}) == (
        "plan_cem",
        {"sigma0": 0.05},
    )
    assert resolve_setting("direct", {}) == ("direct", {})
    p = make_planner("guarded_b", planner="guarded", variant="B")
    assert p.name == "guarded" and p.samples == 256
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("x", planner="nope")
    # ints and floats of the same value are the same parameter (and the same job id)
    assert (
        make_planner("plan_cem", sigma0=1).params() == make_planner("plan_cem", sigma0=1.0).params()
    )
