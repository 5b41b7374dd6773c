"""The success table of the first milestone, kept as a thin front for its callers
(`intact tworoom`, `intact run`): the same contract, now computed by `results.aggregate`
over DuckDB instead of Python loops over records.

`success_table(records)` gives per (objective, planner) row and task column the mean and
sample std over training seeds of per-checkpoint means over evaluation seeds, a macro and a
worst-task column; missing cells render `--`, incomplete groups come back as warnings and
protocols are never pooled. New code asks `results.load(...).table(...)` directly.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from results.aggregate import Cell, Table
from results.errors import ResultsError
from results.query import load
from results.render import render as _render

Row = tuple[str, str]  # (objective, planner)

__all__ = ["Cell", "SuccessTable", "render", "success_table"]


@dataclass
class SuccessTable:
    """The old shape: cells keyed ((objective, planner), task); `table` is the full result."""

    protocol: str
    rows: list[Row]
    tasks: list[str]
    cells: dict[tuple[Row, str], Cell]
    macro: dict[Row, Cell]
    warnings: list[str] = field(default_factory=list)
    table: Table | None = None


def success_table(
    records: Iterable[Mapping[str, Any]] | Any,
    *,
    protocol: str | None = None,
    epoch: int | None = None,
) -> SuccessTable:
    """Aggregate records (dicts, or anything `results.load` takes); `epoch` None keeps each
    training run's latest evaluated epoch."""
    if isinstance(records, Iterator):  # a one-shot stream of dicts (a generator)
        records = list(records)
    q = load(records)
    if protocol is not None:
        q = q.filter(protocol=protocol)
    if epoch is not None:
        q = q.filter(epoch=epoch)
    t = q.table(rows=("objective", "planner"), columns=("task",))
    protocols = q.values("protocol") if "protocol" in q.types else []
    return SuccessTable(
        str(protocols[0]) if len(protocols) == 1 else (protocol or ""),
        [(r[0], r[1]) for r in t.rows],
        [c[0] for c in t.columns],
        {(k[0], k[1][0]): c for k, c in t.cells.items()},  # type: ignore[misc]
        t.macro,  # type: ignore[arg-type]
        t.warnings,
        t,
    )


def render(t: SuccessTable | Table, fmt: str = "text") -> str:
    """text | markdown | csv | json | latex | html (see `results.render`)."""
    if isinstance(t, SuccessTable) and t.table is None:
        raise ResultsError("this SuccessTable was built by hand; render its `table`")
    return _render(t, fmt)
