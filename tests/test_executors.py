"""The executors' interface: an executor registered by a test alone (no edit anywhere else)
runs a matrix through `intact run` when the matrix names it, writes the same checkpoints
(byte for byte) and records (all but the clock's columns) as the serial executor for the
same job ids, and a name the registry lacks is refused with exit code 2 at the file, line
and key."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from cli.main import app
from intact.provenance import code_identity
from orchestrator.executors import (
    EXECUTORS,
    Options,
    matrix_executor,
    register_executor,
)
from orchestrator.executors import serial as stages
from orchestrator.executors.base import Executor, RunOptions, RunReport, ready_evaluation
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import LoadedMatrix
from orchestrator.store import Store

runner = CliRunner()

MATRIX = """\
name: executors
tasks: [tworoom]
executor: {toy: {reverse: true}}
tracking: {enabled: false}
train:
  preset: smoke
  axes: {seed: [0], objective: [goal_intact]}
eval:
  epochs: all
  eval_seed: [0, 1]
  episodes: 2
  planners: {direct: {}, random: {}}
"""


class ToyOptions(Options):
    reverse: bool = False  # evaluations last-first


class ToyExecutor:
    """The serial executor's stages with the evaluations in reverse order, noting every
    job id it ran: a different order must not change a single record."""

    name = "toy"
    can_watch = False

    def __init__(self, reverse: bool) -> None:
        self.reverse = reverse

    def run(
        self, loaded: LoadedMatrix, store: Store, code: str, options: RunOptions | None = None
    ) -> RunReport:
        opts = options or RunOptions()
        with store.lock(wait_s=opts.lock_wait_s):
            run = stages.SerialRun.open(loaded, store, code, opts)
            stages.stage_all(run)
            stages.datasets(run)
            stages.training(run)
            order = list(reversed(run.graph.evals)) if self.reverse else run.graph.evals
            done = store.done_evals()
            for slot in order:
                ready = ready_evaluation(slot, store, code, done, run.report)
                if ready is not None:
                    stages.evaluate_one(run, slot, *ready)
                    ORDER.append(ready[0].id)
                run.prog.advance("evaluate")
            stages.kind_jobs(run)
            run.trk.close()
            return run.report


ORDER: list[str] = []  # the evaluation ids the toy executor ran, in its order


@pytest.fixture
def toy() -> Iterator[None]:
    register_executor("toy", ToyOptions, lambda o: ToyExecutor(o.reverse))
    ORDER.clear()
    yield
    EXECUTORS.pop("toy", None)


def _matrix(tmp_path: Path, text: str = MATRIX) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _rows(store: Store, ids: list[str]) -> list[dict[str, Any]]:
    """The records of `ids` in a fixed order, less what a clock measured (`*_ms`: the
    planner's wall-clock time), which no two runs share."""
    rows = store.read_records(set(ids)).to_pylist()
    rows.sort(key=lambda r: (r["job_id"], r["episode"]))
    return [{k: v for k, v in r.items() if not k.endswith("_ms")} for r in rows]


def test_a_registered_executor_runs_a_matrix_and_writes_the_serial_records(tmp_path, toy):
    path = _matrix(tmp_path)
    loaded = load_matrix(path)
    assert isinstance(matrix_executor(loaded), ToyExecutor)
    assert isinstance(matrix_executor(loaded), Executor)  # it keeps the protocol
    mine = runner.invoke(app, ["run", str(path), "--store", str(tmp_path / "a"), "--no-progress"])
    assert mine.exit_code == 0, mine.output
    assert "'evaluate': 8" in mine.output
    ran = list(ORDER)
    assert len(ran) == 8 and len(set(ran)) == 8
    serial = runner.invoke(
        app, ["run", str(path), "--store", str(tmp_path / "b"), "--no-progress", "--local"]
    )
    assert serial.exit_code == 0, serial.output
    assert ran == ORDER, "--local runs the serial executor, not the matrix's"
    a, b = Store(tmp_path / "a", create=False), Store(tmp_path / "b", create=False)
    assert a.done_evals() == b.done_evals() == set(ran)
    rows_a, rows_b = _rows(a, ran), _rows(b, ran)
    assert rows_a == rows_b and len(rows_a) == 8 * 2
    (train,) = expand_matrix(loaded, code_identity()).trains
    for epoch in (1, 2):  # the checkpoints byte for byte (their sha256)
        assert a.checkpoint(train.id, epoch)[1] == b.checkpoint(train.id, epoch)[1]
    again = runner.invoke(app, ["run", str(path), "--store", str(tmp_path / "a"), "--no-progress"])
    assert again.exit_code == 0 and "ran {}" in again.output  # the store decides


def test_the_toy_runs_the_evaluations_in_reverse(tmp_path, toy):
    loaded = load_matrix(_matrix(tmp_path))
    rep = matrix_executor(loaded).run(loaded, Store(tmp_path / "a"), "c0")
    assert rep.ran["evaluate"] == 8 and not rep.failed
    backward = list(ORDER)
    ORDER.clear()
    ToyExecutor(reverse=False).run(loaded, Store(tmp_path / "b"), "c0")
    assert backward == list(reversed(ORDER)) != ORDER


@pytest.mark.parametrize(
    ("block", "fragment"),
    [
        ("{nope: {}}", ":3: executor.nope: unknown executor 'nope' (allowed: ray, serial, toy)"),
        ("{toy: {speed: 2}}", ":3: executor.toy.speed: unknown key (allowed: reverse)"),
        ("{toy: {reverse: 3}}", ":3: executor.toy.reverse: input should be a valid boolean"),
        ("{ray: {}, toy: {}}", ":3: executor: value error, names exactly one executor"),
    ],
)
def test_a_bad_executor_exits_2_at_its_file_line_and_key(tmp_path, toy, block, fragment):
    path = _matrix(tmp_path, MATRIX.replace("{toy: {reverse: true}}", block))
    for command in (["run", str(path), "--no-progress"], ["plan", str(path)]):
        res = runner.invoke(app, command)
        assert res.exit_code == 2, res.output
        assert res.stdout == "" and "Traceback" not in res.stderr
        (line,) = res.stderr.splitlines()
        assert line.startswith(f"{path}{fragment}"), line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.yaml"], "something was written"


def test_a_command_line_executor_the_registry_lacks_exits_2(tmp_path, toy):
    path = _matrix(tmp_path)
    res = runner.invoke(app, ["run", str(path), "--executor", "nope", "--no-progress"])
    assert res.exit_code == 2 and "--executor: unknown executor 'nope'" in res.stderr
    res = runner.invoke(app, ["run", str(path), "--address", "h:1", "--no-progress"])
    assert res.exit_code == 2 and "--address: the toy executor takes no option" in res.stderr


def test_the_serial_executor_refuses_a_watcher(tmp_path):
    loaded = load_matrix(_matrix(tmp_path, MATRIX.replace("toy: {reverse: true}", "serial: {}")))
    executor: Any = matrix_executor(loaded)
    assert executor.name == "serial" and not executor.can_watch
    with pytest.raises(ValueError, match="cannot watch"):
        executor.run(loaded, Store(tmp_path / "s"), "c0", RunOptions(watcher=lambda *_: []))
