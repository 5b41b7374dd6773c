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
from typing import Any

from orchestrator.graph import EvalSlot, Job, JobGraph, expand
from orchestrator.spec import LoadedMatrix
from orchestrator.store import Store

Log = Callable[[str], None]


@dataclass
class RunReport:
    ran: Counter = field(default_factory=Counter)
    skipped: Counter = field(default_factory=Counter)
    failed: list[str] = field(default_factory=list)
    blocked: int = 0  # evaluations whose checkpoint could not be produced


def train_epochs_needed(graph: JobGraph, train: Job) -> set[int]:
    return {s.epoch for s in graph.evals if s.train_id == train.id}


def run_matrix(loaded: LoadedMatrix, store: Store, code: str, log: Log | None = None) -> RunReport:
    from intact.jobs import dataset_job, evaluate_job, train_job
    from intact.objectives import get_objective

    say = log or (lambda _m: None)
    spec = loaded.spec
    graph = expand(spec, code)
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

    ds_dir = {}
    for ds in graph.datasets:
        ds_dir[ds.id] = store.local_dir("datasets", ds.id)
        if store.dataset_done(ds.id):
            report.skipped["dataset"] += 1
            continue
        cfg = ds.config
        attempt(
            ds.id,
            "dataset",
            lambda cfg=cfg, ds=ds: dataset_job(
                ds_dir[ds.id], preset=cfg["preset"], seed=cfg["seed"], episodes=cfg.get("episodes")
            ),
        )

    for tr in graph.trains:
        needed = train_epochs_needed(graph, tr)
        if needed and all(store.checkpoint(tr.id, e) for e in needed):
            report.skipped["train"] += 1
            continue
        cfg = tr.config
        objective = get_objective(cfg["objective"]).with_overrides(
            **cfg.get("objective_overrides", {})
        )
        attempt(
            tr.id,
            "train",
            lambda cfg=cfg, tr=tr, objective=objective: train_job(
                dataset_dir=ds_dir[tr.inputs["dataset"]],
                out_dir=store.local_dir("checkpoints", tr.id),
                preset=cfg["preset"],
                objective=objective,
                seed=cfg["seed"],
                train_overrides=cfg.get("train_overrides"),
            ),
        )

    done = store.done_evals()
    train_by_id = {t.id: t for t in graph.trains}
    for slot in graph.evals:
        ck = store.checkpoint(slot.train_id, slot.epoch)
        if ck is None:
            report.blocked += 1
            continue
        job = slot.job(ck[1], code)
        if job.id in done:
            report.skipped["evaluate"] += 1
            continue
        ds_id = train_by_id[slot.train_id].inputs["dataset"]
        attempt(
            job.id,
            "evaluate",
            lambda slot=slot, job=job, ck=ck, ds_id=ds_id: _evaluate(
                store, slot, job, ck[0], ds_dir[ds_id], evaluate_job
            ),
        )
    return report


def _evaluate(
    store: Store,
    slot: EvalSlot,
    job: Job,
    checkpoint: Any,
    dataset_dir: Any,
    evaluate_job: Callable,
) -> None:
    recs = evaluate_job(checkpoint=checkpoint, dataset_dir=dataset_dir, **slot.evaluate_kwargs())
    store.write_records(
        job.id, recs, {"train_job": slot.train_id, "config": slot.config, **job.inputs}
    )
