"""`intact submit` against a real Ray Jobs API (a local Ray with its dashboard on
127.0.0.1): the matrix runs as a job and lands in its store, a second submit starts nothing,
a stopped job's resubmission is a new attempt that resumes, and bad input exits 2."""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from typer.testing import CliRunner  # noqa: E402

from cli.main import app  # noqa: E402
from orchestrator.store import Store  # noqa: E402
from orchestrator.submit import submission_id  # noqa: E402

runner = CliRunner()

MATRIX = """\
name: submitted
store: {store}
tracking: {{enabled: false}}
tasks: [tworoom]
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  epochs: last
  eval_seed: [0, 1]
  episodes: 2
  planners: {{direct: {{}}}}
"""


@pytest.fixture
def jobs_api(monkeypatch):
    """A local Ray with its dashboard (the Jobs API) on a free loopback port; the job
    drivers it starts find this environment's `intact` on their PATH."""
    from ray.job_submission import JobSubmissionClient

    bin_dir = str(Path(sys.executable).parent)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray.init(
        address="local",
        num_cpus=2,
        _node_ip_address="127.0.0.1",
        include_dashboard=True,
        dashboard_host="127.0.0.1",
        dashboard_port=port,
        log_to_driver=False,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        yield url, JobSubmissionClient(url)
    finally:
        ray.shutdown()


def _wait(client, sid: str, timeout: float = 300.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.get_job_status(sid)
        if status.is_terminal():
            return str(status.value)
        time.sleep(0.5)
    raise AssertionError(f"{sid} still {status} after {timeout} s")


def test_a_matrix_is_submitted_once_and_a_stopped_job_resumes_as_a_new_attempt(
    jobs_api, tmp_path, monkeypatch
):
    url, client = jobs_api
    work = tmp_path / "work"
    work.mkdir()
    store = tmp_path / "store"
    (work / "m.yaml").write_text(MATRIX.format(store=store))
    monkeypatch.chdir(work)

    res = runner.invoke(app, ["submit", "m.yaml", "--address", url])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith("submitted: intact-submitted-")
    first = res.stdout.split()[1]
    client.stop_job(first)
    assert _wait(client, first) == "STOPPED"

    res = runner.invoke(app, ["submit", "m.yaml", "--address", url])
    assert res.exit_code == 0, res.output
    second = res.stdout.split()[1]
    assert second == f"{first}-2", res.stdout
    assert _wait(client, second) == "SUCCEEDED", client.get_job_logs(second)[-3000:]
    assert "ran {" in client.get_job_logs(second)

    # the same matrix again: nothing new is started, the finished job is reported
    res = runner.invoke(app, ["submit", "m.yaml", "--address", url])
    assert res.exit_code == 0 and f"already submitted (succeeded): {second}" in res.stdout
    submitted = {j.submission_id for j in client.list_jobs()} - {None}  # None: this driver
    assert submitted == {first, second}
    assert len(Store(store, create=False).done_evals()) == 2
    res = runner.invoke(app, ["status", "m.yaml"])
    assert res.exit_code == 0 and "│ evaluate │    2 │    2 │" in res.stdout, res.stdout


def test_bad_submissions_exit_2_and_submit_nothing(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "m.yaml").write_text(MATRIX.format(store=tmp_path / "store"))
    outside = tmp_path / "outside.yaml"
    outside.write_text(MATRIX.format(store=tmp_path / "store"))
    monkeypatch.chdir(work)
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        dead = f"http://127.0.0.1:{s.getsockname()[1]}"
    for args, fragment in (
        (["submit", "m.yaml", "--address", dead], "no Ray Jobs API there"),
        (["submit", str(outside), "--address", dead], "must lie under the working directory"),
        (["submit", "m.yaml", "--env", "NOVALUE"], "expected KEY=VALUE"),
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert fragment in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "store").exists()


def test_the_submission_id_follows_the_matrix_and_its_store():
    a = submission_id("laptop 4-task!", "h1", "runs/x")
    assert a.startswith("intact-laptop-4-task-") and a == submission_id(
        "laptop 4-task!", "h1", "runs/x"
    )
    assert a != submission_id("laptop 4-task!", "h1", "s3://b/x")
    assert a != submission_id("laptop 4-task!", "h2", "runs/x")
