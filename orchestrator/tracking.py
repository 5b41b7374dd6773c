"""MLflow tracking, written by the Ray driver only.

Workers never talk to MLflow: they return their results (loss rows, checkpoint hashes,
evaluation summaries) to the driver, which hands them to one `Tracker`. This keeps the
tracking store's credentials and its single writer in one process, and lets a sqlite file
serve as the default store: `sqlite:///<store_root>/mlflow.db`, next to the artifacts it
describes (or any tracking URI the user gives).

What is tracked:
    one run per training cell      params (flattened config), loss metrics batched by step,
                                   checkpoint hashes as tags, status RUNNING -> FINISHED/FAILED
    one child run per evaluation   nested under its cell's run (tag `mlflow.parentRunId`),
                                   params (planner, protocol, seed, episodes, checkpoint sha),
                                   summary metrics, status FINISHED

On the default sqlite store a new evaluation's child run is not three client calls (its
creation, one batch, its end: about 25 ms of the driver's CPU through MLflow's ORM) but rows
queued and inserted with the others of the last `FLUSH_S` in one transaction through
MLflow's own table models (`_Batch`). If that insert fails (a schema this code does not
know), those runs and every later one go through the client instead. What is queued is
written when the tracker flushes (`flush_due` on the driver's tick, `flush`, `close`): a
driver killed with SIGKILL loses at most that second of evaluation runs from MLflow, never
from the store.

Re-running a matrix must not duplicate anything, so runs are found-or-created by the tag
`intact.job_id` within the experiment, params already on a run are not sent again, and the
highest metric step logged on a run is kept in its tag `intact.metrics_step`, written in the
same batch as the metrics it covers, so rows at or below it are skipped on a re-run.

Tracking is a side channel: a tracking failure never fails or duplicates a job. Every public
method catches exceptions, reports the first one through `log` (one line) and from then on
the tracker is disabled, so an unreachable server costs one warning, not a retry storm.

The tracker is lazy: importing this module, constructing a `Tracker` or calling it with
nothing to log neither imports mlflow nor creates the database (both take seconds), so a
re-run with nothing to do does not pay for MLflow.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import numbers
import os
import re
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from orchestrator.store.objstore import local_path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

JOB_TAG = "intact.job_id"
KIND_TAG = "intact.kind"
TRAIN_TAG = "intact.train_job_id"
STEP_TAG = "intact.metrics_step"
PARENT_TAG = "mlflow.parentRunId"
RUN_NAME_TAG = "mlflow.runName"

# MLflow's limits on one log_batch request and on values (mlflow.utils.validation).
MAX_METRICS_PER_BATCH = 1000
MAX_PARAMS_PER_BATCH = 100
MAX_ENTITIES_PER_BATCH = 1000
MAX_PARAM_VALUE = 6000
MAX_TAG_VALUE = 8000
MAX_KEY = 250
INDEX_PAGE = 5000  # runs per page of the experiment's index (MLflow allows up to 50,000)
FLUSH_S = 1.0  # the longest a queued evaluation run waits for its insert
BATCH_RUNS = 500  # queued evaluation runs that are inserted at once, whatever their age

# Row fields that index a metric row rather than measure something.
INDEX_FIELDS = frozenset({"step", "epoch", "total_steps"})

_FLOAT_MAX = 1.7976931348623157e308  # MLflow stores +-inf as the largest float

_BAD_KEY = re.compile(r"[^\w.\- /]")

_F = TypeVar("_F", bound=Callable[..., Any])


def flatten(params: dict[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested dicts flattened with dots, values str()-ed and cut to MLflow's 6000 chars."""
    out: dict[str, str] = {}
    for k, v in params.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[_key(key)] = str(v)[:MAX_PARAM_VALUE]
    return out


def _key(key: str) -> str:
    """A key MLflow accepts: characters it refuses become `_`, no leading dot, 250 chars."""
    key = _BAD_KEY.sub("_", str(key)).strip().strip("/") or "_"
    key = re.sub(r"/+", "/", key)
    if key.startswith("."):
        key = "_" + key
    return key[:MAX_KEY]


def _number(v: Any) -> float | None:
    """A metric value (bools and numpy scalars included), or None for a non-number."""
    return float(v) if isinstance(v, numbers.Real) else None


def _chunks(items: list[Any], size: int) -> Iterator[list[Any]]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def _guarded(method: _F) -> _F:
    """Run a public method unless disabled; the first exception disables the tracker."""

    @functools.wraps(method)
    def wrapper(self: Tracker, *args: Any, **kwargs: Any) -> Any:
        if self._disabled:
            return None
        with self._lock:
            if self._disabled:
                return None
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:  # noqa: BLE001 - tracking must never fail a job
                self._disabled = True
                first = (str(exc).splitlines() or [""])[0][:300]
                msg = (
                    f"MLflow tracking disabled: {method.__name__} failed on {self.uri or '?'}: "
                    f"{type(exc).__name__}: {first}"
                )
                with contextlib.suppress(Exception):  # a broken log callback changes nothing
                    self._log(msg)
                return None

    return wrapper  # type: ignore[return-value]


class Tracker:
    """The driver's one writer to MLflow; see the module docstring for the guarantees.

    `store_root` is the run store's root (the default sqlite database goes inside it),
    `experiment` the MLflow experiment (the matrix name), `uri` a tracking URI that replaces
    the default, `log` receives the single warning of a failure (default: this module's
    logger), and `enabled=False` makes every method a no-op (`--no-mlflow`).
    Methods are serialised by a lock, so driver threads may share one tracker.
    """

    def __init__(
        self,
        store_root: str | os.PathLike[str],
        experiment: str,
        uri: str | None = None,
        log: Callable[[str], None] | None = None,
        enabled: bool = True,
    ) -> None:
        self.experiment = experiment
        self._uri = uri if uri else _default_uri(str(store_root))
        self._artifacts = None if uri else _default_artifacts(str(store_root))
        self._log = log or logging.getLogger(__name__).warning
        self._disabled = not enabled
        self._lock = threading.RLock()
        self._client: Any = None
        self._experiment_id: str | None = None
        self._runs: dict[str, str] = {}  # job id -> run id
        self._steps: dict[str, int] = {}  # run id -> highest metric step logged
        self._params: dict[str, set[str]] = {}  # run id -> param keys present
        self._open: set[str] = set()  # job ids this tracker set RUNNING and did not finish
        self._finished: set[str] = set()  # run ids known to be FINISHED
        self._metric_keys: dict[str, set[str]] = {}  # run id -> metric keys present
        self._batch: _Batch | None = None  # queued evaluation runs (sqlite stores)
        self._artifact_root = ""  # the experiment's artifact location

    @property
    def uri(self) -> str:
        """The tracking URI (empty when the store root is remote and no URI was given)."""
        return self._uri

    @property
    def enabled(self) -> bool:
        """False once disabled by `enabled=False` or by a tracking failure."""
        return not self._disabled

    # -- public API ---------------------------------------------------------------------------
    @_guarded
    def start_train(
        self, job_id: str, name: str, params: dict[str, Any], tags: dict[str, str] | None = None
    ) -> None:
        """Find or create the training cell's run, mark it RUNNING, tag it with the code it
        runs and log its params once."""
        run_id = self._run(job_id, name=name, kind="train")
        client = self._connect()
        client.update_run(run_id, status="RUNNING")
        for key, value in (tags or {}).items():  # set on a found run too: a rerun's code
            client.set_tag(run_id, key, value[:MAX_TAG_VALUE])
        self._open.add(job_id)
        self._log_params(run_id, flatten(params))

    @_guarded
    def log_metrics(self, job_id: str, rows: list[dict[str, Any]]) -> None:
        """Log loss rows such as {"step": 20, "epoch": 1, "loss": 0.3, "lr": 1e-3}.

        Every numeric field other than step/epoch/total_steps becomes a metric at the row's
        step. Rows without an integer step, or at or below the highest step already logged
        on the run, are skipped; each batch carries the new highest step as a tag, so a
        batch and its dedup mark land together.
        """
        todo = sorted(
            (r for r in rows if isinstance(r.get("step"), int) and not isinstance(r["step"], bool)),
            key=lambda r: r["step"],
        )
        if not todo:
            return
        run_id = self._run(job_id, kind="train")
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        limit = min(MAX_METRICS_PER_BATCH, MAX_ENTITIES_PER_BATCH - 1)  # a slot for the tag
        done = last = self._steps.get(run_id, -1)  # done: highest step of whole rows queued
        batch: list[Any] = []
        for row in todo:
            step = int(row["step"])
            if step <= last:
                continue
            metrics = [
                Metric(_key(k), value, now, step)
                for k, v in row.items()
                if k not in INDEX_FIELDS and (value := _number(v)) is not None
            ]
            if batch and len(batch) + len(metrics) > limit:
                self._send_metrics(run_id, batch, done)
                batch = []
            while len(metrics) > limit:  # a row wider than a batch: its mark waits for its end
                self._send_metrics(run_id, metrics[:limit], done)
                metrics = metrics[limit:]
            batch += metrics
            done = last = step
        if done > self._steps.get(run_id, -1):
            self._send_metrics(run_id, batch, done)

    @_guarded
    def log_checkpoint(self, job_id: str, epoch: int, sha256: str, path: str) -> None:
        """Tags `checkpoint.epoch_N.sha256` and `.path` on the cell's run.

        Tags, not params: a training restart may rewrite a checkpoint, and params are
        immutable in MLflow.
        """
        from mlflow.entities import RunTag

        run_id = self._run(job_id, kind="train")
        base = f"checkpoint.epoch_{int(epoch)}"
        tags = [
            RunTag(f"{base}.sha256", str(sha256)),
            RunTag(f"{base}.path", str(path)[:MAX_TAG_VALUE]),
        ]
        self._connect().log_batch(run_id, tags=tags)

    @_guarded
    def finish_train(self, job_id: str, status: str) -> None:
        """End the cell's run with "FINISHED", "FAILED" or "KILLED" (no run: nothing)."""
        run_id = self._run(job_id, kind="train", create=False)
        if run_id is not None:
            self._connect().set_terminated(run_id, status)
        self._open.discard(job_id)

    @_guarded
    def log_eval(
        self,
        train_job_id: str,
        eval_job_id: str,
        name: str,
        params: dict[str, Any],
        summary: dict[str, Any],
        kind: str = "evaluate",
    ) -> None:
        """One FINISHED child run under the training cell's run, found-or-created by id (an
        evaluation, or a job of a registered checkpoint kind: `kind` tags it).

        The parent is created (and ended FINISHED) if absent, e.g. when only evaluations
        were left to run. A child already FINISHED is left alone; otherwise only the params
        and the summary metrics it lacks are logged, so a re-run adds no duplicate points.
        Numeric summary values become metrics (at step 0); others are ignored.
        """
        client = self._connect()
        parent = self._run(train_job_id, kind="train", create=False)
        if parent is None:
            parent = self._run(train_job_id, kind="train")
            client.set_terminated(parent, "FINISHED")
        tags = {PARENT_TAG: parent, TRAIN_TAG: train_job_id}
        if eval_job_id not in self._runs and self._batch is not None:
            run_id = self._batch.add(eval_job_id, name, kind, tags, params, summary)
            self._runs[eval_job_id] = run_id
            self._finished.add(run_id)  # a FINISHED run is never written to again
            if self._batch.due():
                self._flush()
            return
        self._log_child(eval_job_id, name, kind, tags, params, summary)

    @_guarded
    def has_run(self, job_id: str) -> bool:
        """Whether the experiment holds a run of `job_id` (None once disabled)."""
        self._connect()
        return job_id in self._runs

    @_guarded
    def flush_due(self) -> None:
        """Insert the queued evaluation runs if the oldest has waited FLUSH_S (the driver
        calls this on its tick)."""
        if self._batch is not None and self._batch.due():
            self._flush()

    @_guarded
    def flush(self) -> None:
        """Insert every queued evaluation run now."""
        self._flush()

    def _log_child(
        self, eval_job_id: str, name: str, kind: str, tags: dict[str, str],
        params: dict[str, Any], summary: dict[str, Any],
    ) -> None:  # fmt: skip
        """An evaluation's child run through the client: found-or-created, its missing
        params and metrics, its end."""
        client = self._connect()
        child = self._run(eval_job_id, name=name, kind=kind, tags=tags)
        if child in self._finished:
            return
        from mlflow.entities import Metric, Param

        flat = flatten(params)
        have_params = self._params.setdefault(child, set())
        new_params = [Param(k, v) for k, v in sorted(flat.items()) if k not in have_params]
        now = int(time.time() * 1000)
        have = self._metric_keys.setdefault(child, set())
        metrics = []
        for k, v in summary.items():
            value = _number(v)
            if value is not None and _key(k) not in have:
                metrics.append(Metric(_key(k), value, now, 0))
        fits = len(new_params) + len(metrics) <= MAX_ENTITIES_PER_BATCH
        if fits and len(new_params) <= MAX_PARAMS_PER_BATCH:
            # a job's params and metrics in one request: with the run's creation and its
            # end, three calls per evaluation
            if new_params or metrics:
                client.log_batch(child, metrics=metrics, params=new_params)
            have_params.update(p.key for p in new_params)
        else:
            self._log_params(child, flat)
            for part in _chunks(metrics, MAX_METRICS_PER_BATCH):
                client.log_batch(child, metrics=part)
        have.update(m.key for m in metrics)
        client.set_terminated(child, "FINISHED")
        self._finished.add(child)

    @_guarded
    def close(self) -> None:
        """End runs this tracker started and never finished as KILLED; forget the client.

        A later call reconnects lazily. Nothing is done when nothing was ever logged.
        """
        self._flush()
        if self._client is not None:
            for job_id in sorted(self._open):
                run_id = self._runs.get(job_id)
                if run_id is not None:
                    self._client.set_terminated(run_id, "KILLED")
        self._open.clear()
        self._client = None
        self._experiment_id = None
        self._runs.clear()
        self._steps.clear()
        self._params.clear()
        self._finished.clear()
        self._metric_keys.clear()
        self._batch = None

    # -- internals ----------------------------------------------------------------------------
    def _connect(self) -> Any:
        """The MlflowClient, created on first use with the experiment (the slow part)."""
        if self._client is not None:
            return self._client
        if not self._uri:
            raise ValueError("no default tracking URI for a remote store root; pass uri")
        # An unreachable server should cost one short failure, not minutes of backoff.
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "1")
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "30")
        if self._uri.startswith("sqlite:///"):
            db = Path(self._uri[len("sqlite:///") :])
            db.parent.mkdir(parents=True, exist_ok=True)
            if self._artifacts and not db.exists():
                # A new database gets its Default experiment from the store that creates it:
                # create it here, so that experiment's artifacts go under the store too, not
                # under whatever directory `intact run` was started from (./mlruns).
                from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

                SqlAlchemyStore(self._uri, self._artifacts)
        from mlflow.tracking import MlflowClient

        client = MlflowClient(tracking_uri=self._uri)
        exp = client.get_experiment_by_name(self.experiment)
        if exp is None:
            client.create_experiment(self.experiment, artifact_location=self._artifacts)
            exp = client.get_experiment_by_name(self.experiment)
        self._experiment_id = exp.experiment_id
        self._artifact_root = str(exp.artifact_location or "")
        self._client = client
        self._index(client)
        if self._uri.startswith("sqlite:///"):
            self._batch = _Batch(self._uri)
        return client

    def _flush(self) -> None:
        """The queued evaluation runs in one transaction; through the client, one by one,
        if the insert fails (and from then on)."""
        batch = self._batch
        if batch is None or not batch.runs:
            return
        queued = batch.take()
        try:
            batch.insert(queued, str(self._experiment_id), self._artifact_root)
        except Exception as exc:  # noqa: BLE001 - the client path still works
            self._batch = None
            first = (str(exc).splitlines() or [""])[0][:300]
            with contextlib.suppress(Exception):
                self._log(
                    f"MLflow: batched evaluation runs refused ({type(exc).__name__}: {first}); "
                    "logging them one by one"
                )
            for q in queued:
                self._runs.pop(q.job_id, None)
                self._finished.discard(q.run_id)
                self._log_child(q.job_id, q.name, q.kind, q.tags, q.params, q.summary)

    def _index(self, client: Any) -> None:
        """Every run of the experiment by its job id, read once per connection (paged):
        the driver is the only writer while it holds the store, so a job id that is not
        here has no run, and finding or creating a job's run costs no search of its own
        (a search per evaluation was most of the driver's cost per job)."""
        from mlflow.entities import ViewType

        token = None
        while True:
            page = client.search_runs(
                [self._experiment_id],
                run_view_type=ViewType.ACTIVE_ONLY,
                max_results=INDEX_PAGE,
                order_by=["attributes.start_time ASC"],
                page_token=token,
            )
            for run in page:
                job_id = run.data.tags.get(JOB_TAG)
                if job_id is None or job_id in self._runs:
                    continue  # not ours, or a later duplicate: the oldest run is the job's
                self._remember(job_id, run)
            token = page.token
            if not token:
                return

    def _remember(self, job_id: str, run: Any) -> None:
        run_id = run.info.run_id
        self._runs[job_id] = run_id
        self._params[run_id] = set(run.data.params)
        self._metric_keys[run_id] = set(run.data.metrics)
        step = run.data.tags.get(STEP_TAG)
        self._steps[run_id] = int(step) if step is not None else -1
        if run.info.status == "FINISHED":
            self._finished.add(run_id)

    def _run(
        self,
        job_id: str,
        *,
        name: str | None = None,
        kind: str,
        tags: dict[str, str] | None = None,
        create: bool = True,
    ) -> Any:
        """The run id of `job_id`: from the experiment's index (`_index`), else created (or
        None)."""
        client = self._connect()
        if job_id in self._runs:
            return self._runs[job_id]
        if not create:
            return None
        all_tags = {JOB_TAG: job_id, KIND_TAG: kind, **(tags or {})}
        run = client.create_run(self._experiment_id, tags=all_tags, run_name=name or job_id)
        self._runs[job_id] = run.info.run_id
        self._params[run.info.run_id] = set()
        self._metric_keys[run.info.run_id] = set()
        self._steps[run.info.run_id] = -1
        return run.info.run_id

    def _send_metrics(self, run_id: str, metrics: list[Any], step: int) -> None:
        """One batch: the metrics and the dedup mark (the highest step they complete)."""
        from mlflow.entities import RunTag

        self._connect().log_batch(run_id, metrics=metrics, tags=[RunTag(STEP_TAG, str(step))])
        self._steps[run_id] = step

    def _log_params(self, run_id: str, params: dict[str, str]) -> None:
        """Params not yet on the run, at most 100 per batch (params are immutable)."""
        from mlflow.entities import Param

        have = self._params.setdefault(run_id, set())
        new = [Param(k, v) for k, v in sorted(params.items()) if k not in have]
        for part in _chunks(new, MAX_PARAMS_PER_BATCH):
            self._connect().log_batch(run_id, params=part)
            have.update(p.key for p in part)


def _default_uri(store_root: str) -> str:
    """The tracking database beside a local store; none for a store on object storage
    (it has no disk to keep a database on)."""
    root = local_path(store_root)
    return f"sqlite:///{root / 'mlflow.db'}" if root is not None else ""


def _default_artifacts(store_root: str) -> str | None:
    root = local_path(store_root)
    return (root / "mlflow-artifacts").as_uri() if root is not None else None


@dataclass
class _Queued:
    """One evaluation run as queued: what `_Batch.insert` writes, and what the client path
    needs to write it instead."""

    run_id: str
    job_id: str
    name: str
    kind: str
    tags: dict[str, str]
    params: dict[str, Any]
    summary: dict[str, Any]
    time_ms: int


class _Batch:
    """Evaluation child runs queued for one transaction of bulk inserts into a sqlite
    tracking store, through MLflow's own table models: the runs, their tags (the job's and
    the run name, as `MlflowClient.create_run` writes them), params, metrics and latest
    metrics, each run FINISHED. Keys and values are cut to MLflow's limits as the client
    path cuts them (`flatten`, `_key`), and a NaN or an infinity stored as MLflow stores it."""

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.runs: list[_Queued] = []
        self.since = 0.0  # when the oldest queued run was queued
        self._engine: Any = None  # the SQLAlchemy engine of the inserts, made on first use

    def add(
        self, job_id: str, name: str, kind: str, tags: dict[str, str],
        params: dict[str, Any], summary: dict[str, Any],
    ) -> str:  # fmt: skip
        """Queues one run; its new run id."""
        import uuid

        if not self.runs:
            self.since = time.monotonic()
        run_id = uuid.uuid4().hex
        all_tags = {JOB_TAG: job_id, KIND_TAG: kind, **tags, RUN_NAME_TAG: name}
        now = int(time.time() * 1000)
        self.runs.append(_Queued(run_id, job_id, name, kind, all_tags, params, summary, now))
        return run_id

    def due(self) -> bool:
        """Whether the queue is BATCH_RUNS long or its oldest run has waited FLUSH_S."""
        return bool(self.runs) and (
            len(self.runs) >= BATCH_RUNS or time.monotonic() - self.since >= FLUSH_S
        )

    def take(self) -> list[_Queued]:
        runs, self.runs = self.runs, []
        return runs

    def insert(self, queued: list[_Queued], experiment_id: str, artifact_root: str) -> None:
        """The queued runs in one transaction (all of them, or none)."""
        from mlflow.store.tracking.dbmodels.models import (
            SqlLatestMetric,
            SqlMetric,
            SqlParam,
            SqlRun,
            SqlTag,
        )
        from mlflow.utils.uri import append_to_uri_path

        runs: list[dict[str, Any]] = []
        tags: list[dict[str, Any]] = []
        params: list[dict[str, Any]] = []
        metrics: list[dict[str, Any]] = []
        for q in queued:
            runs.append(
                {
                    "run_uuid": q.run_id,
                    "name": q.name,
                    "source_type": "UNKNOWN",
                    "source_name": "",
                    "entry_point_name": "",
                    "user_id": "unknown",
                    "status": "FINISHED",
                    "start_time": q.time_ms,
                    "end_time": q.time_ms,
                    "deleted_time": None,
                    "source_version": "",
                    "lifecycle_stage": "active",
                    "artifact_uri": append_to_uri_path(artifact_root, q.run_id, "artifacts"),
                    "experiment_id": int(experiment_id),
                }
            )
            for k, v in q.tags.items():
                tags.append({"key": k, "value": str(v)[:MAX_TAG_VALUE], "run_uuid": q.run_id})
            for k, v in sorted(flatten(q.params).items()):
                params.append({"key": k, "value": v, "run_uuid": q.run_id})
            seen: set[str] = set()
            for k, v in q.summary.items():
                value, key = _number(v), _key(k)
                if value is None or key in seen:
                    continue
                seen.add(key)
                nan = math.isnan(value)
                value = 0.0 if nan else max(-_FLOAT_MAX, min(_FLOAT_MAX, value))
                metrics.append(
                    {"key": key, "value": value, "timestamp": q.time_ms, "step": 0,
                     "is_nan": nan, "run_uuid": q.run_id}
                )  # fmt: skip
        with self.engine().begin() as conn:
            conn.execute(SqlRun.__table__.insert(), runs)
            for model, rows in (
                (SqlTag, tags), (SqlParam, params), (SqlMetric, metrics), (SqlLatestMetric, metrics)
            ):  # fmt: skip
                if rows:
                    conn.execute(model.__table__.insert(), rows)

    def engine(self) -> Any:
        if self._engine is None:
            from sqlalchemy import create_engine
            from sqlalchemy.pool import NullPool

            self._engine = create_engine(self.uri, poolclass=NullPool)
        return self._engine
