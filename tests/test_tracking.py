"""MLflow tracking by the driver, against a real sqlite store (one per module: init is slow)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from orchestrator import tracking
from orchestrator.tracking import JOB_TAG, PARENT_TAG, STEP_TAG, Tracker

EXPERIMENT = "tests"


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("store")


@pytest.fixture(scope="module")
def client(root):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")


@pytest.fixture
def logged() -> list[str]:
    return []


@pytest.fixture
def tracker(root, logged) -> Tracker:
    return Tracker(root, EXPERIMENT, log=logged.append)


def runs_of(client, job_id: str) -> list:
    exp = client.get_experiment_by_name(EXPERIMENT)
    return client.search_runs([exp.experiment_id], filter_string=f"tags.`{JOB_TAG}` = '{job_id}'")


def one_run(client, job_id: str):
    found = runs_of(client, job_id)
    assert len(found) == 1, [r.info.run_id for r in found]
    return found[0]


def steps(client, run_id: str, key: str) -> list[int]:
    return sorted(m.step for m in client.get_metric_history(run_id, key))


def loss_rows(steps_: range) -> list[dict]:
    return [
        {"step": s, "epoch": 1 + s // 10, "total_steps": 100, "loss": 1.0 / (s + 1), "lr": 1e-3}
        for s in steps_
    ]


def test_lazy_until_something_is_logged(tmp_path):
    """Importing, constructing and calling with nothing to log neither imports nor creates."""
    code = textwrap.dedent(
        f"""
        import sys
        from orchestrator.tracking import Tracker
        t = Tracker({str(tmp_path)!r}, "x")
        t.log_metrics("train-a", [])
        t.log_metrics("train-a", [{{"epoch": 1, "loss": 0.5}}])  # no step: nothing to log
        t.close()
        print("mlflow" in sys.modules, t.uri)
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    imported, uri = out.stdout.split()
    assert imported == "False"
    assert uri == f"sqlite:///{tmp_path.resolve() / 'mlflow.db'}"
    assert list(tmp_path.iterdir()) == []


def test_disabled_tracker_does_nothing(tmp_path, logged):
    t = Tracker(tmp_path, EXPERIMENT, log=logged.append, enabled=False)
    t.start_train("train-off", "off", {"a": 1})
    t.log_metrics("train-off", loss_rows(range(3)))
    t.log_eval("train-off", "evaluate-off", "ev", {}, {"success_rate": 1.0})
    t.finish_train("train-off", "FINISHED")
    t.close()
    assert not t.enabled
    assert logged == []
    assert list(tmp_path.iterdir()) == []


def test_train_run_params_metrics_checkpoint(tracker, client, logged):
    params = {
        "objective": "goal_intact",
        "train": {"lr": 1e-3, "epochs": 2, "opt": {"betas": [0.9, 0.99]}},
        "seed": 42,
        "long": "x" * 7000,
        "note": None,
    }
    tracker.start_train("train-basic", "tworoom/goal_intact/seed=42", params)
    rows = loss_rows(range(0, 30, 10))
    rows[1]["phase"] = "warmup"  # not a number: not a metric
    tracker.log_metrics("train-basic", rows)
    tracker.log_checkpoint("train-basic", 1, "ab" * 32, "/store/checkpoints/x/epoch_1.pt")
    tracker.finish_train("train-basic", "FINISHED")

    run = one_run(client, "train-basic")
    assert run.info.status == "FINISHED"
    assert run.info.run_name == "tworoom/goal_intact/seed=42"
    assert run.data.tags["intact.kind"] == "train"
    p = run.data.params
    assert p["objective"] == "goal_intact"
    assert p["train.lr"] == "0.001" and p["train.epochs"] == "2"
    assert p["train.opt.betas"] == "[0.9, 0.99]"
    assert p["seed"] == "42" and p["note"] == "None"
    assert p["long"] == "x" * 6000
    assert steps(client, run.info.run_id, "loss") == [0, 10, 20]
    assert steps(client, run.info.run_id, "lr") == [0, 10, 20]
    loss = {m.step: m.value for m in client.get_metric_history(run.info.run_id, "loss")}
    assert loss[10] == pytest.approx(1 / 11)
    assert set(run.data.metrics) == {"loss", "lr"}  # no step/epoch/total_steps/phase
    assert run.data.tags[STEP_TAG] == "20"
    assert run.data.tags["checkpoint.epoch_1.sha256"] == "ab" * 32
    assert run.data.tags["checkpoint.epoch_1.path"] == "/store/checkpoints/x/epoch_1.pt"
    assert logged == []


def test_batches_respect_limits(tracker, client, logged, monkeypatch):
    from mlflow.tracking import MlflowClient

    calls: list[tuple[int, int, int]] = []
    real = MlflowClient.log_batch

    def spy(self, run_id, metrics=(), params=(), tags=(), **kw):
        calls.append((len(metrics), len(params), len(tags)))
        return real(self, run_id, metrics=metrics, params=params, tags=tags, **kw)

    monkeypatch.setattr(MlflowClient, "log_batch", spy)
    tracker.start_train("train-batch", "batch", {"a": 1})
    tracker.log_metrics("train-batch", loss_rows(range(6)))  # 12 points: one batch
    assert [c for c in calls if c[0]] == [(12, 0, 1)]

    calls.clear()
    monkeypatch.setattr(tracking, "MAX_METRICS_PER_BATCH", 5)
    monkeypatch.setattr(tracking, "MAX_PARAMS_PER_BATCH", 3)
    tracker.log_metrics("train-batch", loss_rows(range(6, 11)))  # 5 rows x 2 metrics
    assert [c[0] for c in calls] == [4, 4, 2]
    tracker.start_train("train-batch2", "batch2", {f"p{i}": i for i in range(7)})
    assert [c[1] for c in calls if c[1]] == [3, 3, 1]

    run = one_run(client, "train-batch")
    assert steps(client, run.info.run_id, "loss") == list(range(11))
    assert len(one_run(client, "train-batch2").data.params) == 7
    assert logged == []


def test_rerun_duplicates_nothing(root, tracker, client, logged):
    tracker.start_train("train-rerun", "rerun", {"seed": 0})
    tracker.log_metrics("train-rerun", loss_rows(range(5)))
    tracker.log_metrics("train-rerun", loss_rows(range(3)))  # same tracker, old rows
    tracker.log_eval("train-rerun", "evaluate-rerun", "ev", {"episodes": 5}, {"success": 0.4})
    tracker.close()

    again = Tracker(root, EXPERIMENT, log=logged.append)  # a second `intact run`
    again.start_train("train-rerun", "rerun", {"seed": 0})
    again.log_metrics("train-rerun", loss_rows(range(2, 8)))  # overlaps steps 2..4
    again.finish_train("train-rerun", "FINISHED")
    again.log_eval("train-rerun", "evaluate-rerun", "ev", {"episodes": 5}, {"success": 0.4})

    run = one_run(client, "train-rerun")
    assert steps(client, run.info.run_id, "loss") == list(range(8))
    assert steps(client, run.info.run_id, "lr") == list(range(8))
    assert run.info.status == "FINISHED"
    child = one_run(client, "evaluate-rerun")
    assert len(client.get_metric_history(child.info.run_id, "success")) == 1
    assert logged == []


def test_eval_is_a_child_of_the_cell_run(tracker, client, logged):
    tracker.start_train("train-parent", "parent", {"seed": 1})
    params = {"planner": "pure_cem", "planner_params": {"samples": 300}, "eval_seed": 1}
    summary = {"success_rate": 0.5, "mean_steps": 41.5, "planning_ms": 12.0, "tag": "n/a"}
    tracker.log_eval("train-parent", "evaluate-child", "cem/seed=1", params, summary)
    # No training run yet: the parent is created on demand and ended.
    tracker.log_eval("train-orphan", "evaluate-orphan", "direct", {}, {"success_rate": 1.0})
    assert runs_of(client, "evaluate-child") == []  # queued for one insert
    tracker.flush()

    parent = one_run(client, "train-parent")
    child = one_run(client, "evaluate-child")
    assert child.data.tags[PARENT_TAG] == parent.info.run_id
    assert child.data.tags["intact.train_job_id"] == "train-parent"
    assert child.data.tags["intact.kind"] == "evaluate"
    assert child.info.status == "FINISHED" and child.info.run_name == "cem/seed=1"
    assert child.data.params["planner_params.samples"] == "300"
    assert child.data.metrics == {"success_rate": 0.5, "mean_steps": 41.5, "planning_ms": 12.0}
    orphan_parent = one_run(client, "train-orphan")
    assert orphan_parent.info.status == "FINISHED"
    orphan = one_run(client, "evaluate-orphan")
    assert orphan.data.tags[PARENT_TAG] == orphan_parent.info.run_id
    assert logged == []


def test_evaluations_cost_no_client_call_and_no_search(root, client, logged, monkeypatch):
    """The experiment's runs are read once per connection (`Tracker._index`); after that
    new evaluations are queued and inserted in one transaction (no client call), and a
    second tracker (a rerun) finds the finished runs in its index and sends nothing."""
    from mlflow.tracking import MlflowClient

    calls: list[str] = []
    for name in ("search_runs", "create_run", "log_batch", "set_terminated", "get_run"):
        real = getattr(MlflowClient, name)

        def spy(self, *a, _real=real, _name=name, **kw):
            calls.append(_name)
            return _real(self, *a, **kw)

        monkeypatch.setattr(MlflowClient, name, spy)
    inserts: list[int] = []
    real_insert = tracking._Batch.insert

    def count(self, queued, *a):
        inserts.append(len(queued))
        return real_insert(self, queued, *a)

    monkeypatch.setattr(tracking._Batch, "insert", count)
    first = Tracker(root, EXPERIMENT, log=logged.append)
    first.start_train("train-calls", "calls", {"seed": 3})
    first.finish_train("train-calls", "FINISHED")
    calls.clear()
    for i in range(5):
        first.log_eval("train-calls", f"evaluate-calls-{i}", "ev", {"eval_seed": i}, {"success": 1})
    first.flush_due()  # younger than FLUSH_S: still queued
    assert calls == [] and inserts == []
    first.close()
    assert calls == [] and inserts == [5]
    again = Tracker(root, EXPERIMENT, log=logged.append)
    for i in range(5):
        again.log_eval("train-calls", f"evaluate-calls-{i}", "ev", {"eval_seed": i}, {"success": 1})
    again.close()
    assert set(calls) == {"search_runs"} and inserts == [5], calls  # the index; nothing written
    for i in range(5):
        run = one_run(client, f"evaluate-calls-{i}")
        assert run.info.status == "FINISHED" and run.data.metrics == {"success": 1.0}
        assert run.data.params == {"eval_seed": str(i)}
    assert logged == []


def _seen(client, job_id: str) -> dict:
    """What MLflow shows of a run, without what differs between two runs of one job."""
    run = one_run(client, job_id)
    tags = dict(run.data.tags)
    tags.pop(PARENT_TAG)
    # values as repr: a NaN then equals a NaN
    history = {
        k: [(m.step, repr(m.value)) for m in client.get_metric_history(run.info.run_id, k)]
        for k in run.data.metrics
    }
    return {
        "info": (run.info.status, run.info.run_name, run.info.lifecycle_stage,
                 run.info.user_id, run.info.artifact_uri.endswith("/artifacts")),
        "tags": tags, "params": dict(run.data.params),
        "metrics": {k: repr(v) for k, v in run.data.metrics.items()},
        "history": history,
    }  # fmt: skip


def test_a_batched_run_reads_back_as_the_clients_own(tmp_path, logged, monkeypatch):
    """The same evaluations through the client (three calls each) and through the batched
    insert: MLflow reads back the same runs, NaN and infinity included; and when the insert
    is refused the runs go through the client, with one line said."""
    from mlflow.tracking import MlflowClient

    summary = {"success_rate": 0.25, "nan": float("nan"), "inf": float("inf"), "n": 3,
               "flag": True, "text": "skipped", "bad key!": 1.5}  # fmt: skip
    params = {"planner": "pure_cem", "planner_params": {"samples": 300, "sigma0": 0.25}}
    seen = {}
    for way in ("client", "batch", "refused"):
        root = tmp_path / way
        t = Tracker(root, EXPERIMENT, log=logged.append)
        t.start_train("train-x", "x", {"seed": 0})
        if way == "client":
            t._connect()
            t._batch = None
        elif way == "refused":

            def refuse(self, *a):
                raise RuntimeError("no such table: runs")

            monkeypatch.setattr(tracking._Batch, "insert", refuse)
        for i in range(3):
            t.log_eval("train-x", f"eval-{i}", f"cem/{i}", params, {**summary, "i": i})
        t.close()
        monkeypatch.undo()
        client = MlflowClient(tracking_uri=f"sqlite:///{root / 'mlflow.db'}")
        seen[way] = [_seen(client, f"eval-{i}") for i in range(3)]
        parent = one_run(client, "train-x").info.run_id
        assert {one_run(client, f"eval-{i}").data.tags[PARENT_TAG] for i in range(3)} == {parent}
    assert seen["batch"] == seen["client"] == seen["refused"]
    assert seen["batch"][0]["metrics"]["inf"] == repr(1.7976931348623157e308)
    assert len(logged) == 1 and "logging them one by one" in logged[0], logged


def test_close_kills_unfinished_runs(tracker, client):
    tracker.start_train("train-killed", "killed", {})
    tracker.start_train("train-done", "done", {})
    tracker.finish_train("train-done", "FINISHED")
    tracker.close()
    assert one_run(client, "train-killed").info.status == "KILLED"
    assert one_run(client, "train-done").info.status == "FINISHED"


def exercise(t: Tracker, job: str) -> None:
    t.start_train(job, "x", {"a": 1})
    t.log_metrics(job, loss_rows(range(3)))
    t.log_checkpoint(job, 1, "00" * 32, "/p")
    t.log_eval(job, f"{job}-eval", "ev", {}, {"success_rate": 1.0})
    t.finish_train(job, "FAILED")
    t.close()


def test_broken_store_warns_once_and_disables(tmp_path, logged):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    t = Tracker(blocker / "store", EXPERIMENT, log=logged.append)
    exercise(t, "train-broken")  # never raises
    assert len(logged) == 1 and "start_train" in logged[0], logged
    assert not t.enabled
    user = Tracker(tmp_path, EXPERIMENT, uri=f"sqlite:///{blocker}/x.db", log=logged.append)
    exercise(user, "train-broken")
    assert len(logged) == 2 and not user.enabled

    def bad_log(msg: str) -> None:
        raise RuntimeError("log is broken too")

    quiet = Tracker(blocker / "store", EXPERIMENT, log=bad_log)
    exercise(quiet, "train-broken")
    assert not quiet.enabled


def test_client_error_warns_once_without_retries(tracker, client, logged, monkeypatch):
    from mlflow.tracking import MlflowClient

    tracker.log_checkpoint("train-flaky", 1, "11" * 32, "/p")  # connected and working
    calls = []

    def boom(self, *args, **kwargs):
        calls.append(args)
        raise ConnectionError("tracking server went away")

    monkeypatch.setattr(MlflowClient, "log_batch", boom)
    exercise(tracker, "train-flaky")
    assert len(calls) == 1
    assert len(logged) == 1 and "ConnectionError" in logged[0], logged
    assert not tracker.enabled
    monkeypatch.undo()
    run = one_run(client, "train-flaky")
    assert run.data.params == {} and run.data.metrics == {}
    assert runs_of(client, "train-flaky-eval") == []
