"""Per-episode sampling streams (issue 12, item 7): an episode's outcome does not depend on
how many episodes share its evaluation job, because every episode draws from its own
generator keyed by (evaluation seed, episode index, planner seed), not from one generator
shared by the batch of running episodes."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from intact.jobs import dataset_job, evaluate_job, train_job
from intact.models.world import WorldModel
from intact.planners import PlanningContext, episode_generator, episode_seed, make_planner
from orchestrator.matrix.graph import expand
from orchestrator.matrix.load import load_matrix

ROOT = Path(__file__).resolve().parent.parent
FEW, MANY = 6, 15  # episodes of the small and the large job (MANY pairs in the manifest)
SMALL = {"samples": 16, "iterations": 2, "elites": 4}
SETTINGS: list[tuple[str, dict]] = [
    ("pure_cem", SMALL),
    ("actor_cem", SMALL),
    ("plan_cem", SMALL),
    ("plan_cem", {**SMALL, "trust": "actor_nll"}),
    ("actor_particles", {"samples": 16, "iterations": 1, "elites": 4}),
    ("actor_particles", {"samples": 16, "iterations": 3, "elites": 4}),
    *[("guarded", {"variant": v, **SMALL}) for v in "ABCD"],
    # D's L2 trust keeps the Direct plan on the toy checkpoint whatever is drawn; without
    # it D's actor-std sampling decides the plan
    ("guarded", {"variant": "D", **SMALL, "trust": "none"}),
    ("one_shot", {"samples": 16}),
    ("random", {}),
]


@pytest.fixture(scope="module")
def toy(tmp_path_factory, toy_preset) -> Iterator[dict]:
    """A toy TwoRoom dataset with MANY official pairs per seed and a goal-INTACT checkpoint
    trained on it (seconds)."""
    preset = replace(toy_preset, data=replace(toy_preset.data, pairs_per_seed=MANY))
    root = tmp_path_factory.mktemp("streams")
    dataset_job(root / "data", preset=preset, seed=0)
    res = train_job(dataset_dir=root / "data", out_dir=root / "ckpt", preset=preset, seed=0)
    threads = torch.get_num_threads()  # the evaluations below set one thread
    yield {"data": root / "data", "ckpt": res.checkpoints[-1].path}
    torch.set_num_threads(threads)


def _run(toy: dict, name: str, entry: dict, episodes: int, eval_seed: int = 1) -> list[dict]:
    return evaluate_job(
        checkpoint=toy["ckpt"],
        dataset_dir=toy["data"],
        planner=name,
        planner_params=entry,
        eval_seed=eval_seed,
        episodes=episodes,
        threads=1,  # tiny batches: one thread is fastest, and no spinning on a shared CPU
    )


def _outcomes(records: list[dict]) -> list[tuple]:
    return [(r["episode"], r["success"], r["steps"], r["planner_calls"]) for r in records]


def _label(name: str, entry: dict) -> str:
    extra = {k: v for k, v in entry.items() if SMALL.get(k) != v}
    return "-".join([name, *(f"{k}={v}" for k, v in extra.items())])


@pytest.mark.parametrize(("name", "entry"), SETTINGS, ids=[_label(*s) for s in SETTINGS])
def test_episode_outcomes_do_not_depend_on_the_job_size(toy, name, entry):
    """Episodes 0..FEW-1 of a FEW-episode job and of a MANY-episode job are the same
    episodes: same success, steps and planner calls (exactly) and the same final distance.
    The distance is compared to 1e-6 relative, not bit for bit, so only a last-bit change
    of a batched float kernel over another batch size is forgiven; another stream moves
    the executed actions and therefore the distance by far more."""
    few, many = _run(toy, name, entry, FEW), _run(toy, name, entry, MANY)
    assert len(many) == MANY
    assert _outcomes(few) == _outcomes(many[:FEW])
    for a, b in zip(few, many[:FEW], strict=True):
        assert a["final_distance"] == pytest.approx(b["final_distance"], rel=1e-6, abs=1e-9)


def test_the_planner_seed_keys_the_streams(toy):
    """Another planner seed draws other candidates, so the executed actions and final
    distances change; `seed: 0` is the default. Every key of the stream matters."""
    entry = {"samples": 16, "iterations": 2, "elites": 4}
    dist = lambda rs: [r["final_distance"] for r in rs]  # noqa: E731
    base = _run(toy, "pure_cem", entry, FEW)
    assert dist(base) == dist(_run(toy, "pure_cem", {**entry, "seed": 0}, FEW))
    reseeded = _run(toy, "pure_cem", {**entry, "seed": 1}, FEW)
    assert dist(reseeded) != dist(base)
    assert all('"seed": 1' in r["planner_params"] for r in reseeded)
    keys = [(1, 0, 0), (2, 0, 0), (1, 1, 0), (1, 0, 1), (0, 1, 0), (0, 0, 1)]
    assert len({episode_seed(*k) for k in keys}) == len(keys)


def test_each_row_draws_from_its_own_episode_stream(tiny_cfg):
    """Row b of `noise` and `uniform` is what a one-row context of episode b alone would
    draw, and `noise` still counts k sampled sequences per episode."""
    model = WorldModel(tiny_cfg).eval()
    d, blk = tiny_cfg.latent_dim, tiny_cfg.block_dim

    def ctx(episodes: list[int]) -> PlanningContext:
        b = len(episodes)
        return PlanningContext(
            model=model,
            z_hist=torch.zeros(b, 1, d),
            a_hist=torch.zeros(b, 0, blk),
            a_prev=torch.zeros(b, blk),
            z_goal=torch.zeros(b, d),
            generators=[episode_generator(3, e, 0) for e in episodes],
            action_low=-torch.ones(tiny_cfg.action_dim),
            action_high=torch.ones(tiny_cfg.action_dim),
        )

    batch = ctx([0, 1, 2])
    noise, uniform = batch.noise(4, 2), batch.uniform((2, 3))
    assert noise.shape == (3, 4, 2, blk) and uniform.shape == (3, 2, 3)
    assert batch.trace.sampled == 4
    for e in range(3):
        alone = ctx([e])
        assert torch.equal(alone.noise(4, 2)[0], noise[e])
        assert torch.equal(alone.uniform((2, 3))[0], uniform[e])
    assert not torch.equal(noise[0], noise[1])
    with pytest.raises(ValueError, match="one generator per episode row"):
        PlanningContext(**{**batch.__dict__, "generators": batch.generators[:2]})


def test_the_seed_parameter_keeps_default_job_ids(tmp_path):
    """`seed: 0` spelled out keeps every job id (a default stays out of the config);
    another seed is another job; a planner that draws nothing takes no seed."""
    laptop = ROOT / "matrices" / "planner-matrix-laptop.yaml"
    text = laptop.read_text()
    line = "    guarded_a: {planner: guarded, variant: A}"
    assert line in text

    def ids(entry_line: str) -> set[str]:
        p = tmp_path / "m.yaml"
        p.write_text(text.replace(line, entry_line))
        return {e.job("00" * 32, "c0").id for e in expand(load_matrix(p).spec, code="c0").evals}

    before = ids(line)
    assert ids("    guarded_a: {planner: guarded, variant: A, seed: 0}") == before
    assert ids("    guarded_a: {planner: guarded, variant: A, seed: 7}") != before
    assert make_planner("guarded", seed=7).params()["seed"] == 7
    assert "seed" not in make_planner("direct").params()
    with pytest.raises(ValueError, match="seed"):
        make_planner("direct", seed=1)
    with pytest.raises(ValueError, match="seed"):
        make_planner("pure_cem", seed=-1)


@pytest.mark.parametrize("name", ["pure_cem", "direct", "random"])
def test_shards_of_an_evaluation_give_the_whole_ones_records(toy, name):
    """Episodes FEW..MANY-1 as a job of their own (`first_episode`) are the episodes of the
    whole job: the same indices, pairs, outcomes and planner calls, the final distance to
    the same 1e-6 as above; with the first FEW they make every record of the whole."""
    entry = SMALL if name == "pure_cem" else {}
    whole = _run(toy, name, entry, MANY)
    head = _run(toy, name, entry, FEW)
    tail = evaluate_job(checkpoint=toy["ckpt"], dataset_dir=toy["data"], planner=name,
                        planner_params=entry, eval_seed=1, episodes=MANY - FEW,
                        first_episode=FEW, threads=1)  # fmt: skip
    shards = [*head, *tail]
    assert [r["episode"] for r in shards] == list(range(MANY))
    assert [(r["start_id"], r["goal_id"]) for r in shards] == [
        (r["start_id"], r["goal_id"]) for r in whole
    ]
    assert _outcomes(shards) == _outcomes(whole)
    for a, b in zip(shards, whole, strict=True):
        assert a["final_distance"] == pytest.approx(b["final_distance"], rel=1e-6, abs=1e-9)


def test_a_shard_past_the_pair_list_is_refused(toy):
    with pytest.raises(ValueError, match=f"asked episodes {FEW} to {MANY}, manifest has {MANY}"):
        evaluate_job(checkpoint=toy["ckpt"], dataset_dir=toy["data"], planner="random",
                     eval_seed=1, episodes=MANY - FEW + 1, first_episode=FEW)  # fmt: skip


def test_episodes_per_job_shards_the_evaluations(tmp_path):
    """`eval.episodes_per_job` splits each evaluation of the demo's matrix into shards of
    consecutive episodes: the first keeps the id of an evaluation of that many episodes,
    the others name their first episode; every (evaluation, episode) is in one shard."""
    shipped = (ROOT / "matrices" / "laptop.yaml").read_text().splitlines(keepends=True)
    laptop = "".join(ln for ln in shipped if not ln.startswith("  episodes_per_job:"))
    assert "  episodes: 50\n" in laptop

    def evals(extra: str, episodes: int = 50) -> list:
        p = tmp_path / "m.yaml"
        p.write_text(laptop.replace("  episodes: 50\n", f"  episodes: {episodes}\n{extra}"))
        return expand(load_matrix(p).spec, code="c0").evals

    whole, split = evals(""), evals("  episodes_per_job: 20\n")
    assert len(split) == 3 * len(whole)
    spans = {}
    for s in split:
        key = tuple(sorted((k, str(v)) for k, v in s.axes.items())) + (s.train_id,)
        spans.setdefault(key, []).append((s.config.get("first_episode", 0), s.config["episodes"]))
    assert all(sorted(v) == [(0, 20), (20, 20), (40, 10)] for v in spans.values())
    assert sum(s.cost for s in split) == sum(s.cost for s in whole)
    ids = lambda slots: {s.job("00" * 32, "c0").id for s in slots}  # noqa: E731
    firsts = [s for s in split if "first_episode" not in s.config]
    assert ids(firsts) == ids(evals("", episodes=20))
    assert ids(evals("  episodes_per_job: 50\n")) == ids(whole)
    assert ids(evals("  episodes_per_job: 80\n")) == ids(whole)  # at most 80: one job each
