"""A checkpoint kind's rows (`analyze`) as the paper's representation tables (table
`multitask_diagnostics`): per objective and metric, per task, the mean and sample std over
training seeds of one checkpoint value each, at each cell's last analysed epoch unless an
epoch is named."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pyarrow as pa

from results.errors import ResultsError

# What `intact results analysis` shows by default: the paper's snapshot columns (rank,
# per-dimension std, cosine, action R^2) and the alignment metrics of its correlation figure.
DEFAULT_METRICS: tuple[str, ...] = (
    "geometry.effective_rank",
    "geometry.per_dim_std",
    "geometry.mean_cosine",
    "geometry.srs",
    "probes.action_r2",
    "probes.state_r2",
    "actor.g_sep",
    "actor.deployment_nll",
    "family.cka",
    "family.knn_overlap",
    "family.action_r2",
)


@dataclass
class AnalysisTable:
    title: str
    header: list[str]
    body: list[list[str]]
    cells: dict[tuple[str, str, str], list[float]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "cells": [
                {"objective": o, "metric": m, "task": t, "values": v}
                for (o, m, t), v in sorted(self.cells.items())
            ],
        }


def _text(values: list[float]) -> str:
    if not values:
        return "--"
    mean = statistics.fmean(values)
    if len(values) < 2:
        return f"{mean:.3f}"
    return f"{mean:.3f} ± {statistics.stdev(values):.3f}"


def analysis_table(
    rows: pa.Table, metrics: Sequence[str] = DEFAULT_METRICS, epoch: int | None = None
) -> AnalysisTable:
    """One line per objective x metric, one column per task (a metric a cell never got,
    such as LeWM's actor metrics, shows `--`)."""
    need = ("task", "objective", "train_seed", "epoch", "family", "metric", "value")
    if rows.num_rows == 0:
        raise ResultsError("no analysis rows for this matrix yet: run it (`intact run`) first")
    missing = [c for c in need if c not in rows.column_names]
    if missing:
        raise ResultsError(f"the analysis rows lack the columns {', '.join(missing)}")
    data = rows.select(list(need)).to_pylist()
    known = sorted({f"{r['family']}.{r['metric']}" for r in data})
    unknown = [m for m in metrics if m not in known]
    if unknown:
        raise ResultsError(f"no analysis metric {', '.join(unknown)}; allowed: {', '.join(known)}")
    if epoch is None:  # each cell's last analysed epoch
        last: dict[tuple[Any, ...], int] = {}
        for r in data:
            key = (r["task"], r["objective"], r["train_seed"])
            last[key] = max(last.get(key, 0), r["epoch"])
        data = [r for r in data if r["epoch"] == last[(r["task"], r["objective"], r["train_seed"])]]
    else:
        data = [r for r in data if r["epoch"] == epoch]
        if not data:
            raise ResultsError(f"no analysis rows at epoch {epoch}")
    cells: dict[tuple[str, str, str], list[float]] = {}
    for r in sorted(data, key=lambda r: (r["objective"], r["task"], r["train_seed"])):
        name = f"{r['family']}.{r['metric']}"
        if name in metrics and math.isfinite(r["value"]):
            cells.setdefault((r["objective"], name, r["task"]), []).append(float(r["value"]))
    tasks = sorted({r["task"] for r in data})
    objectives = sorted({r["objective"] for r in data})
    body = [
        [o, m, *(_text(cells.get((o, m, t), [])) for t in tasks)]
        for o in objectives
        for m in metrics
        if any((o, m, t) in cells for t in tasks)
    ]
    where = f"epoch {epoch}" if epoch is not None else "each cell's last analysed epoch"
    title = f"analysis: mean ± sample std over training seeds, {where}"
    return AnalysisTable(title, ["objective", "metric", *tasks], body, cells)
