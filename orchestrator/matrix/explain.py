"""`intact plan --explain`: where a job comes from. For every job that matches a filter (a
job id or its prefix, or KEY=VALUE over its axes and kind), the matrix lines that put each
axis value there, its canonical config, its inputs, and whether the store holds it."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import intact.axes as axis_table
from orchestrator.matrix.graph import EvalSlot, Job, JobGraph
from orchestrator.matrix.spec import LoadedMatrix, _dotted, _file_of, _line_of, axis_values
from orchestrator.store import Store
from orchestrator.store.lookup import CheckpointLookup

SHOWN = 20  # jobs printed at most; the rest are counted


@dataclass(frozen=True)
class Found:
    kind: str
    id: str  # an evaluation's id once its checkpoint exists; else what it waits for
    axes: dict[str, Any]
    config: dict[str, Any]
    inputs: dict[str, str]
    state: str
    block: int = 0  # the matrix block that declared it


def axis_path(
    loaded: LoadedMatrix, axis: str, value: Any, block: int = 0
) -> tuple[str | int, ...] | None:
    """The path inside block `block` that declares `value` on `axis` (`intact.axes`)."""
    if axis not in axis_table.BY_NAME:
        return None
    declared = axis_table.axis(axis)
    spec = loaded.blocks[block].spec
    if declared.source == "planners":
        return (*declared.path, str(value))
    if declared.source == "epochs":
        e = spec.eval.epochs
        return (*declared.path, e.index(value)) if isinstance(e, list) else declared.path
    values = axis_values(spec, axis)
    if value not in values:
        return None
    node: Any = spec
    for key in declared.path:
        node = getattr(node, key)
    return (*declared.path, values.index(value)) if isinstance(node, list) else declared.path


def where(loaded: LoadedMatrix, path: tuple[str | int, ...], block: int = 0) -> str:
    """`file:line: key` of a path inside block `block` (the key as the file spells it:
    `blocks[1].tasks[0]` where the block declared it, `tasks[0]` where it is shared)."""
    lines, origins = loaded.block_lines[block], loaded.block_origins[block]
    file = _file_of(origins, path, str(loaded.path))
    line = _line_of(lines, path)
    key = _dotted(path)
    if len(loaded.blocks) > 1 and ("blocks", block, *path) in loaded.lines:
        key = _dotted(("blocks", block, *path))
    return f"{file}:{line}: {key}" if line else f"{file}: {key}"


def jobs(graph: JobGraph, store: Store, code: str) -> list[Found]:
    done_evals = store.done_evals()
    checkpoint = CheckpointLookup(store)
    out = [
        Found(
            "dataset", j.id, j.axes, j.config, j.inputs,
            "done" if store.dataset_done(j.id) else "to run", j.block,
        )
        for j in graph.datasets
    ]  # fmt: skip
    for t in graph.trains:
        epochs = graph.epochs_of(t.id)
        have = sum(checkpoint(t.id, e) is not None for e in epochs)
        state = "done" if epochs and have == len(epochs) else f"{have}/{len(epochs)} checkpoints"
        out.append(Found("train", t.id, t.axes, t.config, t.inputs, state, t.block))
    for s in graph.evals:
        out.append(_slot(s, checkpoint, code, done_evals))
    return out


def _slot(s: EvalSlot, checkpoint: CheckpointLookup, code: str, done: set[str]) -> Found:
    ck = checkpoint(s.train_id, s.epoch)
    if ck is None:
        return Found(
            "evaluate", f"(after {s.train_id} epoch {s.epoch})", s.axes, s.config,
            {"train": s.train_id}, "waits for its checkpoint", s.block,
        )  # fmt: skip
    job: Job = s.job(ck[1], code)
    state = "done" if job.id in done else "to run"
    return Found("evaluate", job.id, s.axes, s.config, job.inputs, state, s.block)


def matches(f: Found, query: str) -> bool:
    """A job id (or prefix), or comma-separated KEY=VALUE over `kind` and the axes."""
    if "=" not in query:
        return f.id.startswith(query) or f.inputs.get("train", "").startswith(query)
    for term in query.split(","):
        key, _, value = term.partition("=")
        have = f.kind if key.strip() == "kind" else f.axes.get(key.strip())
        if have is None or str(have) != value.strip():
            return False
    return True


def explain(loaded: LoadedMatrix, graph: JobGraph, store: Store, code: str, query: str) -> str:
    found = [f for f in jobs(graph, store, code) if matches(f, query)]
    if not found:
        return (
            f"no job of this matrix matches {query!r} (a job id, or KEY=VALUE over kind, "
            f"{', '.join(axis_table.NAMES)})\n"
        )
    lines = []
    for f in found[:SHOWN]:
        lines.append(f"{f.kind} {f.id}: {f.state}")
        for axis, value in f.axes.items():
            path = axis_path(loaded, axis, value, f.block)
            lines_ = loaded.block_lines[f.block]
            declared = path is not None and (path in lines_ or path[:-1] in lines_)
            origin = f"  ({where(loaded, path, f.block)})" if declared and path else "  (default)"
            lines.append(f"  {axis} = {value}{origin}")
        lines.append(f"  config {json.dumps(f.config, sort_keys=True)}")
        if f.inputs:
            lines.append(f"  inputs {json.dumps(f.inputs, sort_keys=True)}")
    if len(found) > SHOWN:
        lines.append(f"... and {len(found) - SHOWN} more jobs match {query!r}")
    return "\n".join(lines) + "\n"
