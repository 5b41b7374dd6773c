"""A small matrix end to end through the serial executor: store-decided completion, resume
with zero jobs, one failing job that does not stop the rest."""

from __future__ import annotations

import os

import pytest

from intact.presets import PRESETS
from orchestrator.executors.serial import run_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.store import Store
from results.table import success_table

MATRIX = """\
name: toy
tasks: [tworoom]
train:
  preset: toy
  axes: {seed: [0], objective: [lewm, goal_intact]}
eval:
  epochs: all
  eval_seed: [0, 1]
  episodes: 3
  planners:
    direct: {}
    random: {}
  except:
    - {objective: lewm, planner: direct}
"""


@pytest.fixture
def toy_matrix(tmp_path, toy_preset, monkeypatch):
    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    path = tmp_path / "toy.yaml"
    path.write_text(MATRIX)
    return load_matrix(path), Store(tmp_path / "store")


def test_run_then_resume_with_zero_jobs(toy_matrix):
    loaded, store = toy_matrix
    first = run_matrix(loaded, store, code="c0")
    # 2 epochs x (goal_intact: 2 planners + lewm: 1 planner) x 2 eval seeds
    assert first.ran == {"dataset": 1, "train": 2, "evaluate": 12} and not first.failed
    sch = first.schedule  # one job at a time, held against this machine's cores
    assert sch.cores == (os.cpu_count() or 1) and len(sch.seconds) == 15
    assert sch.chain_s <= sch.makespan_s and sch.spread_s * sch.cores <= sch.makespan_s
    rows = store.read_records().to_pylist()
    assert len(rows) == 12 * 3
    assert len({(r["job_id"], r["episode"]) for r in rows}) == len(rows)
    again = run_matrix(loaded, store, code="c0")
    assert sum(again.ran.values()) == 0
    assert again.skipped == {"dataset": 1, "train": 2, "evaluate": 12}
    assert store.read_records().num_rows == len(rows)
    table = success_table(rows)
    assert {r for r in table.rows} == {
        ("goal_intact", "direct"),
        ("goal_intact", "random"),
        ("lewm", "random"),
    }


def test_sharded_evaluations_give_the_same_table(toy_matrix, tmp_path):
    """With `episodes_per_job: 2` each 3-episode evaluation runs as two jobs (2 + 1
    episodes) in the same store: the trained cells are reused, every episode lands once,
    and the success table is the one of the whole jobs."""
    loaded, store = toy_matrix
    run_matrix(loaded, store, code="c0")
    whole = store.read_records().to_pylist()
    path = tmp_path / "sharded.yaml"
    path.write_text(MATRIX.replace("episodes: 3\n", "episodes: 3\n  episodes_per_job: 2\n"))
    rep = run_matrix(load_matrix(path), store, code="c0")
    assert rep.ran == {"evaluate": 24} and rep.skipped["train"] == 2 and not rep.failed
    old = {r["job_id"] for r in whole}
    shards = [r for r in store.read_records().to_pylist() if r["job_id"] not in old]
    assert len(shards) == len(whole) == 12 * 3
    key = lambda r: (r["objective"], r["planner"], r["epoch"], r["eval_seed"], r["episode"])  # noqa: E731
    assert sorted(map(key, shards)) == sorted(map(key, whole))
    assert {
        len({r["episode"] for r in shards if r["job_id"] == j})
        for j in {r["job_id"] for r in shards}
    } == {1, 2}
    a, b = success_table(shards), success_table(whole)
    assert a.rows == b.rows and a.cells == b.cells and a.macro == b.macro


def test_a_failing_job_is_recorded_and_the_rest_goes_on(toy_matrix, monkeypatch):
    import intact.jobs.evaluate

    loaded, store = toy_matrix
    real = intact.jobs.evaluate.run

    def flaky(settings, **kw):
        if settings.planner == "random" and settings.eval_seed == 1:
            raise RuntimeError("simulated evaluator bug")
        return real(settings, **kw)

    monkeypatch.setattr(intact.jobs.evaluate, "run", flaky)
    rep = run_matrix(loaded, store, code="c0")
    assert len(rep.failed) == 4 and rep.ran["evaluate"] == 8  # 2 epochs x 2 cells
    f = store.failure(rep.failed[0])
    assert f.attempts == 1 and "simulated evaluator bug" in f.error and "Traceback" in f.traceback

    monkeypatch.setattr(intact.jobs.evaluate, "run", real)
    fixed = run_matrix(loaded, store, code="c0")
    assert fixed.ran == {"evaluate": 4} and not fixed.failed
    assert store.failure(rep.failed[0]) is None
    assert store.read_records().num_rows == 12 * 3


def test_cli_run_resume_and_results_table(toy_matrix):
    from typer.testing import CliRunner

    from cli.main import app

    loaded, store = toy_matrix
    runner = CliRunner()
    args = ["run", str(loaded.path), "--store", store.root, "--local"]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "'evaluate': 12" in first.output and "goal_intact" in first.output
    # not a terminal: one progress line per finished job, and the summary on one line
    assert "evaluate: 1/12" in first.output and "evaluate: 12/12" in first.output
    summary = [ln for ln in first.output.splitlines() if ln.startswith("ran {")]
    assert len(summary) == 1 and summary[0].endswith(" s"), summary
    second = runner.invoke(app, args)
    assert second.exit_code == 0 and "ran {}" in second.output
    md = runner.invoke(
        app, ["results", "table", str(loaded.path), "--store", store.root, "--format", "markdown"]
    )
    assert md.exit_code == 0 and "| objective | planner | tworoom | macro |" in md.output
    bad = runner.invoke(app, ["results", "table", str(loaded.path), "--format", "xml"])
    assert bad.exit_code == 2


def test_the_cli_prints_one_table_per_protocol(toy_matrix, tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    loaded, store = toy_matrix
    text = loaded.path.read_text().replace("eval:\n", "eval:\n  protocol: [official, strict]\n")
    path = tmp_path / "two.yaml"
    path.write_text(text.replace("epochs: all", "epochs: last"))
    runner = CliRunner()
    run = runner.invoke(app, ["run", str(path), "--store", store.root, "--local"])
    assert run.exit_code == 0, run.output
    assert "protocol official" in run.output and "protocol strict" in run.output
    only = runner.invoke(
        app, ["results", "table", str(path), "--store", store.root, "--protocol", "strict"]
    )
    assert only.exit_code == 0 and "goal_intact" in only.output


def test_damaged_files_are_recomputed_to_the_same_bytes(toy_matrix):
    """A truncated checkpoint and a truncated records file are not counted: the next run
    retrains the cell (from its last good state) and reruns the evaluation, and both come
    back byte for byte; the evaluations keyed on the retrained checkpoint stay done."""
    from pathlib import Path

    loaded, store = toy_matrix
    run_matrix(loaded, store, code="c0")
    root = Path(store.root)
    ck = sorted((root / "checkpoints").rglob("epoch_2.pt"))[0]
    rec = sorted((root / "records").glob("*.parquet"))[0]
    before = {ck: ck.read_bytes(), rec: rec.read_bytes()}
    for path, data in before.items():
        path.write_bytes(data[: len(data) // 3])
    status = Store(store.root, create=False)
    assert rec.stem not in status.done_evals() and status.damaged
    again = run_matrix(loaded, Store(store.root), code="c0")
    assert again.ran == {"train": 1, "evaluate": 1} and not again.failed
    assert ck.read_bytes() == before[ck]
    # a record holds its wall-clock planning time; everything else comes back the same
    import io

    import pyarrow.parquet as pq

    def outcome(data: bytes) -> list[dict]:
        t = pq.read_table(io.BytesIO(data))
        return t.drop([c for c in t.column_names if c.endswith("_ms")]).to_pylist()

    assert outcome(rec.read_bytes()) == outcome(before[rec])
    assert sorted(p.name.split(".")[0] for p in (root / "damaged").rglob("*") if p.is_file())


def test_mlflow_holds_every_resolved_training_value_and_the_code_version(toy_matrix, tmp_path):
    from pathlib import Path

    from mlflow.tracking import MlflowClient

    from intact.provenance import code_version
    from orchestrator.tracking import Tracker

    loaded, store = toy_matrix
    tracker = Tracker(store.root, "toy")
    run_matrix(loaded, store, code="c0", tracker=tracker)
    tracker.close()
    client = MlflowClient(tracking_uri=f"sqlite:///{store.root}/mlflow.db")
    exp = client.get_experiment_by_name("toy")
    default = client.get_experiment("0")  # MLflow's own, created with the database
    assert default.artifact_location.startswith(Path(store.root).as_uri()), default
    runs = client.search_runs([exp.experiment_id], filter_string="tags.`intact.kind` = 'train'")
    assert len(runs) == 2
    m = loaded.resolved
    for run in runs:
        params, tags = run.data.params, run.data.tags
        for key, value in m.train.to_dict().items():
            assert params[f"resolved.train.{key}"] == str(value), key
        for key in ("enc_width", "enc_depth", "latent_dim", "image_size", "patch"):
            assert params[f"resolved.model.{key}"] == str(getattr(m.preset.model, key))
        assert "resolved.objective.sigreg_weight" in params
        assert "resolved.data.tworoom.episodes" in params
        assert params["objective"] in ("lewm", "goal_intact")
        assert tags["intact.code_version"] == code_version()
        assert tags["mlflow.source.git.commit"] == code_version().split("+")[0]


def test_a_cell_no_evaluation_reads_trains_to_its_last_epoch_once(
    tmp_path, toy_preset, monkeypatch
):
    """The matrix declares the LeWM cell although every evaluation of it is excepted: it
    is trained (to its last epoch), then done, and a re-run neither trains it again nor
    shows it as still to run."""
    from orchestrator.matrix.graph import expand_matrix

    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    path = tmp_path / "toy.yaml"
    path.write_text(MATRIX.replace("- {objective: lewm, planner: direct}", "- {objective: lewm}"))
    loaded, store = load_matrix(path), Store(tmp_path / "store")
    graph = expand_matrix(loaded, "c0")
    (lewm,) = [t for t in graph.trains if t.axes["objective"] == "lewm"]
    assert graph.epochs_of(lewm.id) == [toy_preset.train.epochs]
    first = run_matrix(loaded, store, code="c0")
    assert first.ran == {"dataset": 1, "train": 2, "evaluate": 8} and not first.failed
    assert store.checkpoint(lewm.id, toy_preset.train.epochs) is not None
    again = run_matrix(loaded, store, code="c0")
    assert sum(again.ran.values()) == 0 and again.skipped["train"] == 2
