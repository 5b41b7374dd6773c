"""The executors' contract and what every executor shares.

An executor runs a matrix's job graph against a store. The `Executor` protocol says what
any executor (serial, Ray, one a test registers) must keep, so that the choice of executor
changes how fast a matrix runs, never what it computes; the helpers below are the parts of
that contract both built-in executors need (what a job is given, what is done, what a run
records about a job), kept in one place so the two cannot drift apart.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from intact.builtin_kinds import EVALUATE
from intact.contract import CHECKPOINTS_DIR
from orchestrator.executors import remote
from orchestrator.matrix.graph import EvalSlot, Job, JobGraph, KindSlot, dataset_inputs
from orchestrator.matrix.resolve import ResolvedMatrix
from orchestrator.matrix.spec import LoadedMatrix, MatrixSpec
from orchestrator.monitor import RunProgress
from orchestrator.store import Store
from orchestrator.store.lookup import Checkpoint, CheckpointLookup
from orchestrator.store.objstore import Published
from orchestrator.tracking import Tracker

Log = Callable[[str], None]
# (slot, job, summary) of an evaluation that landed -> the training jobs to stop (a pruner)
Watcher = Callable[[Any, Any, dict], list[str]]


@dataclass
class Schedule:
    """How near a run came to the fastest any scheduler could have run the same jobs.

    Each job reports its own seconds (measured where it ran, so time spent queued is not
    counted) and holds its `cpus` for them. No schedule on `cores` ends before the jobs'
    core-seconds over the cores, nor before the longest chain of jobs that wait on each
    other (a dataset, a cell trained on it, a job of that cell's last checkpoint): the
    larger of the two is the lower bound the makespan is held against. A job whose own
    time was lost (an evaluation landed without Ray's answer) is counted in `untimed`."""

    cores: float = 0.0
    makespan_s: float = 0.0
    chain_s: float = 0.0  # set by `close`
    work: Counter = field(default_factory=Counter)  # kind -> core-seconds of the jobs run
    seconds: dict[str, float] = field(default_factory=dict)  # job id -> its own seconds
    tail: dict[str, float] = field(default_factory=dict)  # cell -> its longest last job
    untimed: int = 0

    def add(
        self, kind: str, job_id: str, seconds: float, cpus: float, follows: str | None = None
    ) -> None:
        """A job that ran for `seconds` holding `cpus`; `follows`: the cell whose last
        checkpoint it waited for."""
        self.seconds[job_id] = seconds
        self.work[kind] += seconds * cpus
        if follows is not None:
            self.tail[follows] = max(self.tail.get(follows, 0.0), seconds)

    def close(self, graph: JobGraph, makespan_s: float) -> None:
        """The pass's wall time (added up over a run's passes) and the longest chain of
        jobs run that waited on each other (a part the store held already counts 0 s)."""
        self.makespan_s += makespan_s
        longest = max(self.seconds.values(), default=0.0)
        for tr in graph.trains:
            ds = max((self.seconds.get(i, 0.0) for i in dataset_inputs(tr).values()), default=0.0)
            longest = max(longest, ds + self.seconds.get(tr.id, 0.0) + self.tail.get(tr.id, 0.0))
        self.chain_s = longest

    def then(self, later: Schedule) -> Schedule:
        """This run followed by `later` on the same cores (the rungs of a `decide:` run): wall
        times, work and chains add up (a rung starts when the one before it has ended)."""
        return Schedule(
            cores=max(self.cores, later.cores),
            makespan_s=self.makespan_s + later.makespan_s,
            chain_s=self.chain_s + later.chain_s,
            work=self.work + later.work,
            seconds={**self.seconds, **later.seconds},
            untimed=self.untimed + later.untimed,
        )

    @property
    def spread_s(self) -> float:
        return sum(self.work.values()) / self.cores if self.cores else 0.0

    @property
    def bound_s(self) -> float:
        return max(self.spread_s, self.chain_s)

    def summary(self) -> str:
        """One line for the end of a run: the makespan against its lower bound."""
        bound = self.bound_s
        ratio = f" = {self.makespan_s / bound:.3f}x" if bound > 0 else ""
        untimed = f"; {self.untimed} job(s) untimed" if self.untimed else ""
        return (
            f"makespan {self.makespan_s:.1f} s against a lower bound of {bound:.1f} s{ratio} "
            f"(jobs' {sum(self.work.values()):,.1f} core-s over {self.cores:g} CPUs: "
            f"{self.spread_s:.1f} s; longest chain {self.chain_s:.1f} s{untimed})"
        )


@dataclass
class RunReport:
    """What one run did: jobs run and skipped per kind, the ids that failed, and how its
    jobs were laid on the cores (`schedule`, when the executor measured it)."""

    ran: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)
    failed: list[str] = field(default_factory=list)
    blocked: int = 0  # evaluations whose checkpoint could not be produced
    stopped: list[str] = field(default_factory=list)  # training jobs a watcher stopped
    schedule: Schedule | None = None


class NodeLost(RuntimeError):
    """The machinery under a running matrix went away for good (every Ray node of the
    cluster, after the executor's own restarts): no job is at fault, what finished is in
    the store, and the same command resumes."""


@runtime_checkable
class Executor(Protocol):
    """What runs a matrix's job graph against a store. Every executor keeps one contract:

    - the store decides what is done, never the executor's memory: `run` reads what the
      store holds and runs only what is missing, so re-running after a crash, a Ctrl-C or
      a failure executes only what did not land;
    - each job's outputs are committed atomically (the store's temporary-then-rename), so
      a job is either wholly in the store or absent;
    - an application error fails that job only: it is recorded with
      `store.record_failure` (and cleared by `store.clear_failure` once the job succeeds),
      counted in `RunReport.failed`, and the rest of the matrix goes on;
    - the same job id writes the same bytes on every executor: a job gets only what its id
      hashes (the helpers of this module build its arguments), never the executor's own
      state, thread count or process;
    - the run holds the store's lock (`store.lock(wait_s=options.lock_wait_s)`): one driver per
      store.

    `can_watch` says whether the executor hears of evaluations while training still runs
    and can stop training jobs a `watcher` names (a search's pruner); one that cannot
    refuses a watcher, and its caller runs without one."""

    name: str
    can_watch: bool

    def run(
        self, loaded: LoadedMatrix, store: Store, code: str, options: RunOptions | None = None
    ) -> RunReport: ...


@dataclass(frozen=True)
class RunOptions:
    """What a caller hands an executor beside the matrix, the store and the code: where it
    reports (log, progress, MLflow), how long it waits for another run's lock, and who
    hears of landed evaluations (a search's pruner). None of it changes what a job
    computes."""

    log: Log | None = None
    progress: RunProgress | None = None
    tracker: Tracker | None = None
    lock_wait_s: float = 0.0
    watcher: Watcher | None = None


DatasetDirs = dict[str, Path | Published | None]  # dataset job id -> what its readers get


def train_done(
    graph: JobGraph,
    train: Job,
    store: Store,
    checkpoint: Callable[[str, int], Checkpoint | None] | None = None,
) -> bool:
    """Done when the store holds every epoch checkpoint an evaluation of it needs."""
    find = checkpoint or store.checkpoint
    needed = graph.epochs_of(train.id)
    return bool(needed) and all(find(train.id, e) for e in needed)


def dataset_kwargs(ds: Job) -> dict[str, Any]:
    """`intact.builtin_kinds.DatasetKind.run` arguments: the job's config (the resolved
    values its id hashes: workers look up nothing) and its rendering processes."""
    return {"config": ds.config, "workers": max(1, int(ds.resources.cpus))}


def train_kwargs(train: Job, ds_dir: DatasetDirs, store: Store) -> dict[str, Any]:
    """`intact.builtin_kinds.TrainKind.run` arguments: the job's config (the resolved
    model, schedule and objective its id hashes) and its inputs; `ds_dir` maps dataset job
    ids to their directories (on a remote store: their references, and `out_dir` is a
    `Destination`; `orchestrator.executors.remote.train_job` makes them local). The torch thread
    count comes from the config (its id), never from the process or executor it runs in:
    it changes the bytes."""
    return {
        "config": train.config,
        "out_dir": store.out_dir(CHECKPOINTS_DIR, train.id),
        "dataset_dirs": {t: _input(ds_dir[i]) for t, i in dataset_inputs(train).items()},
    }


def _input(value: Path | Published | None) -> str | Published:
    if value is None:
        raise ValueError("a dataset that is not in the store")
    return remote.job_arg(value)


def eval_dataset_dir(
    slot: EvalSlot | KindSlot, train: Job, ds_dir: DatasetDirs
) -> Path | Published:
    """The dataset an evaluation slot draws its pairs from: its task's."""
    found = ds_dir[dataset_inputs(train)[slot.axes["task"]]]
    if found is None:
        raise ValueError(f"{slot.train_id}: its dataset is not in the store")
    return found


def kind_inputs(kind: Any, slot: KindSlot, train: Job, ds_dir: DatasetDirs) -> dict[str, Any]:
    """A checkpoint kind's dataset arguments: its task's dataset and, for a `cross_task`
    kind, every dataset of the cell by task (`peer_dirs`). The checkpoint's id covers them:
    its training job's id hashes its datasets' ids."""
    args: dict[str, Any] = {"dataset_dir": remote.job_arg(eval_dataset_dir(slot, train, ds_dir))}
    if kind.cross_task:
        args["peer_dirs"] = {t: _input(ds_dir[i]) for t, i in dataset_inputs(train).items()}
    return args


def follows(graph: JobGraph, slot: EvalSlot | KindSlot) -> str | None:
    """The cell whose last checkpoint a job waited for (`Schedule.add`), or None for a job
    of an earlier epoch."""
    return slot.train_id if slot.epoch == max(graph.epochs_of(slot.train_id)) else None


def ready_evaluation(
    slot: EvalSlot, store: Store, code: str, done: set[str], report: RunReport,
    skipped: list[tuple[EvalSlot, Job]] | None = None,
) -> tuple[Job, Path | Published] | None:  # fmt: skip
    """The evaluation job of a slot and its checkpoint, if it is still to run; counts the
    slot as blocked (no checkpoint) or skipped (its records are in the store, and the job
    is added to `skipped`) otherwise."""
    ck = store.checkpoint(slot.train_id, slot.epoch)
    if ck is None:
        report.blocked += 1
        return None
    job = slot.job(ck[1], code)
    if job.id in done:
        report.skipped["evaluate"] += 1
        if skipped is not None:
            skipped.append((slot, job))
        return None
    return job, ck[0]


def backfill_tracking(
    trk: Tracker, store: Store, skipped: list[tuple[EvalSlot, Job]], say: Log
) -> int:
    """Logs to MLflow, from their records, the evaluations the store holds that MLflow
    lacks (a driver killed before its queued runs were written, or a run without
    tracking); how many. Only a run with work to do gets here, so the tracker's connection
    is one it makes anyway."""
    if not skipped or not trk.enabled:
        return 0
    missing = [(slot, job) for slot, job in skipped if trk.has_run(job.id) is False]
    if not missing:
        return 0
    rows: dict[str, list[dict[str, Any]]] = {}
    for row in store.read_records({job.id for _, job in missing}).to_pylist():
        rows.setdefault(row["job_id"], []).append(row)
    for slot, job in missing:
        summary = EVALUATE.summarize(rows.get(job.id, []))
        trk.log_eval(slot.train_id, job.id, eval_name(slot), eval_params(slot, job), summary)
    trk.flush()
    say(
        f"MLflow lacked {len(missing)} evaluation run(s) the store holds: logged from their records"
    )
    return len(missing)


def ready_slot(
    slot: KindSlot, store: Store, code: str, done: dict[str, set[str]], report: RunReport
) -> tuple[Job, Path | Published] | None:
    """The job of a registered kind's slot and its checkpoint, if it is still to run (as
    `ready_evaluation`; `done` holds each kind's completed ids, read once)."""
    ck = store.checkpoint(slot.train_id, slot.epoch)
    if ck is None:
        report.blocked += 1
        return None
    job = slot.job(ck[1], code)
    if slot.kind not in done:
        done[slot.kind] = store.done_rows(slot.kind)
    if job.id in done[slot.kind]:
        report.skipped[slot.kind] += 1
        return None
    return job, ck[0]


def slot_name(slot: KindSlot) -> str:
    """A readable MLflow run name for a job of a registered kind."""
    extra = "/".join(f"{k}={v}" for k, v in sorted(slot.axes.items())
                     if k not in ("task", "objective", "seed", "epoch"))  # fmt: skip
    return f"{slot.kind}/epoch{slot.epoch}" + (f"/{extra}" if extra else "")


def records_meta(slot: EvalSlot | KindSlot, job: Job, matrix: dict[str, str]) -> dict[str, Any]:
    """What an evaluation's Parquet file records about the job that wrote it; `matrix` is
    `orchestrator.store.records.matrix_identity` of the matrix run (its name and spec hash)."""
    return {"train_job": slot.train_id, "config": slot.config, **job.inputs, **matrix}


def train_name(train: Job) -> str:
    """A readable MLflow run name for a training cell."""
    a = train.axes
    return f"{a['task']}/{a['objective']}/seed{a['seed']}"  # task: "a+b+..." when multitask


def train_params(m: ResolvedMatrix, train: Job) -> dict[str, Any]:
    """What MLflow records about a cell: its axes, its id's config and inputs, and every
    resolved value it trains with (schedule, model sizes, objective weights, data), so a
    run can be read without the preset's source."""
    from dataclasses import asdict

    tasks = [t for t in m.data if t in dataset_inputs(train)]
    return {
        "job_id": train.id,
        **train.axes,
        "config": train.config,
        "inputs": train.inputs,
        "resolved": {  # beside the axes, so `objective` stays the axis value
            "train": m.train.to_dict(),
            "model": m.preset.model.to_dict(),
            "objective": m.objectives[train.config["objective"]].objective.to_dict(),
            "data": {t: asdict(m.data[t]) for t in tasks},
        },
    }


def train_tags() -> dict[str, str]:
    """The code a cell ran: the git commit (MLflow's own tag) and the science identity."""
    from intact.provenance import code_identity, code_version

    version = code_version()
    return {
        "intact.code_version": version,
        "intact.science": str(code_identity()),
        "mlflow.source.git.commit": version.split("+", 1)[0],
    }


def eval_name(slot: EvalSlot) -> str:
    a = slot.axes
    return f"{a['planner']}/{a['protocol']}/epoch{a['epoch']}/eval{a['eval_seed']}"


def eval_params(slot: EvalSlot | KindSlot, job: Job) -> dict[str, Any]:
    """What MLflow records about a job that ran on a checkpoint (an evaluation or a
    registered kind's)."""
    return {"job_id": job.id, **slot.axes, "config": slot.config, "inputs": job.inputs}


def matrix_eval_ids(graph: JobGraph, store: Store, code: str) -> set[str]:
    """The evaluation ids this matrix stands for today (those whose checkpoint exists), so a
    table shows this matrix's records even when the store holds other matrices' too."""
    ids = set()
    checkpoint = CheckpointLookup(store)
    for slot in graph.evals:
        ck = checkpoint(slot.train_id, slot.epoch)
        if ck is not None:
            ids.add(slot.job(ck[1], code).id)
    return ids


def observers(
    spec: MatrixSpec,
    store: Store,
    log: Log | None,
    progress: RunProgress | None,
    tracker: Tracker | None,
) -> tuple[RunProgress, Log, Tracker]:
    """The progress display, log and tracker an executor reports to: silent stand-ins
    when the caller (a test, a library user) gives none."""
    prog = progress or RunProgress(enabled=False)
    return prog, log or prog.log, tracker or Tracker(store.root, spec.name, enabled=False)
