"""`decide:` matrices (issue 29, item 3): rung by rung, a decided comparison's later rungs
never run, a grown rung recomputes nothing, a killed driver resumes at the same look, and bad
blocks are refused at their line."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

import results.commands
from cli.main import app
from intact.presets import PRESETS
from orchestrator.decide import read_log
from orchestrator.store import Store

runner = CliRunner()
MATRIX = """\
name: toy-decide
tasks: [tworoom]
train:
  preset: toy
  axes: {seed: [0, 1], objective: [goal_intact]}
eval:
  eval_seed: [0, 1, 42]
  episodes: 4
  planners:
    direct: {}
    random: {}
decide:
  alpha: 0.05
  rungs: [[0], [1], [42]]
  comparisons:
    direct_vs_random:
      a: {planner: direct}
      b: {planner: random}
"""


@pytest.fixture
def toy(tmp_path, toy_preset, monkeypatch):
    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    path = tmp_path / "toy.yaml"
    path.write_text(MATRIX)
    return path, tmp_path / "store"


def _run(path, store):
    return runner.invoke(app, ["run", str(path), "--store", str(store), "--local",
                               "--no-progress"])  # fmt: skip


def _evals(store) -> set[tuple[str, int]]:
    rows = Store(store).read_records().to_pylist()
    return {(r["planner"], r["eval_seed"]) for r in rows}


def test_a_decided_comparison_runs_no_later_rung(toy, monkeypatch):
    path, store = toy
    calls = []

    def decided_at_first_look(matrices, matrix, st, ask):
        calls.append(ask["looks"])
        d = {"name": "direct_vs_random", "decided": True, "winner": "a", "look": 1}
        return [{**d, "p_value": 0.001, "level": 0.002, "a_only": 9, "b_only": 0, "pairs": 9}]

    monkeypatch.setattr(results.commands, "decide_looks", decided_at_first_look)
    res = _run(path, store)
    assert res.exit_code == 0, res.output
    assert calls == [1]  # everything decided after the first look: no second rung
    assert _evals(store) == {("direct", 0), ("random", 0)}
    assert "decided at look 1: a better" in res.output
    log = read_log(Store(store), "toy-decide")
    assert log["looks"] == 1 and log["decisions"][0]["decided"]


def test_an_open_comparison_climbs_every_rung_and_a_rerun_recomputes_nothing(toy, monkeypatch):
    path, store = toy

    def never(matrices, matrix, st, ask):
        return [{"name": "direct_vs_random", "decided": False, "winner": None,
                 "look": ask["looks"], "p_value": 1.0, "level": 0.01, "a_only": 0,
                 "b_only": 0, "pairs": 8 * ask["looks"]}]  # fmt: skip

    monkeypatch.setattr(results.commands, "decide_looks", never)
    first = _run(path, store)
    assert first.exit_code == 0, first.output
    assert _evals(store) == {(p, s) for p in ("direct", "random") for s in (0, 1, 42)}
    assert "lower bound" in first.output  # the rungs' makespan, held against their bound
    again = _run(path, store)
    assert again.exit_code == 0 and "ran {}" in again.output


def test_a_killed_driver_resumes_at_the_same_look(toy, tmp_path, monkeypatch):
    path, store = toy
    real = results.commands.decide_looks
    reference = tmp_path / "reference"
    assert _run(path, reference).exit_code == 0  # uninterrupted, with the real rule
    want = read_log(Store(reference), "toy-decide")

    def killed_after_first_look(matrices, matrix, st, ask):
        real(matrices, matrix, st, ask)
        raise KeyboardInterrupt

    monkeypatch.setattr(results.commands, "decide_looks", killed_after_first_look)
    assert _run(path, store).exit_code == 130
    assert read_log(Store(store), "toy-decide") is None  # killed before its log
    monkeypatch.setattr(results.commands, "decide_looks", real)
    assert _run(path, store).exit_code == 0
    assert read_log(Store(store), "toy-decide") == want
    assert _evals(store) == _evals(reference)


def test_the_real_rule_reads_the_looks_from_the_records(toy):
    path, store = toy
    res = _run(path, store)
    assert res.exit_code == 0, res.output
    log = read_log(Store(store), "toy-decide")
    (d,) = log["decisions"]
    rows = Store(store).read_records().to_pylist()
    seeds = sorted({r["eval_seed"] for r in rows})
    assert d["look"] == len(seeds)  # stopped where it was decided, or climbed to the end
    assert d["pairs"] == 2 * 4 * len(seeds)  # 2 training seeds x 4 episodes per eval seed
    status = runner.invoke(app, ["status", str(path), "--store", str(store)])
    assert "direct_vs_random" in status.output
    assert json.dumps(log)  # a plain JSON document


BAD = [
    ("  alpha: 0.05\n", "  alpha: 1.5\n", "decide.alpha"),
    ("  rungs: [[0], [1], [42]]\n", "  rungs: [[0], [1]]\n", "decide.rungs"),
    ("  rungs: [[0], [1], [42]]\n", "  rungs: [[0, 1], [1, 42]]\n", "more than one rung"),
    ("      b: {planner: random}\n", "      b: {objective: lewm}\n", "the same axes"),
    ("      b: {planner: random}\n", "      b: {planner: mppi}\n", "not a value of the matrix"),
    ("      a: {planner: direct}\n", "      a: {planner: direct, eval_seed: 0}\n", "same axes"),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_bad_decide_blocks_are_refused_at_their_line(tmp_path, toy_preset, monkeypatch, old,
                                                     new, message):  # fmt: skip
    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    path = tmp_path / "bad.yaml"
    assert old in MATRIX
    path.write_text(MATRIX.replace(old, new))
    res = runner.invoke(app, ["plan", str(path)])
    assert res.exit_code == 2, res.output
    assert f"{path}:" in res.output and message in res.output


def test_the_rule_replayed_on_finished_records_says_what_a_decide_run_spends(toy):
    path, store = toy
    plain = path.with_name("plain.yaml")
    plain.write_text(MATRIX.split("decide:")[0].replace("toy-decide", "toy-plain"))
    assert runner.invoke(app, ["run", str(plain), "--store", str(store), "--local",
                               "--no-progress"]).exit_code == 0  # fmt: skip
    res = runner.invoke(app, ["results", "decide", str(path), "--records", str(store)])
    assert res.exit_code == 0, res.output
    assert "direct_vs_random" in res.output and "episodes:" in res.output
    fixed = 2 * 2 * 3 * 4  # 2 planners x 2 training seeds x 3 eval seeds x 4 episodes
    assert f"of the fixed design's {fixed}" in res.output
    decided = _run(path, store)  # the decide run itself: nothing new to compute
    assert decided.exit_code == 0 and "ran {}" in decided.output


def test_the_report_shows_the_decision_log(toy, tmp_path):
    path, store = toy
    assert _run(path, store).exit_code == 0
    out = tmp_path / "report"
    res = runner.invoke(app, ["results", "report", str(path), "--store", str(store), "--out",
                              str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    assert "## Decisions (decide:)" in md and "direct_vs_random" in md


def test_training_seeds_as_an_outer_rung_train_only_when_a_comparison_is_open(toy, monkeypatch):
    path, store = toy
    outer = "  rungs: [[0], [1, 42]]\n  train_rungs: [[0], [1]]\n"
    path.write_text(MATRIX.replace("  rungs: [[0], [1], [42]]\n", outer))
    looks = []

    def decided_at_second_look(matrices, matrix, st, ask):
        looks.append((ask["looks"], ask["splits"][ask["looks"] - 1]))
        decided = ask["looks"] >= 2
        d = {
            "name": "direct_vs_random",
            "decided": decided,
            "winner": "a" if decided else None,
            "look": ask["looks"],
        }
        return [{**d, "p_value": 0.5, "level": 0.01, "a_only": 1, "b_only": 0, "pairs": 4}]

    monkeypatch.setattr(results.commands, "decide_looks", decided_at_second_look)
    res = _run(path, store)
    assert res.exit_code == 0, res.output
    # look 1: training seed 0 on eval seed 0; look 2: seed 0 on every eval seed; decided
    assert looks == [(1, ([], [0], [0])), (2, ([], [0], [0, 1, 42]))]
    rows = Store(store).read_records().to_pylist()
    assert {r["train_seed"] for r in rows} == {0}  # the second training rung never trained
    assert {r["eval_seed"] for r in rows} == {0, 1, 42}


def test_the_ladder_numbers_its_looks_and_their_fractions():
    from orchestrator.decide import Ladder

    lad = Ladder([[0], [1, 2]], [[0], [1, 42]])
    assert lad.looks == 4
    assert lad.look_of(0, 0) == 1 and lad.look_of(0, 42) == 2 and lad.look_of(2, 1) == 4
    assert lad.split(3) == ([0], [1, 2], [0])
    assert [round(lad.fraction(k), 4) for k in range(1, 5)] == [round(1 / 9, 4),
                                                                round(3 / 9, 4),
                                                                round(5 / 9, 4), 1.0]  # fmt: skip


def test_a_per_task_comparison_counts_its_tasks_episodes(toy):
    path, store = toy
    per_task = MATRIX.replace("      b: {planner: random}\n",
                              "      b: {planner: random}\n      per_task: true\n")  # fmt: skip
    path.write_text(per_task)
    assert _run(path, store).exit_code == 0
    (d,) = read_log(Store(store), "toy-decide")["decisions"]
    assert d["name"] == "direct_vs_random/tworoom" and d["pairs"] >= 2 * 4
