"""`intact submit` against a real Ray Jobs API (a local Ray with its dashboard on
127.0.0.1): the matrix runs as a job and lands in its store, a second submit starts nothing,
a retry after a failed or stopped attempt is the next attempt id, and bad input exits 2."""

from __future__ import annotations

import os
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from typer.testing import CliRunner  # noqa: E402

from cli.main import app  # noqa: E402
from orchestrator.store import Store  # noqa: E402
from orchestrator.submit import submission_id  # noqa: E402

pytestmark = pytest.mark.waits  # the Jobs API's agent is waited for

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


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _agent_listens_on(port: int, monkeypatch) -> None:
    """Every local Ray's dashboard agent listens on 52365 unless told otherwise, and
    `ray.init` has no option for it: another test's Ray on the machine (the suite runs on
    several workers) would hold the port and this head would answer "No available agent".
    The default of Ray's own node parameters is pointed at a free port for this test."""
    from ray._private import parameter

    init = parameter.RayParams.__init__
    names = init.__code__.co_varnames[1 : init.__code__.co_argcount]
    defaults = list(init.__defaults__)
    defaults[names.index("dashboard_agent_listen_port") - (len(names) - len(defaults))] = port
    monkeypatch.setattr(init, "__defaults__", tuple(defaults))


@pytest.fixture
def jobs_api(monkeypatch):
    """A local Ray with its dashboard (the Jobs API) on a free loopback port; the job
    drivers it starts find this environment's `intact` on their PATH.

    Ray's job supervisor gives each job driver the address in `<temp dir>/ray_current_cluster`
    (written by `ray start`) or else any GCS process it finds on the machine: beside another
    test's local Ray, a job's driver was sent to that cluster, whose tasks then could not find
    the job's package ("Failed to download runtime_env file package"). The cluster keeps
    its own temporary directory, with its address written there as `ray start` would."""
    from ray.job_submission import JobSubmissionClient

    bin_dir = str(Path(sys.executable).parent)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    port, agent_port = _free_port(), _free_port()
    _agent_listens_on(agent_port, monkeypatch)
    # short: Ray's socket paths under it must fit a Unix socket name
    temp_dir = tempfile.mkdtemp(prefix="rayjobs-", dir="/tmp")
    ray.init(
        address="local",
        num_cpus=2,
        _node_ip_address="127.0.0.1",
        _temp_dir=temp_dir,
        include_dashboard=True,
        dashboard_host="127.0.0.1",
        dashboard_port=port,
        log_to_driver=False,
    )
    Path(temp_dir, "ray_current_cluster").write_text(ray.get_runtime_context().gcs_address)
    url = f"http://127.0.0.1:{port}"
    try:
        yield url, JobSubmissionClient(url)
    finally:
        ray.shutdown()
        shutil.rmtree(temp_dir, ignore_errors=True)


def _wait(client, sid: str, timeout: float = 300.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.get_job_status(sid)
        if status.is_terminal():
            return str(status.value)
        time.sleep(0.5)
    raise AssertionError(f"{sid} still {status} after {timeout} s:\n{client.get_job_logs(sid)}")


def test_a_matrix_runs_as_one_job_and_a_second_submit_starts_nothing(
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
    sid = res.stdout.split()[1]
    res = runner.invoke(app, ["submit", "m.yaml", "--address", url])  # while it runs, or after
    assert res.exit_code == 0 and f": {sid}" in res.stdout and "already submitted" in res.stdout
    assert _wait(client, sid) == "SUCCEEDED", client.get_job_logs(sid)[-3000:]
    logs = client.get_job_logs(sid)
    assert "ran {" in logs
    # its driver ran on this cluster, not on another local Ray of the machine
    assert f"Ray cluster at address: {ray.get_runtime_context().gcs_address}" in logs, logs
    res = runner.invoke(app, ["submit", "m.yaml", "--address", url])
    assert res.exit_code == 0 and f"already submitted (succeeded): {sid}" in res.stdout
    submitted = {j.submission_id for j in client.list_jobs()} - {None}  # None: this driver
    assert submitted == {sid}
    assert len(Store(store, create=False).done_evals()) == 2
    res = runner.invoke(app, ["status", "m.yaml"])
    assert res.exit_code == 0 and "│ evaluate │    2 │    2 │" in res.stdout, res.stdout


class _Jobs:
    """A Jobs API that knows some submission ids with their statuses."""

    def __init__(self, statuses: dict[str, str]) -> None:
        self.statuses = dict(statuses)
        self.submitted: list[dict] = []

    def get_job_status(self, sid: str):
        from ray.job_submission import JobStatus

        if sid not in self.statuses:
            raise RuntimeError(f"Request failed with status code 404: Job {sid} does not exist.")
        return JobStatus(self.statuses[sid])

    def submit_job(self, **kw):
        self.submitted.append(kw)
        self.statuses[kw["submission_id"]] = "PENDING"
        return kw["submission_id"]


def test_after_a_failed_or_stopped_attempt_the_next_one_is_submitted(tmp_path):
    """A retry after attempts that ended without success is `<id>-<n>` and waits for the
    store (the last attempt's driver may still be exiting); a running one is left alone."""
    from orchestrator.submit import prepare, submit

    (tmp_path / "m.yaml").write_text(MATRIX.format(store=tmp_path / "store"))
    job = prepare(tmp_path / "m.yaml", None, tmp_path)
    assert "--wait-for-store" in job.entrypoint
    jobs = _Jobs({job.base_id: "FAILED", f"{job.base_id}-2": "STOPPED"})
    got = submit(jobs, job, {"A": "1"})
    assert got.new and got.submission_id == f"{job.base_id}-3"
    (call,) = jobs.submitted
    assert call["runtime_env"]["env_vars"]["A"] == "1"
    again = submit(jobs, job, {})
    assert not again.new and again.submission_id == f"{job.base_id}-3"
    assert len(jobs.submitted) == 1


class _AgentLate(_Jobs):
    """A head whose job agent registers only after `late` refusals (Ray's 500)."""

    def __init__(self, late: int) -> None:
        super().__init__({})
        self.late = late

    def submit_job(self, **kw):
        if self.late:
            self.late -= 1
            raise RuntimeError(
                "Request failed with status code 500: No available agent to submit job, "
                "please try again later.."
            )
        return super().submit_job(**kw)


def test_a_head_without_a_job_agent_yet_is_asked_again_within_a_bound(tmp_path):
    """Right after a cluster starts its head may have no job agent: the submission is asked
    again (once landed, never twice); past the bound, the refusal reaches the user."""
    from orchestrator.submit import _submit_when_an_agent_is_up, prepare

    (tmp_path / "m.yaml").write_text(MATRIX.format(store=tmp_path / "store"))
    job = prepare(tmp_path / "m.yaml", None, tmp_path)
    late = _AgentLate(2)
    got = _submit_when_an_agent_is_up(late, job, {}, wait_s=10)
    assert got.new and got.submission_id == job.base_id and len(late.submitted) == 1
    with pytest.raises(RuntimeError, match="No available agent"):
        _submit_when_an_agent_is_up(_AgentLate(100), job, {}, wait_s=1)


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
