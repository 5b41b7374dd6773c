"""A crash or a kill loses no completed result and duplicates none: `intact run` stopped by
SIGINT mid-evaluation, Ray worker processes killed mid-evaluation and mid-training, and the
local Ray node itself killed mid-run, all end with exactly the expected episode rows once
the matrix is run (again, or by the run itself restarting its node)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

from orchestrator.executors.ray_executor import run_matrix_ray  # noqa: E402
from orchestrator.matrix.load import load_matrix  # noqa: E402
from orchestrator.store import Store  # noqa: E402

EPISODES = 3


PLANNERS = "{direct: {}, pure_cem: {samples: 100, iterations: 5, elites: 10}, random: {}}"
JOBS = 2 * 2 * 2 * 3  # cells x epochs x eval seeds x planners


def _matrix(store: Path) -> str:
    return f"""\
name: interrupts
store: {store}
executor: {{ray: {{num_cpus: 2}}}}
tracking: {{enabled: false}}
tasks: [tworoom]
train:
  preset: smoke
  axes: {{seed: [0, 42], objective: [goal_intact]}}
  resources: {{cpus: 1}}
eval:
  epochs: all
  eval_seed: [0, 1]
  episodes: {EPISODES}
  planners: {PLANNERS}
  resources: {{cpus: 1}}
"""


def _check_rows(store: Store, jobs: int) -> None:
    rows = store.read_records().to_pylist()
    keys = [(r["job_id"], r["episode"]) for r in rows]
    assert len(keys) == len(set(keys)), "duplicated episode rows"
    assert len({r["job_id"] for r in rows}) == jobs
    assert len(rows) == jobs * EPISODES


def _default_sigint() -> None:
    """In the child, before exec: SIGINT back to its default disposition. A test run started
    in the background of a non-interactive shell (`cmd &` in a script, as some CI runners
    do) inherits SIGINT ignored, and Python then never raises KeyboardInterrupt: the
    interrupted run would finish and exit 0."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


# Ray's detector of a lost node: a health check each second, dead after 3 missed (Ray's
# default waits 15 s, idle; the node is on this machine, so nothing but its death is missed)
QUICK_DETECTOR = {
    "RAY_health_check_period_ms": "1000",
    "RAY_health_check_timeout_ms": "1000",
    "RAY_health_check_failure_threshold": "3",
}


def _intact(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        **(env or {}),
    }
    return subprocess.Popen(
        [sys.executable, "-m", "cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_default_sigint,
    )


def test_sigint_mid_evaluation_then_rerun_completes_exactly(tmp_path):
    store_dir = tmp_path / "store"
    path = tmp_path / "m.yaml"
    path.write_text(_matrix(store_dir))
    proc = _intact("run", str(path), "--no-progress")
    records = store_dir / "records"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        done = len(list(records.glob("*.parquet"))) if records.exists() else 0
        if done >= 3:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be interrupted:\n" + (
        proc.stdout.read() if proc.stdout else ""
    )
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130, out
    assert "interrupted" in out
    partial = len(list(records.glob("*.parquet")))
    assert 3 <= partial < JOBS, partial

    again = _intact("run", str(path), "--no-progress")
    out, _ = again.communicate(timeout=600)
    assert again.returncode == 0, out
    _check_rows(Store(store_dir), JOBS)
    assert f"'evaluate': {JOBS - partial}" in out  # only what was missing ran


@pytest.fixture
def ray_down():
    yield
    ray.shutdown()


def test_killed_workers_are_retried_and_resumed_without_duplicates(tmp_path, ray_down, killer):
    store_dir = tmp_path / "store"
    path = tmp_path / "m.yaml"
    path.write_text(_matrix(store_dir))
    loaded, store = load_matrix(path), Store(store_dir)
    ck_root = store_dir / "checkpoints"
    # a training task's worker dies once its first epoch checkpoint is on disk, and an evaluation
    # worker while it evaluates
    rules = [
        ("ray::_train_task", lambda: any(ck_root.glob("*/epoch_1.pt"))),
        ("ray::_eval_task", lambda: True),
    ]
    with killer(rules) as (killed_train, killed_eval):
        rep = run_matrix_ray(loaded, store, code="c0")
    assert killed_train and killed_eval, (killed_train, killed_eval)
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran["evaluate"] == JOBS
    _check_rows(store, JOBS)
    for metrics in ck_root.glob("*/metrics.jsonl"):
        steps = [json.loads(line)["step"] for line in metrics.read_text().splitlines()]
        assert steps == sorted(set(steps)), f"{metrics}: duplicated or unordered steps"


def test_a_lost_local_ray_node_is_restarted_and_the_run_goes_on(tmp_path):
    """The raylet killed mid-evaluation (as the OOM killer does): the same `intact run`
    says so, starts a new local node and finishes every job, none recorded as failed."""
    store_dir = tmp_path / "store"
    path = tmp_path / "m.yaml"
    path.write_text(_matrix(store_dir))
    proc = _intact("run", str(path), "--no-progress", env=QUICK_DETECTOR)
    records = store_dir / "records"
    deadline = time.monotonic() + 240
    raylets: list[int] = []
    while time.monotonic() < deadline and proc.poll() is None and not raylets:
        if records.exists() and len(list(records.glob("*.parquet"))) >= 2:
            for p in psutil.Process(proc.pid).children(recursive=True):
                try:
                    if p.name() == "raylet":
                        p.kill()
                        raylets.append(p.pid)
                except psutil.Error:
                    continue
        time.sleep(0.2)
    assert raylets, "the run ended before its node could be killed:\n" + (
        proc.stdout.read() if proc.stdout else ""
    )
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode == 0, out
    assert "the local Ray node was lost" in out and "restarting it (1 of 2)" in out, out
    assert "failed 0" in out, out
    store = Store(store_dir)
    _check_rows(store, JOBS)
    assert not list((store_dir / "ledger").glob("*.json")), "a job was recorded as failed"
