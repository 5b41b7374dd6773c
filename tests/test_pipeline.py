"""The science spine in-process at toy scale: data -> train -> evaluate with every planner,
and the record contract the orchestrator and `results` rely on."""

from __future__ import annotations

import numpy as np
import pytest

from intact.contract import RECORD_FIELDS
from intact.jobs import dataset_job, evaluate_job, train_job
from intact.presets import Preset
from results.table import success_table


@pytest.fixture(scope="module")
def toy(tmp_path_factory, toy_preset) -> tuple[Preset, object, dict]:
    preset = toy_preset
    root = tmp_path_factory.mktemp("spine")
    data = dataset_job(root / "data", preset=preset, seed=0)
    ckpts = {}
    for obj in ("goal_intact", "lewm"):
        res = train_job(
            dataset_dir=root / "data", out_dir=root / obj, preset=preset, objective=obj, seed=0
        )
        ckpts[obj] = res.checkpoints
    return preset, data, {"root": root, "ckpts": ckpts}


def test_records_carry_the_contract(toy):
    _, data, ctx = toy
    ckpt = ctx["ckpts"]["goal_intact"][-1]
    recs = evaluate_job(
        checkpoint=ckpt.path, dataset_dir=ctx["root"] / "data", planner="direct", eval_seed=1
    )
    assert len(recs) == 6
    for r in recs:
        assert set(RECORD_FIELDS) <= set(r)
        assert r["checkpoint_sha256"] == ckpt.sha256
        assert r["dataset_sha256"] == data.dataset_sha256
        assert r["manifest_sha256"] == data.manifest_sha256
        assert (r["task"], r["objective"], r["train_seed"], r["epoch"]) == (
            "tworoom",
            "goal_intact",
            0,
            2,
        )
        assert r["candidates"] == 0 and r["cost_calls"] == 0 and r["planner_calls"] >= 1
        assert 0 <= r["steps"] <= 50 and r["goal_id"] - r["start_id"] == 25
        if r["success"]:  # first hit: the episode stops at the step the predicate holds
            assert r["final_distance"] < 16
        else:
            assert r["steps"] == 50 and r["final_distance"] >= 16
    assert [r["episode"] for r in recs] == list(range(6))


def test_evaluation_is_deterministic_and_seeded(toy):
    _, _, ctx = toy
    kw = dict(
        checkpoint=ctx["ckpts"]["lewm"][-1].path,
        dataset_dir=ctx["root"] / "data",
        planner="pure_cem",
        planner_params={"samples": 16, "iterations": 2, "elites": 4},
        episodes=3,
    )
    a, b = evaluate_job(**kw, eval_seed=0), evaluate_job(**kw, eval_seed=0)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "planning_ms"} for r in rs]  # noqa: E731
    assert strip(a) == strip(b)
    assert all(r["candidates"] == 16 * 2 * r["planner_calls"] for r in a)
    assert all(r["cost_calls"] == 2 * r["planner_calls"] for r in a)


def test_direct_refuses_the_lewm_cell(toy):
    from intact.planners import InferenceIdentityError

    _, _, ctx = toy
    with pytest.raises(InferenceIdentityError, match="actor"):
        evaluate_job(
            checkpoint=ctx["ckpts"]["lewm"][-1].path,
            dataset_dir=ctx["root"] / "data",
            planner="direct",
            episodes=1,
        )


def test_random_floor_and_table(toy):
    _, _, ctx = toy
    recs = []
    for es in (0, 1):
        recs += evaluate_job(
            checkpoint=ctx["ckpts"]["goal_intact"][-1].path,
            dataset_dir=ctx["root"] / "data",
            planner="random",
            eval_seed=es,
        )
    t = success_table(recs)
    assert t.rows == [("goal_intact", "random")]
    expected = 100 * np.mean([r["success"] for r in recs])  # balanced: equal to pooled
    assert t.cells[(("goal_intact", "random"), "tworoom")].mean == pytest.approx(expected)


def test_unknown_protocol_and_missing_seed_are_clear(toy):
    _, _, ctx = toy
    kw = dict(
        checkpoint=ctx["ckpts"]["goal_intact"][-1].path,
        dataset_dir=ctx["root"] / "data",
        planner="direct",
    )
    with pytest.raises(ValueError, match="allowed"):
        evaluate_job(**kw, protocol="nope")
    with pytest.raises(ValueError, match="seed 7"):
        evaluate_job(**kw, eval_seed=7)


def test_a_pair_solved_at_the_start_is_a_first_hit_at_step_zero(toy, tmp_path):
    """Official semantics: the predicate is checked before acting too."""
    import json
    import shutil

    _, _, ctx = toy
    data = tmp_path / "data"
    shutil.copytree(ctx["root"] / "data", data)
    man = json.loads((data / "manifest.json").read_text())
    start, goal = man["eval_pairs"]["official"]["seeds"]["0"][0]
    man["eval_pairs"]["official"]["seeds"]["0"] = [[start, start], [start, goal]]
    (data / "manifest.json").write_text(json.dumps(man))
    recs = evaluate_job(
        checkpoint=ctx["ckpts"]["goal_intact"][-1].path, dataset_dir=data, planner="direct"
    )
    assert (recs[0]["success"], recs[0]["steps"], recs[0]["planner_calls"]) == (True, 0, 0)
    assert recs[0]["final_distance"] == 0.0
    assert recs[1]["planner_calls"] >= 1


def test_records_carry_the_objective_weights(toy):
    import json

    _, _, ctx = toy
    (r,) = evaluate_job(
        checkpoint=ctx["ckpts"]["goal_intact"][-1].path,
        dataset_dir=ctx["root"] / "data",
        planner="random",
        episodes=1,
    )
    cfg = json.loads(r["objective_config"])
    assert (cfg["local_weight"], cfg["goal_weight"], cfg["goal_intent"]) == (
        0.1,
        0.05,
        "displacement",
    )


def test_corrected_protocols_and_episode_disjoint_pairs(toy, toy_preset, monkeypatch):
    """Moderate/strict run their own clean pairs and predicates and say so in every record;
    a hold asks for consecutive successful steps; `pair_source="test"` takes test episodes."""
    from intact.data.manifest import load_manifest
    from intact.tasks import tworoom as T

    _, _, ctx = toy
    kw = dict(checkpoint=ctx["ckpts"]["goal_intact"][-1].path, dataset_dir=ctx["root"] / "data")
    man = load_manifest(ctx["root"] / "data" / "manifest.json")
    rows = man.pairs("moderate", 0)
    recs = evaluate_job(**kw, planner="random", protocol="moderate")
    assert [(r["start_id"], r["goal_id"]) for r in recs] == [tuple(p) for p in rows.tolist()]
    assert {(r["evaluator_version"], r["hold"], r["pair_source"]) for r in recs} == {
        ("clear-moderate/1", 1, "all")
    }
    assert not any(r["steps"] == 0 and r["success"] for r in recs)  # none solved at the start
    # an unreachable hold: nothing can succeed, and every episode runs its whole budget
    monkeypatch.setitem(T.HOLDS, "moderate", 10**6)
    held = evaluate_job(**kw, planner="random", protocol="moderate")
    assert not any(r["success"] for r in held) and {r["steps"] for r in held} == {50}
    assert {r["hold"] for r in held} == {10**6}
    test_eps = set(man.split["test"])
    from intact.data.hdf5 import EpisodeDataset

    ep_len = EpisodeDataset(man.dataset_path).ep_len
    episode_of = np.repeat(np.arange(len(ep_len)), ep_len)
    # test pairs need a cell that never trained on the test episodes
    with pytest.raises(ValueError, match="trained on split 'all'"):
        evaluate_job(**kw, planner="random", pair_source="test")
    held = train_job(dataset_dir=ctx["root"] / "data", out_dir=ctx["root"] / "held",
                     preset=toy_preset, objective="goal_intact", seed=0,
                     train_overrides={"split": "train"})  # fmt: skip
    kw["checkpoint"] = held.checkpoints[-1].path
    disjoint = evaluate_job(**kw, planner="random", pair_source="test")
    assert {(r["pair_source"], r["train_split"]) for r in disjoint} == {("test", "train")}
    assert {int(episode_of[r["start_id"]]) for r in disjoint} <= test_eps
    with pytest.raises(ValueError, match="unavailable"):  # the toy test split is too short
        evaluate_job(**kw, planner="random", protocol="strict", pair_source="test")
