"""Does a per-checkpoint metric track success? Task-centred correlations with bootstrap CIs.

This is the paper's exploratory estimator (its appendix "Exploratory Diagnostic Definitions
and Correlations": subtract the mean within each task, then pool the cells); its headline
mechanism figure is the pooled checkpoint-level one, `results.pooled`.

A point is one checkpoint under one evaluation condition (task, objective, training seed,
epoch, planner, ...): its metric and its success, each the mean over evaluation seeds. Tasks
differ in difficulty, so raw correlations across tasks mostly measure which task a point
belongs to; centring both variables within each task (or any `center` group) keeps only
the within-task co-variation:

- Pearson r of the centred values;
- Spearman rho as the Pearson r of within-group average ranks, centred per group (a pooled
  within-group rank correlation, free of each task's scale);
- percentile bootstrap CIs that resample points within each group (so every resample keeps
  each task's size), and optionally the same statistics leaving out one group at a time
  (`leave_out="objective"`): a correlation carried by a single objective shows up there.

The metric can be a record column (`final_distance`, `planning_ms`, ...) or come from a
per-checkpoint table (`metrics=`, e.g. a probe's R^2) joined on the columns it shares with
the checkpoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyarrow as pa

from results.aggregate import aggregate
from results.columns import DESIGN, PROTOCOL, SEED, never_pooled
from results.errors import ResultsError
from results.records import Records, quote, read, to_arrow
from results.stats import pearson_rows, percentile_ci, rank_rows

# What the partial correlation holds fixed besides the centring groups: the epoch, and the
# cohort (a separately labelled replication, the paper's "epoch/cohort adjustment") where
# the records carry one.
CONTROLS = ("epoch", "cohort")


@dataclass
class Correlation:
    metric: str
    target: str
    center: tuple[str, ...]
    n: int
    groups: int
    pearson: float
    pearson_ci: tuple[float, float]
    spearman: float
    spearman_ci: tuple[float, float]
    boot: int
    points: pa.Table  # key columns, x, y, x_centred, y_centred, group
    leave_out: str | None = None
    logo: list[dict[str, Any]] = field(default_factory=list)
    cluster: tuple[str, ...] = ()  # what the bootstrap resamples: points, or these runs
    # Pearson r centred within the groups and each epoch (and cohort, where the checkpoints
    # carry one) too: the association that remains once both variables' common drift over
    # training, and a cohort's offset, is taken out (None without epochs)
    partial: float | None = None
    partial_controls: tuple[str, ...] = ()


def _centre(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Subtract each group's mean along the last axis (groups label the columns)."""
    out = np.array(values, dtype=np.float64, copy=True)
    for g in np.unique(groups):
        cols = groups == g
        out[..., cols] -= out[..., cols].mean(axis=-1, keepdims=True)
    return out


def _ranks_centred(values: np.ndarray, groups: np.ndarray) -> np.ndarray:
    out = np.empty(np.shape(values), dtype=np.float64)
    for g in np.unique(groups):
        cols = groups == g
        r = rank_rows(values[..., cols])
        out[..., cols] = r - r.mean(axis=-1, keepdims=True)
    return out


def _both(x: np.ndarray, y: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Pearson, Spearman) of task-centred x and y, one value per row of x and y."""
    r = pearson_rows(_centre(x, groups), _centre(y, groups))
    rho = pearson_rows(_ranks_centred(x, groups), _ranks_centred(y, groups))
    return r, rho


def _points(
    q: Records, metric: str, target: str, metrics: Any, carry: tuple[str, ...] = ()
) -> tuple[pa.Table, list[str]]:
    """One row per checkpoint x condition with columns x and y, and the `carry` columns the
    metrics table has (a cohort mark travels with its metric)."""
    design = [d for d in DESIGN if d in q.types]
    key = [*design, SEED]
    ys = aggregate(q, tuple(design), target).checkpoints
    con = q.con.cursor()
    con.register("ys", ys)
    extra: list[str] = []
    if metrics is None:
        xs = aggregate(q, tuple(design), metric).checkpoints
        shared = key
    else:
        side = metrics if hasattr(metrics, "types") else read(metrics, name="the metrics table")
        side.require(metric, why="the correlated metric")
        shared = [c for c in key if c in side.types]
        if not shared:
            raise ResultsError(
                f"{side.source}: shares no key column with the checkpoints; it needs some of "
                f"{', '.join(key)}"
            )
        extra = [c for c in carry if c in side.types and c not in shared]
        xs = side.arrow(", ".join(quote(c) for c in [*shared, metric, *extra]))
    con.register("xs", xs)
    kept = "".join(f", xs.{quote(c)}" for c in extra)
    on = " AND ".join(f"ys.{quote(c)} IS NOT DISTINCT FROM xs.{quote(c)}" for c in shared)
    cols = ", ".join(f"ys.{quote(c)}" for c in key)
    joined = to_arrow(
        con,
        f"SELECT {cols}, CAST(xs.{quote(metric)} AS DOUBLE) AS x, "
        f"CAST(ys.{quote(target)} AS DOUBLE) AS y{kept} FROM ys JOIN xs ON {on} "
        "WHERE x IS NOT NULL AND y IS NOT NULL AND isfinite(x) AND isfinite(y) "
        f"ORDER BY {cols}",
    )
    return joined, design


def correlate(
    q: Records,
    metric: str,
    target: str = "success",
    *,
    center: tuple[str, ...] = ("task",),
    leave_out: str | None = None,
    metrics: Any = None,
    boot: int = 2_000,
    seed: int = 0,
    cluster: tuple[str, ...] = (),
) -> Correlation:
    """Task-centred Pearson and Spearman of `metric` with `target` over checkpoints; the
    bootstrap resamples points within each group, or whole runs (`cluster`, e.g.
    objective and training seed: every checkpoint of a drawn run comes along)."""
    points, design = _points(q, metric, target, metrics)
    for col in [*center, *([leave_out] if leave_out else []), *cluster]:
        if col not in points.column_names:
            raise ResultsError(
                f"{q.source}: cannot group by {col!r}; checkpoint columns: "
                f"{', '.join(points.column_names[:-2])}"
            )
    for col in PROTOCOL:
        if col in design and col not in center:
            vals = sorted(set(map(str, points[col].to_pylist())))
            if len(vals) > 1 and not _one_per_group(points, col, center):
                raise ResultsError(
                    f"{q.source}: {never_pooled(col, vals)}: filter one ({col}={vals[0]!r}) "
                    f"or centre within it (center={(*center, col)}, --center "
                    f"{','.join((*center, col))})"
                )
    if points.num_rows < 3:
        raise ResultsError(
            f"{q.source}: {points.num_rows} checkpoints with both {metric!r} and {target!r}; "
            "a correlation needs at least 3"
        )
    labels = _labels(points, center)
    x = points["x"].to_numpy()
    y = points["y"].to_numpy()
    r, rho = (float(v[0]) for v in _both(x, y, labels))
    if not np.isfinite(r):
        raise ResultsError(
            f"{q.source}: {metric!r} or {target!r} does not vary within the "
            f"{'/'.join(center) or 'whole'} groups of the checkpoints; no correlation to report"
        )
    rng = np.random.default_rng(seed)
    if cluster:
        br, brho = _cluster_boot(x, y, labels, _labels(points, cluster), boot, rng)
    else:
        idx = _stratified(labels, boot, rng)
        br, brho = _both(x[idx], y[idx], labels) if boot > 0 else (np.array([]), np.array([]))
    partial, controls = None, ()
    if "epoch" in points.column_names and "epoch" not in center:
        controls = tuple(c for c in CONTROLS if c in points.column_names and c not in center)
        partial = float(_both(x, y, _labels(points, (*center, *controls)))[0][0])
    xc, yc = _centre(x, labels), _centre(y, labels)
    out = points.append_column("x_centred", pa.array(xc)).append_column("y_centred", pa.array(yc))
    out = out.append_column("group", pa.array(labels))
    logo = []
    if leave_out:
        held = np.array([str(v) for v in points[leave_out].to_pylist()])
        for value in sorted(set(held)):
            keep = held != value
            if keep.sum() < 3:
                logo.append({"left_out": str(value), "n": int(keep.sum()), "pearson": math.nan,
                             "spearman": math.nan})  # fmt: skip
                continue
            lr, lrho = _both(x[keep], y[keep], labels[keep])
            logo.append({"left_out": str(value), "n": int(keep.sum()), "pearson": float(lr[0]),
                         "spearman": float(lrho[0])})  # fmt: skip
    return Correlation(
        metric, target, center, points.num_rows, len(set(labels)), r, percentile_ci(br), rho,
        percentile_ci(brho), boot, out, leave_out, logo, tuple(cluster), partial, controls,
    )  # fmt: skip


CHECKPOINT_KEY: tuple[str, ...] = ("task", "objective", "train_seed", "epoch")
# The column an analyze row marks its cell's membership of the paper's headline mechanism
# cohort with (`intact.analysis.measure` writes it under the same name; this room cannot import
# that module, so a test holds the two names together).
HEADLINE_COHORT = "cohort_headline"


def per_checkpoint(rows: pa.Table, kind: str) -> Records:
    """A checkpoint kind's long rows (one per checkpoint x task x metric: `family`, `metric`,
    `value`) as one row per checkpoint with a column per `family.metric`, ready to join
    with the records on task, objective, training seed and epoch. A cohort mark the rows
    carry stays a column: a checkpoint is in the cohort only if every one of its rows is."""
    if rows.num_rows == 0:
        raise ResultsError(f"no {kind} rows for this matrix yet: run it (`intact run`) first")
    need = [*CHECKPOINT_KEY, "family", "metric", "value"]
    missing = [c for c in need if c not in rows.column_names]
    if missing:
        raise ResultsError(f"{kind} rows lack the columns {', '.join(missing)}")
    marked = HEADLINE_COHORT in rows.column_names
    wide: dict[tuple[Any, ...], dict[str, Any]] = {}
    for r in rows.select([*need, *([HEADLINE_COHORT] if marked else [])]).to_pylist():
        key = tuple(r[c] for c in CHECKPOINT_KEY)
        point = wide.setdefault(key, dict(zip(CHECKPOINT_KEY, key, strict=True)))
        point[f"{r['family']}.{r['metric']}"] = r["value"]
        if marked:
            point[HEADLINE_COHORT] = bool(r[HEADLINE_COHORT]) and point.get(HEADLINE_COHORT, True)
    # every column of any checkpoint (LeWM's lack the actor metrics: None there)
    names = list(dict.fromkeys(k for r in wide.values() for k in r))
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in wide.values()])
    return read(table, name=f"the {kind} rows")


def _one_per_group(points: pa.Table, col: str, center: tuple[str, ...]) -> bool:
    """Whether `col` has one value in each centring group: then centring within it too
    changes nothing (architecture by task), so the points are not pooled across it."""
    if not center:
        return False
    seen: dict[str, set[str]] = {}
    for label, value in zip(_labels(points, center), points[col].to_pylist(), strict=True):
        seen.setdefault(str(label), set()).add(str(value))
    return all(len(v) == 1 for v in seen.values())


def _labels(points: pa.Table, center: tuple[str, ...]) -> np.ndarray:
    if not center:
        return np.zeros(points.num_rows, dtype=object).astype(str)
    cols = [points[c].to_pylist() for c in center]
    return np.array(["/".join(map(str, vals)) for vals in zip(*cols, strict=True)])


def _cluster_boot(
    x: np.ndarray, y: np.ndarray, labels: np.ndarray, runs: np.ndarray, boot: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Pearson and Spearman of `boot` resamples that draw whole runs, with replacement,
    within each group: a run's checkpoints are not independent points (one run's epochs
    share its seed), so its points travel together and the CI counts runs, not points."""
    members: dict[str, list[np.ndarray]] = {}
    for g in np.unique(labels):
        in_g = labels == g
        members[g] = [np.flatnonzero(in_g & (runs == r)) for r in np.unique(runs[in_g])]
    rs, rhos = np.full(max(boot, 0), np.nan), np.full(max(boot, 0), np.nan)
    for b in range(max(boot, 0)):
        idx = np.concatenate([
            np.concatenate([clusters[i] for i in rng.integers(0, len(clusters), len(clusters))])
            for clusters in members.values()
        ])  # fmt: skip
        r, rho = _both(x[idx][None, :], y[idx][None, :], labels[idx])
        rs[b], rhos[b] = r[0], rho[0]
    return rs, rhos


def _stratified(labels: np.ndarray, boot: int, rng: np.random.Generator) -> np.ndarray:
    """(boot, n) indices: each column draws, with replacement, from its own group, so every
    resample has the groups' sizes and the centring stays meaningful."""
    idx = np.empty((max(boot, 0), labels.size), dtype=np.int64)
    for g in np.unique(labels):
        members = np.flatnonzero(labels == g)
        idx[:, members] = members[rng.integers(0, members.size, size=(max(boot, 0), members.size))]
    return idx
