"""Where a matrix stands, read from the store alone (no controller has to be running):
per job kind how many are done, failed or still to run, and how far each training cell got.
`intact plan` and `intact status` print it; a re-run does exactly the `to_run` part."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intact.contract import CHECKPOINTS_DIR, METRICS_FILE
from orchestrator.executors.base import train_done, train_name
from orchestrator.executors.remote import last_metrics
from orchestrator.matrix.graph import EvalSlot, Job, JobGraph, KindSlot
from orchestrator.store import Failure, Store
from orchestrator.store.lookup import CheckpointLookup


@dataclass
class KindState:
    total: int = 0
    done: int = 0
    failed: int = 0

    @property
    def to_run(self) -> int:
        return self.total - self.done


@dataclass
class CellState:
    name: str
    train_id: str
    epochs_done: int
    epochs: int
    step: int | None
    total_steps: int | None
    done: bool


@dataclass
class MatrixState:
    kinds: dict[str, KindState]
    cells: list[CellState] = field(default_factory=list)
    failures: list[Failure] = field(default_factory=list)
    waiting: int = 0  # evaluations (and registered kinds' jobs) whose checkpoint does not exist yet
    # what a re-run would do: the datasets and evaluation slots not in the store yet
    open_datasets: list[Job] = field(default_factory=list)
    open_evals: list[EvalSlot] = field(default_factory=list)
    open_slots: list[KindSlot] = field(default_factory=list)  # registered kinds' jobs


def _last_metrics(path: Path) -> dict | None:
    """The last complete row of a metrics file (read from its end: files grow long)."""
    try:
        with path.open("rb") as f:
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 4096))
            lines = f.read().splitlines()
    except FileNotFoundError:
        return None
    for line in reversed(lines):
        try:
            return json.loads(line)
        except json.JSONDecodeError:
            continue
    return None


def all_done(graph: JobGraph, store: Store, code: str) -> dict[str, int] | None:
    """Per kind, how many jobs the matrix has, when the store holds every one of them; None
    at the first job it lacks (nothing further is read: a run with work to do pays for one
    look, not for a status of every job)."""
    if not all(store.dataset_done(ds.id) for ds in graph.datasets):
        return None
    checkpoint = CheckpointLookup(store)
    if not all(train_done(graph, tr, store, checkpoint) for tr in graph.trains):
        return None
    if not all(done for *_, done in _checkpoint_jobs(graph, store, checkpoint, code)):
        return None
    return graph.counts()


def _checkpoint_jobs(
    graph: JobGraph, store: Store, checkpoint: CheckpointLookup, code: str
) -> Iterator[tuple[str, EvalSlot | KindSlot, str | None, bool]]:
    """Every job that runs on a checkpoint: its kind, its slot, its id (None while the
    checkpoint is not in the store) and whether the store holds its rows."""
    done = {"evaluate": store.done_evals()}
    done |= {kind: store.done_rows(kind) for kind in {s.kind for s in graph.slots}}
    slots: list[tuple[str, EvalSlot | KindSlot]] = [
        *(("evaluate", e) for e in graph.evals),
        *((k.kind, k) for k in graph.slots),
    ]
    for kind, slot in slots:
        ck = checkpoint(slot.train_id, slot.epoch)
        if ck is None:
            yield kind, slot, None, False
            continue
        job_id = slot.job(ck[1], code).id
        yield kind, slot, job_id, job_id in done[kind]


def matrix_state(
    graph: JobGraph, store: Store, code: str, epochs: int | dict[str, int]
) -> MatrixState:
    """`epochs`: how many epochs each cell trains (checkpoints it will write), one number
    for all or per training job id."""
    kinds = {k: KindState(total=n) for k, n in graph.counts().items()}
    state = MatrixState(kinds)
    checkpoint = CheckpointLookup(store)

    def failed(job_id: str, kind: str) -> None:
        f = store.failure(job_id)
        if f is not None:
            kinds[kind].failed += 1
            state.failures.append(f)

    for ds in graph.datasets:
        if store.dataset_done(ds.id):
            kinds["dataset"].done += 1
        else:
            state.open_datasets.append(ds)
            failed(ds.id, "dataset")
    for tr in graph.trains:
        done = train_done(graph, tr, store, checkpoint)
        kinds["train"].done += done
        if not done:
            failed(tr.id, "train")
        n = epochs[tr.id] if isinstance(epochs, dict) else epochs
        got = sum(checkpoint(tr.id, e) is not None for e in range(1, n + 1))
        if store.local:
            ck_dir = Path(store.artifact_dir(CHECKPOINTS_DIR, tr.id))
            last = _last_metrics(ck_dir / METRICS_FILE) or {}
        else:  # a remote store: its newest committed epoch's metrics
            last = last_metrics(store, tr.id) or {}
        state.cells.append(
            CellState(
                train_name(tr),
                tr.id,
                got,
                n,
                last.get("step"),
                last.get("total_steps"),
                done,
            )
        )
    for kind, slot, job_id, done in _checkpoint_jobs(graph, store, checkpoint, code):
        open_list: list[Any] = state.open_evals if kind == "evaluate" else state.open_slots
        if job_id is None:
            state.waiting += 1
            open_list.append(slot)
        elif done:
            kinds[kind].done += 1
        else:
            open_list.append(slot)
            failed(job_id, kind)
    return state
