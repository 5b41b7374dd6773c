"""Kills on a store that is a bucket (moto's S3 server on 127.0.0.1): Ray worker processes
killed mid-training and mid-evaluation, and the driver itself killed with its whole local Ray,
end with exactly the expected episode rows, resumed from the bucket alone (the second
driver runs with another node-local cache, as another machine would)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.fs as pafs
import pytest

ray = pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

from orchestrator.executors.ray_executor import run_matrix_ray  # noqa: E402
from orchestrator.matrix.load import load_matrix  # noqa: E402
from orchestrator.store import Store  # noqa: E402
from orchestrator.store.staging import COMMIT_FILE  # noqa: E402

EPISODES = 3
PLANNERS = "{direct: {}, pure_cem: {samples: 100, iterations: 5, elites: 10}, random: {}}"
JOBS = 2 * 2 * 2 * 3  # cells x epochs x eval seeds x planners


def _matrix(store: str) -> str:
    return f"""\
name: s3-kills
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


def _files(fs: pafs.FileSystem, prefix: str) -> list[str]:
    sel = pafs.FileSelector(prefix, recursive=True, allow_not_found=True)
    return [i.path for i in fs.get_file_info(sel) if i.type == pafs.FileType.File]


def _records(fs: pafs.FileSystem, root: str) -> int:
    """Committed records files under the store (temporaries are hidden, dot-named)."""
    names = (p.rsplit("/", 1)[-1] for p in _files(fs, f"{root}/records"))
    return sum(1 for n in names if n.endswith(".parquet") and not n.startswith("."))


def _check_rows(store: Store) -> None:
    rows = store.read_records().to_pylist()
    keys = [(r["job_id"], r["episode"]) for r in rows]
    assert len(keys) == len(set(keys)), "duplicated episode rows"
    assert len({r["job_id"] for r in rows}) == JOBS
    assert len(rows) == JOBS * EPISODES


def test_killed_workers_on_a_bucket_are_retried_and_resumed_without_duplicates(
    aws, tmp_path, killer
):
    fs, bucket = aws
    root = f"{bucket}/stores/kills"
    path = tmp_path / "m.yaml"
    path.write_text(_matrix(f"s3://{root}"))
    loaded, store = load_matrix(path), Store(f"s3://{root}")

    def first_epoch_published() -> bool:
        return any(p.endswith(f"/epoch_1/{COMMIT_FILE}") for p in _files(fs, f"{root}/checkpoints"))

    rules = [("ray::_train_task", first_epoch_published), ("ray::_eval_task", lambda: True)]
    try:
        with killer(rules) as (killed_train, killed_eval):
            rep = run_matrix_ray(loaded, store, code="c0")
    finally:
        ray.shutdown()
    assert killed_train and killed_eval, (killed_train, killed_eval)
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran["evaluate"] == JOBS
    _check_rows(Store(f"s3://{root}"))


def _intact(path: Path, cache: Path, *args: str) -> subprocess.Popen:
    """`intact run` in its own session (its local Ray with it), with its own node cache and
    a bucket lease of 5 s (`orchestrator.store.lease`), so a killed driver's lease expires
    within the test."""
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "INTACT_CACHE": str(cache),
        "INTACT_LEASE_TTL_S": "5",
    }
    return subprocess.Popen(
        [sys.executable, "-m", "cli", "run", str(path), "--no-progress", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def test_a_killed_driver_resumes_from_the_bucket_alone(aws, tmp_path):
    """The driver and every process of its local Ray killed -9 once some evaluations are
    committed; a second driver with an empty node cache runs only what is missing."""
    fs, bucket = aws
    root = f"{bucket}/stores/driver"
    path = tmp_path / "m.yaml"
    path.write_text(_matrix(f"s3://{root}"))
    proc = _intact(path, tmp_path / "machine-1")
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and _records(fs, root) < 2:
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed:\n" + (
        proc.stdout.read() if proc.stdout else ""
    )
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    for p in psutil.process_iter(["cmdline"]):  # nothing of its Ray may outlive it
        with_session = False
        try:
            with_session = os.getsid(p.pid) == proc.pid
        except (ProcessLookupError, PermissionError):
            continue
        if with_session:
            p.kill()
    partial = _records(fs, root)
    assert 2 <= partial < JOBS, partial

    # the dead driver's lease is still fresh: the new one waits for it to expire, takes it
    # over and says whose it was
    again = _intact(path, tmp_path / "machine-2", "--wait-for-store", "60")
    out, _ = again.communicate(timeout=600)
    assert again.returncode == 0, out
    assert "took over the expired lease of pid" in out, out
    _check_rows(Store(f"s3://{root}"))
    assert f"'evaluate': {JOBS - partial}" in out, out  # only what was missing ran
