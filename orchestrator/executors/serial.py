"""A serial, in-process executor of a matrix's job graph over the store.

It is the reference semantics the Ray executor must keep (and what tests and debugging use):
what is done is read from the store, never remembered; each job writes its outputs
atomically; an application error fails that job only, is recorded in the ledger with its
traceback, and the rest of the matrix goes on. Re-running executes only what is missing.

A run is four stages, one after another: datasets, training, evaluations, and the jobs of
registered checkpoint kinds. Each stage is a function of one `SerialRun`, so an executor
built on this one (a test's) can reuse them in its own order.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intact.builtin_kinds import EVALUATE, TRAIN
from intact.contract import DATASETS_DIR
from intact.kinds import CHECKPOINT_KINDS
from orchestrator.devices import usable_device
from orchestrator.executors import base, remote
from orchestrator.executors.base import DatasetDirs, Log, RunOptions, RunReport, Schedule
from orchestrator.matrix.graph import (
    EvalSlot,
    Job,
    JobGraph,
    KindSlot,
    dataset_inputs,
    expand_matrix,
    torch_threads,
)
from orchestrator.matrix.spec import LoadedMatrix
from orchestrator.monitor import RunProgress
from orchestrator.store import Store
from orchestrator.store.objstore import Published
from orchestrator.store.records import matrix_identity
from orchestrator.tracking import Tracker

__all__ = ["RunReport", "SerialExecutor", "SerialRun", "run_matrix"]


@dataclass
class SerialRun:
    """One serial pass over a graph: what the stages share (the report they fill, the
    observers they report to, the datasets' directories the later stages read)."""

    loaded: LoadedMatrix
    store: Store
    code: str
    graph: JobGraph
    prog: RunProgress
    say: Log
    trk: Tracker
    identity: dict[str, str]
    report: RunReport = field(default_factory=lambda: RunReport(schedule=_machine()))
    ds_dir: DatasetDirs = field(default_factory=dict)
    trains: dict[str, Job] = field(init=False)

    def __post_init__(self) -> None:
        self.trains = {t.id: t for t in self.graph.trains}

    @classmethod
    def open(
        cls, loaded: LoadedMatrix, store: Store, code: str, options: RunOptions | None = None
    ) -> SerialRun:
        opts = options or RunOptions()
        prog, say, trk = base.observers(loaded.spec, store, opts.log, opts.progress, opts.tracker)
        graph = expand_matrix(loaded, code)
        return cls(loaded, store, code, graph, prog, say, trk, matrix_identity(loaded))

    def attempt(
        self, job_id: str, kind: str, fn: Callable[[], Any], cpus: float = 1.0,
        follows: str | None = None,
    ) -> bool:  # fmt: skip
        """Runs one job: an application error fails this job only, in the ledger. A job
        that ran is timed into the report's schedule (`cpus`: the threads it was given,
        `follows`: the cell whose last checkpoint it waited for)."""
        t0 = time.perf_counter()
        try:
            fn()
        except Exception as exc:
            tb = traceback.format_exc()
            self.store.record_failure(job_id, f"{type(exc).__name__}: {exc}", tb)
            self.report.failed.append(job_id)
            self.say(f"[red]failed[/] {kind} {job_id}: {type(exc).__name__}: {exc}")
            return False
        if self.report.schedule is not None:
            self.report.schedule.add(kind, job_id, time.perf_counter() - t0, cpus, follows)
        self.store.clear_failure(job_id)
        self.report.ran[kind] += 1
        return True


def _machine() -> Schedule:
    """A serial run is held against this machine's cores: the bound says what running its
    jobs side by side (`intact run` on Ray) could save."""
    return Schedule(cores=float(os.cpu_count() or 1))


class SerialExecutor:
    """Every job in this process, one after another (`intact run --local`)."""

    name = "serial"
    can_watch = False  # it evaluates after all training: nothing is left to stop

    def run(
        self, loaded: LoadedMatrix, store: Store, code: str, options: RunOptions | None = None
    ) -> RunReport:
        opts = options or RunOptions()
        if opts.watcher is not None:
            raise ValueError("the serial executor cannot watch a run (can_watch is False)")
        with store.lock(wait_s=opts.lock_wait_s):
            run = SerialRun.open(loaded, store, code, opts)
            t0 = time.perf_counter()
            try:
                stage_all(run)
                datasets(run)
                training(run)
                evaluations(run)
                kind_jobs(run)
            finally:
                run.trk.close()
                if run.report.schedule is not None:
                    run.report.schedule.close(run.graph, time.perf_counter() - t0)
            return run.report


def run_matrix(loaded: LoadedMatrix, store: Store, code: str, **options: Any) -> RunReport:
    """`SerialExecutor().run(...)` with `RunOptions(**options)`: the entry point tests and
    scripts call."""
    return SerialExecutor().run(loaded, store, code, RunOptions(**options))


def stage_all(run: SerialRun) -> None:
    """The progress display's stages, sized before the first job runs."""
    run.prog.stage("dataset", len(run.graph.datasets))
    run.prog.stage("train", len(run.graph.trains))
    run.prog.stage("evaluate", len(run.graph.evals))


def datasets(run: SerialRun) -> None:
    """Every dataset the store lacks; then every dataset's directory, for the readers."""
    store = run.store
    for ds in run.graph.datasets:
        if store.dataset_done(ds.id):
            run.report.skipped["dataset"] += 1
        else:
            out = store.out_dir(DATASETS_DIR, ds.id)

            def generate(ds: Job = ds, out: Any = out) -> None:
                import torch

                torch.set_num_threads(torch_threads(ds.resources))  # as a Ray task does
                remote.dataset_job(out, **base.dataset_kwargs(ds))

            run.attempt(ds.id, "dataset", generate, ds.resources.cpus)
        run.ds_dir[ds.id] = store.dataset_input(ds.id)
        run.prog.advance("dataset")


def training(run: SerialRun) -> None:
    """Every training cell whose checkpoints are not all in the store and whose datasets
    were made."""
    for tr in run.graph.trains:
        if base.train_done(run.graph, tr, run.store):
            run.report.skipped["train"] += 1
            run.prog.cell(tr.id, 1.0)
        elif not any(i in run.report.failed for i in dataset_inputs(tr).values()):
            train_one(run, tr)


def train_one(run: SerialRun, tr: Job) -> None:
    """One training cell, its metrics and checkpoints reported to the tracker as they land."""
    store, trk = run.store, run.trk
    kw = base.train_kwargs(tr, run.ds_dir, store)
    tail = remote.metrics_tail(store, tr.id)

    def on_metrics(_step: int, _epoch: int, _m: dict) -> None:
        trk.log_metrics(tr.id, tail.poll())
        run.prog.cell(tr.id, tail.fraction)

    params = base.train_params(run.loaded.blocks[tr.block], tr)
    trk.start_train(tr.id, base.train_name(tr), params, base.train_tags())

    def fit() -> None:
        device = usable_device(tr.resources.gpus)
        workers = TRAIN.workers(tr.config)
        if workers > 1:  # a group of local processes (gloo on loopback)
            from orchestrator.executors.train_group import local_train_group

            local_train_group(kw, workers=workers, device=device)
        else:
            remote.train_job(on_metrics=on_metrics, device=device, **kw)

    ok = run.attempt(tr.id, "train", fit, tr.resources.cpus * TRAIN.workers(tr.config))
    trk.log_metrics(tr.id, tail.poll())
    for e in run.graph.epochs_of(tr.id):
        if ck := store.checkpoint(tr.id, e):
            trk.log_checkpoint(tr.id, e, ck[1], str(ck[0]))
    trk.finish_train(tr.id, "FINISHED" if ok else "FAILED")
    run.prog.cell(tr.id, 1.0)


def evaluations(run: SerialRun, slots: Iterable[EvalSlot] | None = None) -> None:
    """Every evaluation (of `slots`, default: the graph's, in its order) whose checkpoint
    exists and whose records are not in the store."""
    done = run.store.done_evals()
    before: list[tuple[EvalSlot, Job]] = []
    todo = []
    for slot in run.graph.evals if slots is None else slots:
        ready = base.ready_evaluation(slot, run.store, run.code, done, run.report, before)
        if ready is None:
            run.prog.advance("evaluate")
        else:
            todo.append((slot, *ready))
    if todo or run.report.ran:  # MLflow's gaps are filled by a run that has work anyway
        base.backfill_tracking(run.trk, run.store, before, run.say)
    for slot, job, checkpoint in todo:
        evaluate_one(run, slot, job, checkpoint)
        run.prog.advance("evaluate")


def evaluate_one(run: SerialRun, slot: EvalSlot, job: Job, checkpoint: Path | Published) -> None:
    """One evaluation: its records written to the store, its summary to the tracker."""
    ds = base.eval_dataset_dir(slot, run.trains[slot.train_id], run.ds_dir)
    summary: dict[str, float] = {}

    def evaluate() -> None:
        recs = remote.evaluate_job(
            slot.config,
            checkpoint=checkpoint,
            dataset_dir=ds,
            threads=torch_threads(slot.resources),  # as a Ray task does
            device=usable_device(slot.resources.gpus),
        )
        run.store.write_records(job.id, recs, base.records_meta(slot, job, run.identity))
        summary.update(EVALUATE.summarize(recs))

    after = base.follows(run.graph, slot)
    if run.attempt(job.id, "evaluate", evaluate, slot.resources.cpus, after):
        params = base.eval_params(slot, job)
        run.trk.log_eval(slot.train_id, job.id, base.eval_name(slot), params, summary)
        run.trk.flush()  # one job at a time: each in MLflow as it lands


def kind_jobs(run: SerialRun, slots: Iterable[KindSlot] | None = None) -> None:
    """Every job of a registered checkpoint kind (of `slots`, default: the graph's) whose
    checkpoint exists and whose rows are not in the store."""
    done: dict[str, set[str]] = {}
    for slot in run.graph.slots if slots is None else slots:
        ready = base.ready_slot(slot, run.store, run.code, done, run.report)
        if ready is not None:
            kind_one(run, slot, *ready)


def kind_one(run: SerialRun, slot: KindSlot, job: Job, checkpoint: Path | Published) -> None:
    """One job of a registered checkpoint kind: its rows to the store, its summary to the
    tracker."""
    kind = CHECKPOINT_KINDS[slot.kind]
    inputs = base.kind_inputs(kind, slot, run.trains[slot.train_id], run.ds_dir)
    summary: dict[str, float] = {}

    def compute() -> None:
        rows = remote.kind_job(
            kind, slot.config, checkpoint=checkpoint, **inputs,
            threads=torch_threads(slot.resources), device=usable_device(slot.resources.gpus),
        )  # fmt: skip
        meta = base.records_meta(slot, job, run.identity)
        run.store.write_rows(slot.kind, job.id, rows, meta, slot.axes)
        summary.update(kind.summarize(rows))

    after = base.follows(run.graph, slot)
    if run.attempt(job.id, slot.kind, compute, slot.resources.cpus, after):
        params = base.eval_params(slot, job)
        run.trk.log_eval(
            slot.train_id, job.id, base.slot_name(slot), params, summary, kind=slot.kind
        )
        run.trk.flush()
