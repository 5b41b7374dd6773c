"""`intact submit`: a matrix sent to a Ray cluster through the Jobs API, at most once.

The job's submission id is derived from the matrix (its name and the hash of what it
computes, `orchestrator.store.records.matrix_hash`) and the store it writes to, so submitting
the same matrix again finds the job already submitted and reports it instead of starting a
second driver on the same store. Only when that job has ended without success (failed,
stopped) does a resubmission start a new attempt, `<id>-2`, `<id>-3`, ...: `intact run`
resumes from the store, so a retry runs only what is missing. The job is the same
`intact run MATRIX --no-progress` a laptop runs, in a runtime environment whose working
directory is the current one (the matrix must lie under it); `intact status MATRIX` then
works from any machine that can read the store.
"""

from __future__ import annotations

import hashlib
import re
import shlex
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

# What never travels to the cluster: stores, environments, caches, the repository itself.
EXCLUDES = [".git", ".venv", "runs", "docs", "**/__pycache__", "**/.pytest_cache", "mlruns"]
ENV_VARS = {"MUJOCO_GL": "egl", "RAY_USAGE_STATS_ENABLED": "0", "MLFLOW_DISABLE_TELEMETRY": "true"}
ACTIVE = {"PENDING", "RUNNING"}


@dataclass(frozen=True)
class Submitted:
    submission_id: str
    status: str
    new: bool  # whether this call started it


def submission_id(name: str, matrix_hash: str, store: str) -> str:
    """`intact-<name>-<12 hex>`: the matrix's name (made safe for an id) and a hash of what
    it computes together with the store it writes to."""
    safe = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:40] or "matrix"
    digest = hashlib.sha256(f"{matrix_hash}\0{store}".encode()).hexdigest()[:12]
    return f"intact-{safe}-{digest}"


def _status(client: Any, sid: str) -> str | None:
    """The job's status, or None when the cluster has no job of that id."""
    try:
        return str(client.get_job_status(sid).value)
    except RuntimeError as exc:  # the SDK's "job does not exist"
        if "does not exist" in str(exc) or "404" in str(exc):
            return None
        raise


@dataclass(frozen=True)
class Submission:
    """What `intact submit` sends: validated and resolved before the cluster is asked."""

    base_id: str
    entrypoint: str
    matrix: str
    store: str
    cwd: Path


def prepare(matrix: Path, store: str | None, cwd: Path) -> Submission:
    """The job for a matrix (validated: a malformed one raises `MatrixError`), which must
    lie under `cwd`, the working directory the job uploads."""
    from orchestrator.executors import matrix_options
    from orchestrator.matrix.load import load_matrix
    from orchestrator.matrix.spec import MatrixError
    from orchestrator.store.records import matrix_hash

    loaded = load_matrix(matrix)
    matrix_options(loaded)  # the job runs the matrix's executor: refuse a bad one here
    where = store or loaded.spec.store_path
    try:
        rel = matrix.resolve().relative_to(cwd.resolve())
    except ValueError:
        raise MatrixError(
            str(matrix), None, "<file>", f"must lie under the working directory {cwd} (it is "
            "what the job uploads)"
        ) from None  # fmt: skip
    # a retry may start while a stopped attempt's driver is still exiting: it waits for the
    # store instead of failing on its lock
    args = ["intact", "run", rel.as_posix(), "--no-progress", "--wait-for-store", "300"]
    if store:
        args += ["--store", store]
    base = submission_id(loaded.spec.name, matrix_hash(loaded), where)
    return Submission(base, shlex.join(args), loaded.spec.name, where, cwd)


def submit(client: Any, job: Submission, extra_env: dict[str, str]) -> Submitted:
    """Submit the job unless one of its id is pending, running or has succeeded; the next
    attempt id after a failed or stopped one."""
    attempt, sid = 1, job.base_id
    while (status := _status(client, sid)) is not None:
        if status in ACTIVE or status == "SUCCEEDED":
            return Submitted(sid, status, new=False)
        attempt += 1
        sid = f"{job.base_id}-{attempt}"
    with tempfile.TemporaryDirectory(prefix="intact-submit-") as tmp:
        client.submit_job(
            entrypoint=job.entrypoint,
            submission_id=sid,
            runtime_env={
                "working_dir": str(_package(job.cwd, Path(tmp), sid)),
                "env_vars": {**ENV_VARS, **extra_env},
            },
            metadata={"intact.matrix": job.matrix, "intact.store": job.store},
        )  # uploads the package before it returns
    return Submitted(sid, "PENDING", new=True)


# Right after a cluster starts, its head may refuse a job with a 500 "No available agent to
# submit job, please try again later" until the job agent has registered: `submit` is
# asked again (it first looks the id up, so an attempt that did land is never duplicated).
AGENT_WAIT_S = 60.0


def _submit_when_an_agent_is_up(
    client: Any, job: Submission, extra_env: dict[str, str], wait_s: float = AGENT_WAIT_S
) -> Submitted:
    deadline = time.monotonic() + wait_s
    pause = 0.5
    while True:
        try:
            return submit(client, job, extra_env)
        except RuntimeError as exc:
            if "No available agent" not in str(exc) or time.monotonic() + pause > deadline:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 5.0)


def _package(cwd: Path, tmp: Path, sid: str) -> Path:
    """A copy of the working directory (without `EXCLUDES`) marked with the submission id.

    Ray names an uploaded working directory by its content and drops the package when the
    last job using it ends; a retry with the same content right after a stopped attempt
    would find the name, skip the upload and then lose the package under it (its tasks
    fail to set up their runtime environment). The marker makes each attempt's package its
    own."""
    dest = tmp / "job"
    patterns = [e.removeprefix("**/") for e in EXCLUDES]
    shutil.copytree(cwd, dest, ignore=shutil.ignore_patterns(*patterns), symlinks=True)
    (dest / ".intact-submission").write_text(sid + "\n", encoding="utf-8")
    return dest


def register(app: typer.Typer, console: Console) -> None:
    @app.command("submit")
    def submit_command(
        matrix: Annotated[Path, typer.Argument(help="The matrix YAML file.")],
        address: Annotated[
            str, typer.Option(help="The cluster's Jobs API, e.g. http://HEAD:8265.")
        ] = "http://127.0.0.1:8265",
        store: Annotated[
            str | None, typer.Option(help="Store directory or s3:// URI (default: the matrix's).")
        ] = None,
        env: Annotated[
            list[str] | None, typer.Option(help="KEY=VALUE for the job's environment (repeat).")
        ] = None,
    ) -> None:
        """Run a matrix on a Ray cluster through its Jobs API, once: a second submit of the
        same matrix and store reports the job already there."""
        extra: dict[str, str] = {}
        for item in env or []:
            key, sep, value = item.partition("=")
            if not sep or not key:
                raise typer.BadParameter(f"--env {item!r}: expected KEY=VALUE")
            extra[key] = value
        job = prepare(matrix, store, Path.cwd())
        from ray.job_submission import JobSubmissionClient

        try:
            client = JobSubmissionClient(address)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise typer.BadParameter(
                f"--address {address}: no Ray Jobs API there ({exc})"
            ) from None
        got = _submit_when_an_agent_is_up(client, job, extra)
        verb = "submitted" if got.new else f"already submitted ({got.status.lower()})"
        console.print(f"{verb}: {got.submission_id}", highlight=False)
        console.print(
            f"follow: ray job logs {got.submission_id} --address {address} --follow; "
            f"progress: intact status {matrix}",
            highlight=False,
        )
