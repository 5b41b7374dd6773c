"""A serial, in-process executor of a matrix's job graph over the store.

It is the reference semantics the Ray executor must keep (and what tests and debugging use):
what is done is read from the store, never remembered; each job writes its outputs
atomically; an application error fails that job only, is recorded in the ledger with its
traceback, and the rest of the matrix goes on. Re-running executes only what is missing.
"""

from __future__ import annotations

import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intact.builtin_kinds import EVALUATE, TRAIN
from intact.contract import CHECKPOINTS_DIR, DATASETS_DIR
from intact.kinds import CHECKPOINT_KINDS
from orchestrator.devices import usable_device
from orchestrator.executors import remote
from orchestrator.matrix.graph import (
    EvalSlot,
    Job,
    JobGraph,
    KindSlot,
    dataset_inputs,
    expand_matrix,
    torch_threads,
)
from orchestrator.matrix.resolve import ResolvedMatrix
from orchestrator.matrix.spec import LoadedMatrix, MatrixSpec
from orchestrator.monitor import RunProgress
from orchestrator.store import Store, holding_lock
from orchestrator.store.objstore import Published
from orchestrator.store.records import matrix_identity
from orchestrator.tracking import Tracker

Log = Callable[[str], None]


@dataclass
class RunReport:
    ran: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)
    failed: list[str] = field(default_factory=list)
    blocked: int = 0  # evaluations whose checkpoint could not be produced
    stopped: list[str] = field(default_factory=list)  # training jobs a watcher stopped


Checkpoint = tuple[Path | Published, str]  # a remote store's checkpoints are references
DatasetDirs = dict[str, Path | Published | None]  # dataset job id -> what its readers get


class CheckpointLookup:
    """`store.checkpoint`, each (training job, epoch) looked up once: a cell's evaluations
    share their checkpoint, so a pass over a graph's slots stats and verifies each file
    once instead of once per slot. For one pass over a store that does not change under it
    (plan, status, a table), not for a running executor's polling."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._seen: dict[tuple[str, int], Checkpoint | None] = {}

    def __call__(self, train_id: str, epoch: int) -> Checkpoint | None:
        key = (train_id, epoch)
        if key not in self._seen:
            self._seen[key] = self.store.checkpoint(train_id, epoch)
        return self._seen[key]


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


def ready_evaluation(
    slot: EvalSlot, store: Store, code: str, done: set[str], report: RunReport
) -> tuple[Job, Path | Published] | None:
    """The evaluation job of a slot and its checkpoint, if it is still to run; counts the
    slot as blocked (no checkpoint) or skipped (its records are in the store) otherwise."""
    ck = store.checkpoint(slot.train_id, slot.epoch)
    if ck is None:
        report.blocked += 1
        return None
    job = slot.job(ck[1], code)
    if job.id in done:
        report.skipped["evaluate"] += 1
        return None
    return job, ck[0]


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


@holding_lock
def run_matrix(
    loaded: LoadedMatrix,
    store: Store,
    code: str,
    log: Log | None = None,
    progress: RunProgress | None = None,
    tracker: Tracker | None = None,
) -> RunReport:
    import torch

    spec = loaded.spec
    prog, say, trk = observers(spec, store, log, progress, tracker)
    graph = expand_matrix(loaded, code)
    identity = matrix_identity(loaded)
    report = RunReport()

    def attempt(job_id: str, kind: str, fn: Callable[[], Any]) -> bool:
        try:
            fn()
        except Exception as exc:  # an application error fails this job only
            store.record_failure(job_id, f"{type(exc).__name__}: {exc}", traceback.format_exc())
            report.failed.append(job_id)
            say(f"[red]failed[/] {kind} {job_id}: {type(exc).__name__}: {exc}")
            return False
        store.clear_failure(job_id)
        report.ran[kind] += 1
        return True

    ds_dir: DatasetDirs = {}
    prog.stage("dataset", len(graph.datasets))
    prog.stage("train", len(graph.trains))
    prog.stage("evaluate", len(graph.evals))
    for ds in graph.datasets:
        out = store.out_dir(DATASETS_DIR, ds.id)
        if store.dataset_done(ds.id):
            report.skipped["dataset"] += 1
        else:

            def generate(ds: Job = ds, out: Any = out) -> None:
                torch.set_num_threads(torch_threads(ds.resources))  # as a Ray task does
                remote.dataset_job(out, **dataset_kwargs(ds))

            attempt(ds.id, "dataset", generate)
        ds_dir[ds.id] = store.dataset_input(ds.id)
        prog.advance("dataset")

    for tr in graph.trains:
        if train_done(graph, tr, store):
            report.skipped["train"] += 1
            prog.cell(tr.id, 1.0)
            continue
        if any(i in report.failed for i in dataset_inputs(tr).values()):
            continue
        kw = train_kwargs(tr, ds_dir, store)
        tail = remote.metrics_tail(store, tr.id)

        def on_metrics(_step: int, _epoch: int, _m: dict, tr: Job = tr, tail=tail) -> None:
            trk.log_metrics(tr.id, tail.poll())
            prog.cell(tr.id, tail.fraction)

        trk.start_train(
            tr.id, train_name(tr), train_params(loaded.blocks[tr.block], tr), train_tags()
        )

        def fit(kw: dict[str, Any] = kw, cb: Any = on_metrics, tr: Job = tr) -> None:
            device = usable_device(tr.resources.gpus)
            if TRAIN.workers(tr.config) > 1:  # a group of local processes (gloo on loopback)
                from orchestrator.executors.train_group import local_train_group

                local_train_group(kw, workers=TRAIN.workers(tr.config), device=device)
            else:
                remote.train_job(on_metrics=cb, device=device, **kw)

        ok = attempt(tr.id, "train", fit)
        trk.log_metrics(tr.id, tail.poll())
        for e in graph.epochs_of(tr.id):
            if ck := store.checkpoint(tr.id, e):
                trk.log_checkpoint(tr.id, e, ck[1], str(ck[0]))
        trk.finish_train(tr.id, "FINISHED" if ok else "FAILED")
        prog.cell(tr.id, 1.0)

    done = store.done_evals()
    train_by_id = {t.id: t for t in graph.trains}
    for slot in graph.evals:
        ready = ready_evaluation(slot, store, code, done, report)
        if ready is None:
            prog.advance("evaluate")
            continue
        job, checkpoint = ready
        ds = eval_dataset_dir(slot, train_by_id[slot.train_id], ds_dir)
        summary: dict[str, float] = {}

        def evaluate(
            slot: EvalSlot = slot,
            job: Job = job,
            ck: Path | Published = checkpoint,
            ds: Path | Published = ds,
            summary: dict[str, float] = summary,
        ) -> None:
            recs = remote.evaluate_job(
                slot.config,
                checkpoint=ck,
                dataset_dir=ds,
                threads=torch_threads(slot.resources),  # as a Ray task does
                device=usable_device(slot.resources.gpus),
            )
            store.write_records(job.id, recs, records_meta(slot, job, identity))
            summary.update(EVALUATE.summarize(recs))

        if attempt(job.id, "evaluate", evaluate):
            trk.log_eval(slot.train_id, job.id, eval_name(slot), eval_params(slot, job), summary)
        prog.advance("evaluate")
    _run_kind_slots(graph, store, code, ds_dir, identity, trk, report, attempt)
    trk.close()
    return report


def _run_kind_slots(
    graph: JobGraph,
    store: Store,
    code: str,
    ds_dir: DatasetDirs,
    identity: dict[str, str],
    trk: Tracker,
    report: RunReport,
    attempt: Callable[[str, str, Callable[[], Any]], bool],
) -> None:
    """Every job of a registered checkpoint kind whose checkpoint exists and whose rows are
    not in the store, one after another."""
    done: dict[str, set[str]] = {}
    train_by_id = {t.id: t for t in graph.trains}
    for slot in graph.slots:
        ready = ready_slot(slot, store, code, done, report)
        if ready is None:
            continue
        job, checkpoint = ready
        kind = CHECKPOINT_KINDS[slot.kind]
        inputs = kind_inputs(kind, slot, train_by_id[slot.train_id], ds_dir)
        summary: dict[str, float] = {}

        def run(slot: KindSlot = slot, job: Job = job, ck: Any = checkpoint, inputs: Any = inputs,
                kind: Any = kind, summary: dict[str, float] = summary) -> None:  # fmt: skip
            rows = remote.kind_job(
                kind, slot.config, checkpoint=ck, **inputs,
                threads=torch_threads(slot.resources), device=usable_device(slot.resources.gpus),
            )  # fmt: skip
            store.write_rows(slot.kind, job.id, rows, records_meta(slot, job, identity), slot.axes)
            summary.update(kind.summarize(rows))

        if attempt(job.id, slot.kind, run):
            params = eval_params(slot, job)
            trk.log_eval(slot.train_id, job.id, slot_name(slot), params, summary, kind=slot.kind)
