"""Multitask and ablation matrices: the graph they expand to, how options enter job ids,
their errors, and a real two-task shared-encoder matrix end to end (TwoRoom + PushT)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orchestrator.executors.serial import run_matrix
from orchestrator.matrix.graph import dataset_inputs, expand
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError
from orchestrator.store import Store

MULTI = """\
name: mt
tasks: [tworoom, pusht]
train:
  preset: smoke
  multitask: true
  axes: {seed: [0], objective: [lewm, goal_intact]}
eval:
  epochs: all
  eval_seed: [0]
  episodes: 2
  planners: {direct: {}, random: {}}
  except:
    - {objective: lewm, planner: direct}
"""


def _load(tmp_path: Path, text: str, name: str = "m.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return load_matrix(path)


def test_multitask_graph_has_one_cell_per_objective_and_seed(tmp_path):
    spec = _load(tmp_path, MULTI).spec
    g = expand(spec, "c0")
    assert g.counts() == {"dataset": 2, "train": 2, "evaluate": 2 * (2 + 1) * 2}
    for tr in g.trains:
        assert tr.config["multitask"] is True
        assert set(dataset_inputs(tr)) == {"tworoom", "pusht"}
        assert tr.axes["task"] == "tworoom+pusht"
    slots = [s for s in g.evals if s.axes["objective"] == "goal_intact"]
    assert {s.config["task"] for s in slots} == {"tworoom", "pusht"}
    single = _load(tmp_path, MULTI.replace("multitask: true", "multitask: false"), "s.yaml")
    assert expand(single.spec, "c0").counts()["train"] == 4


VARIANTS = """\
name: v
tasks: [tworoom]
train:
  preset: smoke
  variants:
    indep: {base: waypoint_intact, actor_sharing: independent_matched}
    grammar_a: {base: waypoint_intact, actor_condition: endpoint}
    lin: {base: inverse, linearity_weight: 0.3, linearity_kind: strict}
  objective_overrides:
    goal_intact: {actor_sharing: shared, sigreg_weight: 0.02}
  axes: {seed: [0], objective: [goal_intact, indep, grammar_a, lin]}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {direct: {}}
"""


def test_variants_are_objective_values_and_defaults_keep_ids(tmp_path):
    spec = _load(tmp_path, VARIANTS).spec
    trains = {t.axes["objective"]: t for t in expand(spec, "c0").trains}
    assert trains["indep"].config["objective_base"] == "waypoint_intact"
    assert trains["indep"].config["objective_overrides"] == {"actor_sharing": "independent_matched"}
    assert trains["lin"].config["objective_overrides"] == {
        "linearity_kind": "strict",
        "linearity_weight": 0.3,
    }
    # options spelled at their defaults leave the id as it was
    plain = _load(
        tmp_path, VARIANTS.replace("actor_sharing: shared, sigreg_weight: 0.02", ""), "p.yaml"
    )
    assert {t.axes["objective"]: t.id for t in expand(plain.spec, "c0").trains}[
        "goal_intact"
    ] == trains["goal_intact"].id
    assert "objective_overrides" not in trains["goal_intact"].config


@pytest.mark.parametrize(
    "change, key, message",
    [
        (("indep: {base: waypoint_intact,", "indep: {"), "train.variants.indep", "needs a 'base'"),
        (("base: inverse", "base: inverz"), "train.variants.lin.base", "unknown cell"),
        (
            ("actor_sharing: independent_matched", "actor_sharing: indep"),
            "train.variants.indep",
            "allowed: shared, condition_token",
        ),
        (
            ("grammar_a: {base: waypoint_intact, actor_condition: endpoint}", "goal_intact: {}"),
            "train.variants.goal_intact",
            "may not reuse the cell name",
        ),
        (
            ("{base: waypoint_intact, actor_condition: endpoint}", "{base: goal_intact}"),
            "train.axes.objective[2]",
            "trains exactly what",
        ),
        (
            ("objective: [goal_intact,", "objective: [goal_intakt,"),
            "train.axes.objective[0]",
            "unknown name",
        ),
    ],
)
def test_bad_variants_name_the_key_and_what_is_allowed(tmp_path, change, key, message):
    text = VARIANTS.replace(*change)
    with pytest.raises(MatrixError) as err:
        _load(tmp_path, text)
    assert err.value.key == key and message in str(err.value)


def test_two_task_shared_matrix_end_to_end(tmp_path):
    loaded = _load(tmp_path, MULTI)
    store = Store(tmp_path / "store")
    rep = run_matrix(loaded, store, code="c0")
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran == {"dataset": 2, "train": 2, "evaluate": 12}
    rows = store.read_records().to_pylist()
    assert {(r["task"], r["objective"], r["planner"]) for r in rows} == {
        (t, o, p)
        for t in ("tworoom", "pusht")
        for o, p in (("goal_intact", "direct"), ("goal_intact", "random"), ("lewm", "random"))
    }
    # both tasks' records of one cell rest on the same checkpoint
    by_cell: dict[tuple, set] = {}
    for r in rows:
        by_cell.setdefault((r["objective"], r["epoch"]), set()).add(r["checkpoint_sha256"])
    assert all(len(v) == 1 for v in by_cell.values())
    g = expand(loaded.spec, "c0")
    cell = next(t for t in g.trains if t.axes["objective"] == "goal_intact")
    metrics = [
        json.loads(line)
        for line in (store.local_dir("checkpoints", cell.id) / "metrics.jsonl").open()
    ]
    assert {"tworoom/forward", "pusht/goal_nll", "diag/pusht/grad_cosine"} <= set(metrics[-1])
    assert sum(run_matrix(loaded, store, code="c0").ran.values()) == 0
