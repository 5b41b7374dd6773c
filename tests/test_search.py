"""`intact search` (issue 19) on the smoke preset: a grid visits each point once, a killed
driver resumes its study without re-running finished trials, a pruner stops a trial's
training, and the search's validation pairs are never the confirmation's test pairs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from orchestrator.executors.serial import SerialExecutor, run_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError
from orchestrator.search import open_study, run_search
from orchestrator.store import Store

MATRIX = """\
name: s
store: {store}
tasks: [tworoom]
executor: {{ray: {{num_cpus: 2}}}}
tracking: {{enabled: false}}
train:
  preset: smoke
  overrides: {{epochs: {epochs}, max_steps_per_epoch: {steps}}}
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
search:
{search}
  objective: {{planner: direct}}
  confirm: {{top: 2, seeds: [7]}}
data: {{episodes: 40}}  # 4 validation and 4 test episodes, enough rows for their pairs
"""
GRID = """\
  space:
    objective.goal_weight: {categorical: [0.05, 0.1]}
    train.lr: {float: [0.0005, 0.003], grid: [0.001, 0.002]}
  sampler: {name: grid}
  trials: 10
  concurrency: 3"""


def _matrix(tmp_path: Path, search: str, epochs: int = 2, steps: int = 3) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(MATRIX.format(store=tmp_path / "store", search=search, epochs=epochs,
                                  steps=steps))  # fmt: skip
    return path


def _states(loaded, store) -> list[tuple[str, dict]]:
    return [(t.state.name, t.params) for t in open_study(loaded, store).trials]


def test_a_grid_visits_each_point_once_and_confirms_on_the_test_pairs(tmp_path):
    loaded = load_matrix(_matrix(tmp_path, GRID))
    store = Store(tmp_path / "store")
    rep = run_search(loaded, store, "c0", SerialExecutor(), log=lambda _: None)
    got = _states(loaded, store)
    points = sorted((p["objective.goal_weight"], p["train.lr"]) for _, p in got)
    assert points == [(0.05, 0.001), (0.05, 0.002), (0.1, 0.001), (0.1, 0.002)]
    assert {s for s, _ in got} == {"COMPLETE"} and rep.trials == 4  # the stop error handled
    assert rep.ran["train"] == 4
    records = store.read_records().to_pylist()
    assert {r["pair_source"] for r in records} == {"validation"}
    assert {r["train_split"] for r in records} == {"train"}  # trials never see a held-out one
    # a second call: the grid is visited, nothing runs
    again = run_search(loaded, store, "c0", SerialExecutor(), log=lambda _: None)
    assert again.trials == 0 and not again.ran and len(_states(loaded, store)) == 4
    confirm = yaml.safe_load(rep.confirm.read_text())
    names = [b["train"]["axes"]["objective"][0] for b in confirm["blocks"]]
    assert names == ["default", "candidate_1", "candidate_2"]
    for b in confirm["blocks"]:
        assert b["eval"]["pair_source"] == ["test"] and b["train"]["axes"]["seed"] == [7]
        assert b["train"]["split"] == "train"
    cand = confirm["blocks"][1]
    best = max(open_study(loaded, store).trials, key=lambda t: (t.value, -t.number))
    assert cand["train"]["overrides"]["lr"] == best.params["train.lr"]
    assert (
        cand["train"]["variants"]["candidate_1"]["goal_weight"]
        == best.params["objective.goal_weight"]
    )
    # the confirmation runs as an ordinary matrix, on test pairs only
    conf = load_matrix(rep.confirm)
    run_matrix(conf, store, "c0")
    test_rows = [r for r in store.read_records().to_pylist() if r["pair_source"] == "test"]
    assert {r["objective"] for r in test_rows} == {"default", "candidate_1", "candidate_2"}
    assert {r["train_seed"] for r in test_rows} == {7}
    assert {r["train_split"] for r in test_rows} == {"train"}


@pytest.mark.parametrize(
    "extra, want",
    [
        (
            "train: {split: all}",
            "train.split: a search's trials and confirmation train on the train",
        ),
        (
            "eval: {pair_source: [test]}",
            "eval.pair_source: a search scores its trials on validation",
        ),
        ("search: {objective: {pairs: test}}", "search.objective.pairs"),
        ("search: {objective: {pairs: all}}", "search.objective.pairs"),
    ],
)
def test_a_search_that_would_select_on_test_or_training_pairs_is_refused(tmp_path, extra, want):
    doc = yaml.safe_load(_matrix(tmp_path, GRID).read_text())
    key, value = next(iter(yaml.safe_load(extra).items()))
    for k, v in value.items():
        if isinstance(v, dict):
            doc[key][k] = {**doc[key][k], **v}
        else:
            doc[key][k] = v
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(MatrixError) as exc:
        load_matrix(path)
    assert want in str(exc.value), str(exc.value)


def test_a_bad_search_block_is_refused_with_its_lines(tmp_path):
    bad = """\
  space:
    objective.goal_wait: {float: [0.1, 1]}
    train.lr: {float: [0.003, 0.001]}
    planner.direct.radius: {float: [0.1, 1]}
    planner.cem.sigma0: {float: [0.1, 1]}
    objective.local_weight: {float: [0, 1], log: true}
  sampler: {name: grid}
  trials: 4"""
    with pytest.raises(MatrixError) as exc:
        load_matrix(_matrix(tmp_path, bad))
    text = str(exc.value)
    for want in (
        "m.yaml:16: search.space.objective.goal_wait: unknown objective option 'goal_wait'",
        "search.space.train.lr: empty range [0.003, 0.001]",
        "search.space.planner.direct.radius: unknown parameter 'radius' of direct",
        "search.space.planner.cem.sigma0: no planner setting 'cem'",
        "search.space.objective.local_weight: a log range must be positive",
        "search.space.objective.goal_wait: a grid visits listed values",
    ):
        assert want in text, text


def _intact(*args: str) -> subprocess.Popen:
    env = {**os.environ, "MUJOCO_GL": "egl", "RAY_USAGE_STATS_ENABLED": "0"}
    return subprocess.Popen([sys.executable, "-m", "cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)  # fmt: skip


def test_a_killed_driver_resumes_its_study_without_rerunning_finished_trials(tmp_path):
    search = """\
  space:
    objective.goal_weight: {float: [0.02, 0.2], log: true}
  sampler: {name: random, seed: 3}
  trials: 3"""
    path = _matrix(tmp_path, search, epochs=4, steps=20)
    loaded = load_matrix(path)
    store = Store(tmp_path / "store")
    first = _intact("search", str(path), "--local", "--no-confirm")
    deadline = time.time() + 300
    done_before = 0
    while time.time() < deadline and first.poll() is None:
        if Path(tmp_path, "store", "search", "s.journal").exists():
            done_before = sum(s == "COMPLETE" for s, _ in _states(loaded, store))
            if done_before >= 1:
                break
        time.sleep(0.2)
    first.send_signal(signal.SIGKILL)
    first.communicate(timeout=60)
    assert 1 <= done_before < 3, done_before
    second = _intact("search", str(path), "--local", "--no-confirm")
    out, _ = second.communicate(timeout=600)
    assert second.returncode == 0, out
    states = _states(loaded, store)
    assert [s for s, _ in states] == ["COMPLETE"] * 3, states
    ran = json.loads(out.split("jobs run ")[1].split(" in ")[0].replace("'", '"'))
    assert ran.get("train", 0) <= 3 - done_before, out  # finished trials ran nothing again


def test_a_pruner_stops_a_trial_on_its_first_epoch(tmp_path):
    ray = pytest.importorskip("ray")
    from orchestrator.executors import matrix_executor

    search = """\
  space:
    objective.goal_weight: {categorical: [0.05]}
  sampler: {name: grid}
  trials: 1
  pruner: {name: threshold, lower: 1.01}"""
    loaded = load_matrix(_matrix(tmp_path, search, epochs=30, steps=30))
    store = Store(tmp_path / "store")
    try:
        rep = run_search(loaded, store, "c0", matrix_executor(loaded), log=lambda _: None)
    finally:
        ray.shutdown()
    assert rep.pruned == 1 and _states(loaded, store)[0][0] == "PRUNED"
    (cell,) = Path(tmp_path, "store", "checkpoints").iterdir()
    assert (cell / "epoch_1.pt").exists() and not (cell / "epoch_30.pt").exists()
    assert rep.confirm is None  # no finished trial to confirm


def test_intact_search_confirms_and_prints_holm_adjusted_paired_tests(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    # the candidates' planner parameters differ from the default's: compared, not refused
    search = """\
  space:
    objective.goal_weight: {categorical: [0.05, 0.1]}
    planner.direct.execute_blocks: {categorical: [2, 3]}
  sampler: {name: grid}
  trials: 6"""
    path = _matrix(tmp_path, search)
    res = CliRunner().invoke(app, ["search", str(path), "--local"])
    assert res.exit_code == 0, res.output
    assert "search: 4 trials scored, 0 pruned, 0 failed" in res.output
    assert "Holm p" in res.output and "candidate_2" in res.output
    status = CliRunner().invoke(app, ["search", str(path), "--status"])
    assert status.exit_code == 0 and "4 of 6 trials" in status.output
    plain = _matrix(tmp_path, search).read_text().split("search:")[0]
    path.write_text(plain)
    bad = CliRunner().invoke(app, ["search", str(path)])
    assert bad.exit_code == 2 and "search: this matrix declares no search" in bad.output


def test_a_trial_reports_its_success_over_episodes_when_shards_differ():
    """The pruner's value at an epoch is the success over the epoch's episodes: three
    shards of 20, 20 and 10 episodes at 50%, 100% and 0% report 30 of 50, not the mean of
    the three means; equal jobs report the plain mean of their means."""
    from types import SimpleNamespace

    from orchestrator.search import Pruning

    class Trial:
        number = 0
        reports: list[tuple[float, int]] = []

        def report(self, value: float, step: int) -> None:
            self.reports.append((value, step))

        def should_prune(self) -> bool:
            return False

    def reported(results: list[tuple[float, int]]) -> float:
        trial = Trial()
        trial.reports = []
        pruning = Pruning({"t0": trial}, {("t0", 1): len(results)})
        slot = SimpleNamespace(train_id="t0", epoch=1, axes={"task": "tworoom"})
        for success, episodes in results:
            pruning(slot, None, {"success": success, "episodes": episodes})
        assert len(trial.reports) == 1 and trial.reports[0][1] == 1
        return trial.reports[0][0]

    assert reported([(0.5, 20), (1.0, 20), (0.0, 10)]) == pytest.approx(0.6)
    assert reported([(0.1, 30), (0.2, 30), (0.6, 30)]) == (0.1 + 0.2 + 0.6) / 3
