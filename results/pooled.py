"""The paper's headline mechanism estimator: a pooled checkpoint-level correlation.

The paper's mechanism figure correlates a metric with four-task Direct success at one point
per checkpoint (a training run at one epoch), not one point per transition or per task:

- per checkpoint, the metric's mean over the tasks with equal task weights, and the target's
  (success's) mean over the same tasks;
- Pearson r and Spearman rho of those means over the cohort's checkpoints;
- percentile CIs from a bootstrap that resamples training runs with replacement: a run's
  epochs share its seed and data order, so its checkpoints move together and the CI counts
  runs, not checkpoints;
- the "epoch/cohort adjustment": Pearson r once both means are centred within each epoch
  (and each replication cohort, where the records carry one), and optionally the same
  statistics leaving out one value of a column at a time (the paper's leave-one-epoch-out).

Its cohort (paper, appendix on the conversion audit): "Intent-only, inverse-only, and LeWM
cells are excluded because a transition must evaluate both local and goal likelihoods through
the same actor". The analyze kind marks each of its rows with that rule (`cohort_headline`),
and by default only the marked checkpoints enter (`cohort="all"` takes every one).

A checkpoint that lacks a task (no metric or no success there) would average a different
set of tasks than the others, so it is refused by name unless `missing="drop"` leaves it
out, listed. The task-centred estimator of `results.correlate` is the paper's exploratory one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from results.columns import PROTOCOL, RUN, SEED, never_pooled
from results.correlate import HEADLINE_COHORT, _centre, _points
from results.errors import ResultsError
from results.records import Records
from results.stats import pearson_rows, percentile_ci, rank_rows

COHORTS: tuple[str, ...] = ("headline", "all")
MISSING: tuple[str, ...] = ("refuse", "drop")
# What the adjusted correlation centres within: the epoch, and a replication cohort label.
ADJUST: tuple[str, ...] = ("epoch", "cohort")


@dataclass
class PooledCorrelation:
    metric: str
    target: str
    cohort: str  # "headline": the marked checkpoints only; "all": every checkpoint
    tasks: tuple[str, ...]  # the tasks every checkpoint's means average, equally weighted
    n: int  # checkpoints
    runs: int  # training runs they come from
    run_key: tuple[str, ...]  # the columns naming a run (what the bootstrap resamples)
    pearson: float
    pearson_ci: tuple[float, float]
    spearman: float
    spearman_ci: tuple[float, float]
    boot: int
    points: pa.Table  # one row per checkpoint: its key columns, x, y (the task means)
    dropped: list[str] = field(default_factory=list)  # checkpoints left out for a missing task
    adjusted: float | None = None  # Pearson r centred within `adjusted_controls`
    adjusted_controls: tuple[str, ...] = ()
    leave_out: str | None = None
    logo: list[dict[str, Any]] = field(default_factory=list)
    estimator: str = "pooled"


def _both(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Pearson r, and Spearman rho as the Pearson r of average ranks."""
    r = float(pearson_rows(x, y)[0])
    rho = float(pearson_rows(rank_rows(x), rank_rows(y))[0])
    return r, rho


def _tidy(values: list[float]) -> np.ndarray:
    """The means to 12 significant digits: two checkpoints with the same success rate must
    tie in the Spearman ranks, whatever order of sums rounding left in their last bits."""
    return np.array([float(f"{v:.12g}") for v in values])


def _label(row: dict[str, Any], cols: list[str]) -> str:
    return ", ".join(f"{c}={row[c]}" for c in cols)


def _in_cohort(points: pa.Table, cohort: str, source: str) -> pa.Table:
    """The rows of the cohort: every row, or the rows the analyze kind marked."""
    if cohort not in COHORTS:
        raise ResultsError(f"unknown cohort {cohort!r}; allowed: {', '.join(COHORTS)}")
    if cohort == "all":
        return points
    if HEADLINE_COHORT not in points.column_names:
        raise ResultsError(
            f"{source}: no checkpoint carries the headline cohort mark ({HEADLINE_COHORT}, "
            "written by the analyze kind): take its rows (--metrics analyze), or use every "
            "checkpoint (cohort='all', --cohort all)"
        )
    keep = [bool(v) for v in points[HEADLINE_COHORT].to_pylist()]
    return points.filter(pa.array(keep))


def _one_condition(points: pa.Table, design: list[str], source: str) -> None:
    """A checkpoint's point averages its tasks under one evaluation condition: a planner,
    protocol, ... that still varies would make several points of one checkpoint."""
    for col in design:
        if col in RUN or col == "epoch":
            continue
        vals = sorted(set(map(str, points[col].to_pylist())))
        if len(vals) <= 1:
            continue
        why = (
            never_pooled(col, vals)
            if col in PROTOCOL
            else f"the records mix {col} values {vals}; a checkpoint's point averages its "
            f"tasks under one {col}"
        )
        raise ResultsError(f"{source}: {why}: filter one ({col}={vals[0]!r}, --filter)")


def _complete(
    per: dict[tuple[Any, ...], dict[str, Any]], tasks: tuple[str, ...], ckpt_key: list[str],
    missing: str, source: str, metric: str, target: str,
) -> tuple[list[dict[str, Any]], list[str]]:  # fmt: skip
    """The checkpoints with every task, and the names of those left out (`missing='drop'`);
    with `missing='refuse'` the first incomplete one is an error naming it."""
    kept: list[dict[str, Any]] = []
    dropped: list[str] = []
    for entry in per.values():
        lacks = [t for t in tasks if t not in entry["x"]]
        if not lacks:
            kept.append(entry)
            continue
        name = f"{_label(entry['key'], ckpt_key)} lacks task {', '.join(lacks)}"
        if missing == "refuse":
            raise ResultsError(
                f"{source}: checkpoint {name} (no {metric!r} or no {target!r} there), so its "
                f"mean would average other tasks than the rest ({', '.join(tasks)}): complete "
                "it, filter the task out, or leave such checkpoints out (missing='drop', "
                "--missing-tasks drop)"
            )
        dropped.append(name)
    return kept, dropped


def _leave_one_out(
    x: np.ndarray, y: np.ndarray, runs: np.ndarray, kept: list[dict[str, Any]], leave_out: str
) -> list[dict[str, Any]]:
    """The correlation again without each value of `leave_out` (where 3 points remain)."""
    out: list[dict[str, Any]] = []
    held = np.array([str(e["key"][leave_out]) for e in kept])
    for value in sorted(set(held)):
        keep = held != value
        lr, lrho = _both(x[keep], y[keep]) if keep.sum() >= 3 else (math.nan, math.nan)
        out.append({"left_out": value, "n": int(keep.sum()), "runs": len(set(runs[keep])),
                    "pearson": lr, "spearman": lrho})  # fmt: skip
    return out


def pooled(
    q: Records,
    metric: str,
    target: str = "success",
    *,
    metrics: Any = None,
    cohort: str = "headline",
    missing: str = "refuse",
    leave_out: str | None = None,
    boot: int = 2_000,
    seed: int = 0,
) -> PooledCorrelation:
    """Pearson and Spearman of `metric` with `target` at one point per checkpoint, each the
    equal-weight mean over the tasks, with run-cluster bootstrap CIs (module docstring)."""
    if missing not in MISSING:
        raise ResultsError(f"unknown missing-task rule {missing!r}; allowed: {', '.join(MISSING)}")
    points, design = _points(q, metric, target, metrics, carry=(HEADLINE_COHORT,))
    points = _in_cohort(points, cohort, q.source)
    if points.num_rows == 0:
        raise ResultsError(
            f"{q.source}: no checkpoint of the {cohort} cohort has both {metric!r} and {target!r}"
        )
    _one_condition(points, design, q.source)
    if "task" not in points.column_names:
        raise ResultsError(f"{q.source}: the records have no task column to average over")
    run_key = [c for c in RUN if c in design and c != "task"] + [SEED]
    ckpt_key = run_key + (["epoch"] if "epoch" in design else [])
    if leave_out is not None and leave_out not in ckpt_key:
        raise ResultsError(
            f"{q.source}: cannot leave out {leave_out!r}; checkpoint columns: {', '.join(ckpt_key)}"
        )
    rows = points.to_pylist()
    tasks = tuple(sorted({str(r["task"]) for r in rows}))
    per: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in rows:
        entry = per.setdefault(tuple(r[c] for c in ckpt_key), {"key": r, "x": {}, "y": {}})
        entry["x"][str(r["task"])] = r["x"]
        entry["y"][str(r["task"])] = r["y"]
    kept, dropped = _complete(per, tasks, ckpt_key, missing, f"{q.source}", metric, target)
    if len(kept) < 3:
        raise ResultsError(
            f"{q.source}: {len(kept)} complete checkpoints with both {metric!r} and {target!r} "
            "over the same tasks; a correlation needs at least 3"
        )
    x = _tidy([np.mean([e["x"][t] for t in tasks]) for e in kept])
    y = _tidy([np.mean([e["y"][t] for t in tasks]) for e in kept])
    r, rho = _both(x, y)
    if not math.isfinite(r):
        raise ResultsError(
            f"{q.source}: {metric!r} or {target!r} does not vary over the checkpoints' task "
            "means; no correlation to report"
        )
    runs = np.array([_label(e["key"], run_key) for e in kept])
    br, brho = _run_boot(x, y, runs, boot, np.random.default_rng(seed))
    table = pa.Table.from_pylist(
        [{**{c: e["key"][c] for c in ckpt_key}, "x": float(xi), "y": float(yi), "run": run}
         for e, xi, yi, run in zip(kept, x, y, runs, strict=True)]
    )  # fmt: skip
    adjusted, controls = None, ()
    if "epoch" in ckpt_key:
        controls = tuple(c for c in ADJUST if c in ckpt_key)
        groups = np.array([_label(e["key"], list(controls)) for e in kept])
        adjusted = float(pearson_rows(_centre(x, groups), _centre(y, groups))[0])
    logo = _leave_one_out(x, y, runs, kept, leave_out) if leave_out is not None else []
    return PooledCorrelation(
        metric, target, cohort, tasks, len(kept), len(set(runs)), tuple(run_key), r,
        percentile_ci(br), rho, percentile_ci(brho), boot, table, dropped, adjusted, controls,
        leave_out, logo,
    )  # fmt: skip


def _run_boot(
    x: np.ndarray, y: np.ndarray, runs: np.ndarray, boot: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Pearson and Spearman of `boot` resamples that draw as many runs as there are, with
    replacement, each bringing all its checkpoints."""
    members = [np.flatnonzero(runs == run) for run in np.unique(runs)]
    rs, rhos = np.full(max(boot, 0), np.nan), np.full(max(boot, 0), np.nan)
    for b in range(max(boot, 0)):
        idx = np.concatenate([members[i] for i in rng.integers(0, len(members), len(members))])
        rs[b], rhos[b] = _both(x[idx], y[idx])
    return rs, rhos
