"""The reporting contract (DESIGN.md) as three aggregation stages, and the paper's table.

1. One scan of the records: per evaluation condition, training seed and evaluation seed, the
   episode count and the metric's sum. This is the only pass over the episodes; everything
   after it works on a few thousand rows.
2. Per checkpoint (a training seed under one condition): the mean over its evaluation seeds,
   so every evaluation seed weighs the same whatever its episode count.
3. Per group (the axes asked for): the mean and the sample standard deviation (ddof=1) over
   training seeds, so the spread is that of independently trained runs.

A design column (task, objective, planner, protocol, epoch, ...: `results.columns.DESIGN`,
read from `intact.axes`) that is neither an axis nor filtered to one value would be averaged
silently; instead it is an error naming it, except the epoch, which defaults to each training
run's latest evaluated epoch. The measurement conditions (the architecture measured,
protocol, evaluator version, pair source, planning history) are never pooled within a cell
unless asked (`pool_protocols=True`); between cells they may differ when the table's axes
determine them (the four-task laptop matrix trains PushT on 8 px patches, the others on 16
px: architecture follows task), and a macro or worst over columns of different conditions
says so in the table's notes. Missing cells stay missing (rendered `--`), and groups missing
training seeds, evaluation seeds or episodes come back as warnings.

Every float sum is taken in a fixed order (a float metric's episodes sorted by value, the
evaluation seeds and training seeds by number), so a table is the same to the last bit
whatever the order the files are scanned in: per-job files or compacted parts, one thread
or many (a mean printed at a rounding tie would otherwise flip its last digit).
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import duckdb
import pyarrow as pa

from results.columns import DESIGN, EVAL, POOL_HINT, PROTOCOL, RUN, SEED, never_pooled
from results.errors import ResultsError
from results.records import Records, quote, text_of, to_arrow

# Metrics for which a smaller value is the better one (the bold entry of a LaTeX table).
LOWER_IS_BETTER = frozenset(
    {"planning_ms", "final_distance", "steps", "candidates", "cost_calls", "planner_calls"}
)


def sample_std(values: list[float]) -> float:
    """The sample std (ddof=1); exactly 0 for values equal up to float rounding (means of
    the same successes summed in a different order differ in their last bits, and a table
    should not print 6.9e-16 for identical runs)."""
    lo, hi = min(values), max(values)
    if hi - lo <= 1e-12 * max(1.0, abs(hi), abs(lo)):
        return 0.0
    return statistics.stdev(values)


def scale_of(metric: str) -> float:
    """Success is reported in percent, as in the paper; other metrics in their own units."""
    return 100.0 if metric == "success" else 1.0


def _unique(names: list[str]) -> list[str]:
    return list(dict.fromkeys(names))


def _cols(names: list[str] | tuple[str, ...]) -> str:
    return ", ".join(quote(c) for c in names)


def label_of(values: tuple[Any, ...]) -> str:
    return "/".join(text_of(v) for v in values)


@dataclass(frozen=True)
class Cell:
    """One aggregate: mean and sample std over training seeds (None with a single seed)."""

    mean: float | None
    std: float | None
    seeds: tuple[Any, ...]
    values: tuple[float | None, ...]  # per training seed, in the order of `seeds`
    episodes: int = 0
    pooled: float | None = None  # over all episodes, ignoring the seed structure


@dataclass
class Aggregate:
    """Stage 2 (`checkpoints`) and stage 3 (`groups`) as Arrow tables, plus the warnings."""

    axes: tuple[str, ...]
    metric: str
    scale: float
    groups: pa.Table
    checkpoints: pa.Table
    warnings: list[str] = field(default_factory=list)
    # the measurement conditions that differ between groups (each group has one value), by
    # column: each group's value, keyed like `cells`
    spanning: dict[str, dict[tuple[Any, ...], Any]] = field(default_factory=dict)

    def cells(self) -> dict[tuple[Any, ...], Cell]:
        out: dict[tuple[Any, ...], Cell] = {}
        for g in self.groups.to_pylist():
            key = tuple(g[a] for a in self.axes)
            std = g["std"] if g["n_seeds"] > 1 else None
            vals = [float(v) for v in g["values"] if v is not None]
            if std is not None and len(vals) > 1 and sample_std(vals) == 0.0:
                std = 0.0  # identical runs, not 6.9e-16
            out[key] = Cell(
                g["mean"], std, tuple(g["seeds"]), tuple(g["values"]), g["episodes"], g["pooled"]
            )
        return out


def _exact_sum(kind: str) -> bool:
    """Whether a column's sum is exact in doubles whatever the order of its rows (booleans
    and integers: below 2**53); a float's sum depends on the order it is added in."""
    kind = kind.upper()
    return kind == "BOOLEAN" or kind.endswith("INT") or kind in ("BIGINT", "INTEGER", "HUGEINT")


def _stage1(q: Records, axes: tuple[str, ...], metric: str) -> tuple[pa.Table, list[str]]:
    """Counts and sums per condition x training seed x evaluation seed: the only full scan."""
    q.require(SEED, EVAL, metric, *axes, why="aggregation")
    if q.types[metric].upper() in ("VARCHAR", "BLOB") or q.types[metric].startswith("STRUCT"):
        raise ResultsError(
            f"{q.source}: column {metric!r} holds {q.types[metric]}; a metric must be "
            "numeric or boolean"
        )
    constant = {c for c, v in q.conditions if len(v) == 1}  # filtered to one value
    design = [d for d in DESIGN if d in q.types and d not in constant]
    keys = [c for c in _unique([*axes, *design]) if c not in (SEED, EVAL)]
    m = quote(metric)
    select = f"{_cols([*keys, SEED, EVAL])}, count(*) AS _n, count({m}) AS _nm, "
    if _exact_sum(q.types[metric]):
        select += f"sum(CAST({m} AS DOUBLE)) AS _sum"
    else:  # a float sum in a fixed order: the same table whatever the files' layout
        select += (
            f"list_sum(list_sort(list(CAST({m} AS DOUBLE)) FILTER (WHERE {m} IS NOT NULL))) AS _sum"
        )
    s1 = q.arrow(select, "GROUP BY ALL")
    if s1.num_rows == 0:
        shown = ", ".join(f"{k}={list(v)}" for k, v in q.conditions) or "none"
        raise ResultsError(f"{q.source}: no records match the filters ({shown})")
    return s1, keys


def _values(con: duckdb.DuckDBPyConnection, table: str, col: str) -> list[Any]:
    rows = con.execute(f"SELECT DISTINCT {quote(col)} FROM {table} ORDER BY 1 NULLS LAST LIMIT 7")
    return [r[0] for r in rows.fetchall()]


def _mixed(
    con: duckdb.DuckDBPyConnection, table: str, cols: list[str], axes: list[str]
) -> list[str]:
    """The columns with more than one value inside some group of `axes`."""
    if not cols:
        return []
    counts = ", ".join(
        f"count(DISTINCT coalesce(CAST({quote(c)} AS VARCHAR), chr(0))) AS {quote('d_' + c)}"
        for c in cols
    )
    group = f"GROUP BY {_cols(axes)}" if axes else ""
    inner = f"SELECT {counts} FROM {table} {group}"
    maxes = ", ".join(f"max({quote('d_' + c)})" for c in cols)
    row = con.execute(f"SELECT {maxes} FROM ({inner})").fetchone()
    return [c for c, n in zip(cols, row or (), strict=False) if n and n > 1]


def varying(q: Records, cols: tuple[str, ...] | list[str], axes: tuple[str, ...]) -> list[str]:
    """The columns of `cols` that have more than one value inside some group of `axes` (a
    cell of a table on them): the measurement conditions a table on `axes` must keep apart,
    where those the axes determine may differ between its cells."""
    present = [c for c in cols if c in q.types and c not in axes]
    if not present:
        return []
    counts = ", ".join(
        f"count(DISTINCT coalesce(CAST({quote(c)} AS VARCHAR), chr(0))) AS {quote('d_' + c)}"
        for c in present
    )
    by = [a for a in axes if a in q.types]
    inner, params = q.sql(counts, f"GROUP BY {_cols(by)}" if by else "")
    maxes = ", ".join(f"max({quote('d_' + c)})" for c in present)
    row = q.con.execute(f"SELECT {maxes} FROM ({inner})", params).fetchone()
    return [c for c, n in zip(present, row or (), strict=False) if n and n > 1]


def kept_apart(q: Records, axes: tuple[str, ...]) -> list[str]:
    """The measurement conditions that tables on `axes` are split by (one table or report
    section each): every one that is not an axis, except those the axes determine while
    they differ between cells (architecture by task), which one table shows with notes."""
    loose = [c for c in PROTOCOL if c in q.types and c not in axes]
    determined = set(varying(q, loose, ())) - set(varying(q, loose, axes))
    return [c for c in loose if c not in determined]


def _spanning(
    con: duckdb.DuckDBPyConnection, cols: list[str], axes: list[str]
) -> dict[str, dict[tuple[Any, ...], Any]]:
    """Each group's value of the conditions that differ between groups of `axes` (the caller
    has checked that none varies inside one)."""
    out: dict[str, dict[tuple[Any, ...], Any]] = {}
    for c in cols:
        rows = con.execute(f"SELECT DISTINCT {_cols([*axes, c])} FROM s1").fetchall()
        if len({r[-1] for r in rows}) > 1:
            out[c] = {tuple(r[:-1]): r[-1] for r in rows}
    return out


def _conditions(
    con: Any, source: str, keys: list[str], axes_l: list[str], pool: bool
) -> tuple[list[str], dict[str, dict[tuple[Any, ...], Any]]]:
    """The measurement conditions that are not table axes: pooled when asked (dropped from
    the keys, `s1` summed over them), else refused where one cell mixes them; returns the
    keys left and, per condition, the values each table cell spans (for its note)."""
    loose = [c for c in PROTOCOL if c in keys and c not in axes_l]
    if pool and loose:
        keys = [k for k in keys if k not in loose]
        pooled = f"{_cols([*keys, SEED, EVAL])}, sum(_n) AS _n, sum(_nm) AS _nm, sum(_sum) AS _sum"
        con.execute("DROP TABLE s1")
        con.execute(f"CREATE TEMP TABLE s1 AS SELECT {pooled} FROM s1_raw GROUP BY ALL")
        return keys, {}
    bad = _mixed(con, "s1", loose, axes_l)
    if bad:
        vals = _values(con, "s1", bad[0])
        raise ResultsError(
            f"{source}: {never_pooled(bad[0], vals)}: filter one ({bad[0]}={vals[0]!r}), "
            f"put {bad[0]} in the rows or columns, or ask for pooling explicitly ({POOL_HINT})"
        )
    return keys, _spanning(con, loose, axes_l)


def aggregate(
    q: Records, axes: tuple[str, ...], metric: str = "success", *, pool_protocols: bool = False
) -> Aggregate:
    """Mean and sample std over training seeds of per-checkpoint means over evaluation seeds,
    per combination of `axes` (see the module docstring for the rules)."""
    s1, keys = _stage1(q, axes, metric)
    con = q.con.cursor()  # its own temporary tables, the same database
    con.register("s1_raw", s1)
    con.execute("CREATE TEMP TABLE s1 AS SELECT * FROM s1_raw")
    axes_l = _unique(list(axes))
    scale = scale_of(metric)

    keys, spanning = _conditions(con, q.source, keys, axes_l, pool_protocols)
    hidden = [k for k in keys if k not in axes_l]
    warnings: list[str] = []
    if "epoch" in hidden:  # each training run's latest evaluated epoch
        run = [c for c in (*RUN, *PROTOCOL) if c in keys]
        part = _cols([*run, SEED])
        con.execute(
            "CREATE TEMP TABLE s1_last AS SELECT * FROM s1 "
            f"QUALIFY epoch = max(epoch) OVER (PARTITION BY {part})"
        )
        src = "s1_last"
    else:
        src = "s1"
    mixed = _mixed(con, src, [h for h in hidden if h != "epoch"], axes_l)
    if mixed:
        col = mixed[0]
        vals = _values(con, src, col)
        where = f" within one {'/'.join(axes_l)} group" if axes_l else ""
        raise ResultsError(
            f"{q.source}: {col!r} has several values {vals}{where}; averaging them would pool "
            f"different conditions: put {col} in the rows or columns, or filter one value "
            f"({col}={vals[0]!r})"
        )

    per_ckpt = _unique([*axes_l, *hidden, SEED])
    con.execute(
        f"CREATE TEMP TABLE s2 AS SELECT {_cols(per_ckpt)}, "
        f"list_avg(list(_sum / _nm ORDER BY {quote(EVAL)})) AS value, "
        f"list({quote(EVAL)} ORDER BY {quote(EVAL)}) AS eval_seeds, "
        f"list(_n ORDER BY {quote(EVAL)}) AS episodes_per_seed, "
        f"sum(_n) AS episodes, sum(_nm) AS n_metric, "
        f"list_sum(list(_sum ORDER BY {quote(EVAL)})) AS total FROM {src} GROUP BY ALL"
    )
    group = f"GROUP BY {_cols(axes_l)} ORDER BY {_cols(axes_l)} NULLS LAST" if axes_l else ""
    epochs = ", list(DISTINCT epoch ORDER BY epoch) AS epochs" if "epoch" in hidden else ""
    by_seed = f"ORDER BY {quote(SEED)}"
    groups = to_arrow(
        con,
        f"SELECT {_cols(axes_l) + ', ' if axes_l else ''}list_avg(list(value {by_seed})) * "
        f"{scale} AS mean, list_stddev_samp(list(value {by_seed})) * {scale} AS std, count(*) "
        f"AS n_seeds, list({quote(SEED)} {by_seed}) AS seeds, list(value * {scale} {by_seed}) "
        f'AS "values", list_sum(list(total {by_seed})) / sum(n_metric) * {scale} AS pooled, '
        f"CAST(sum(episodes) AS BIGINT) AS episodes{epochs} FROM s2 {group}",
    )
    checkpoints = to_arrow(
        con,
        f"SELECT {_cols(per_ckpt)}, value * {scale} AS {quote(metric)}, eval_seeds, "
        f"episodes_per_seed, CAST(episodes AS BIGINT) AS episodes FROM s2 "
        f"ORDER BY {_cols(per_ckpt)} NULLS LAST",
    )
    warnings += _completeness(con, src, axes_l, groups)
    con.close()
    return Aggregate(tuple(axes_l), metric, scale, groups, checkpoints, warnings, spanning)


def _completeness(
    con: duckdb.DuckDBPyConnection,
    src: str,
    axes: list[str],
    groups: pa.Table,
) -> list[str]:
    """Groups missing training seeds (of all those in the table), checkpoints missing
    evaluation seeds (of all those in the table), groups whose evaluation seeds have unequal
    episode counts, and groups whose training runs stopped at different epochs."""
    out: list[str] = []
    all_seeds = sorted(
        r[0] for r in con.execute(f"SELECT DISTINCT {quote(SEED)} FROM s2").fetchall()
    )
    n_eval = con.execute(f"SELECT count(DISTINCT {quote(EVAL)}) FROM {src}").fetchone()[0]
    all_eval = [
        r[0] for r in con.execute(f"SELECT DISTINCT {quote(EVAL)} FROM {src} ORDER BY 1").fetchall()
    ]
    for g in groups.to_pylist():
        label = label_of(tuple(g[a] for a in axes)) or "all records"
        # a table by training seed holds one seed per group by construction: a seed that
        # is missing there is a missing row, not an incomplete group
        missing = [] if SEED in axes else [s for s in all_seeds if s not in set(g["seeds"])]
        if missing:
            out.append(f"{label}: missing training seeds {missing}")
        if "epochs" in g and len(g["epochs"]) > 1:
            out.append(f"{label}: training seeds end at different epochs {g['epochs']}")
    short = con.execute(
        f"SELECT {_cols(axes) + ', ' if axes else ''}{quote(SEED)}, eval_seeds FROM s2 "
        f"WHERE len(eval_seeds) < {int(n_eval)} ORDER BY ALL"
    ).fetchall()
    by_group: dict[str, list[str]] = defaultdict(list)
    for row in short:
        label = label_of(tuple(row[: len(axes)])) or "all records"
        lacking = [e for e in all_eval if e not in set(row[-1])]
        by_group[label].append(f"train seed {row[-2]}: {lacking}")
    out += [f"{k}: missing evaluation seeds ({'; '.join(v)})" for k, v in by_group.items()]
    ax = _cols(axes) + ", " if axes else ""
    grp = f"PARTITION BY {_cols(axes)}" if axes else ""
    uneven = con.execute(
        f"SELECT {ax}{quote(SEED)}, {quote(EVAL)}, _n, max(_n) OVER ({grp}) AS most FROM "
        f"(SELECT {ax}{quote(SEED)}, {quote(EVAL)}, sum(_n) AS _n FROM {src} GROUP BY ALL) "
        f"QUALIFY min(_n) OVER ({grp}) < most ORDER BY ALL"
    ).fetchall()
    short_eps: dict[str, list[str]] = defaultdict(list)
    for row in uneven:
        label = label_of(tuple(row[: len(axes)])) or "all records"
        seed, es, n, most = row[len(axes) :]
        if n < most:
            short_eps[label].append(f"train seed {seed} eval seed {es}: {n} of {most}")
    out += [f"{k}: unequal episode counts ({'; '.join(v)})" for k, v in short_eps.items()]
    return out


def checkpoint_means(q: Records, metric: str, *, pool_protocols: bool = False) -> pa.Table:
    """Stage 2 with every design column kept apart: one row per checkpoint and condition
    (all epochs), the mean over evaluation seeds of `metric` (success in percent)."""
    design = tuple(d for d in DESIGN if d in q.types)
    axes = tuple(d for d in design if not (pool_protocols and d in PROTOCOL))
    return aggregate(q, axes, metric, pool_protocols=pool_protocols).checkpoints


@dataclass
class Table:
    """A pivot of aggregates: row axes x column axes, plus macro (mean over the columns) and
    worst (the lowest column) per row. Keys are tuples of axis values."""

    metric: str
    row_axes: tuple[str, ...]
    column_axes: tuple[str, ...]
    rows: list[tuple[Any, ...]]
    columns: list[tuple[Any, ...]]
    cells: dict[tuple[tuple[Any, ...], tuple[Any, ...]], Cell]
    macro: dict[tuple[Any, ...], Cell]
    worst: dict[tuple[Any, ...], Cell]
    worst_column: dict[tuple[Any, ...], tuple[Any, ...]]
    warnings: list[str]
    filters: dict[str, tuple[Any, ...]]
    pooled: bool = False
    source: str = ""
    # what a reader must know to read macro and worst: the measurement conditions that
    # differ between the columns they span
    notes: list[str] = field(default_factory=list)

    @property
    def higher_is_better(self) -> bool:
        return self.metric not in LOWER_IS_BETTER

    @property
    def unit(self) -> str:
        return "%" if self.metric == "success" else ""

    def cell(self, row: tuple[Any, ...], column: tuple[Any, ...]) -> Cell | None:
        return self.cells.get((row, column))

    def column_label(self, column: tuple[Any, ...]) -> str:
        return label_of(column) or self.metric

    def title(self) -> str:
        what = f"{self.metric} ({self.unit})" if self.unit else self.metric
        how = (
            "pooled over all episodes"
            if self.pooled
            else "mean ± sample std over training seeds of per-checkpoint means over "
            "evaluation seeds"
        )
        narrowed = ", ".join(
            f"{k}={v[0] if len(v) == 1 else list(v)}" for k, v in self.filters.items()
        )
        return f"{what}, {how}" + (f"; {narrowed}" if narrowed else "")


def _sort_key(value: tuple[Any, ...]) -> tuple[Any, ...]:
    return tuple((v is None, type(v).__name__, v if v is not None else 0) for v in value)


def table(
    q: Records,
    rows: tuple[str, ...],
    columns: tuple[str, ...],
    *,
    metric: str = "success",
    pooled: bool = False,
    pool_protocols: bool = False,
) -> Table:
    """The paper's table: cells per (row, column) as in `aggregate`; `pooled` shows the success
    over all episodes instead (no spread: the episodes of one run are not independent).

    Macro is computed per training seed (the mean over columns of that seed's values, over the
    seeds every column has), then the mean and sample std of those: the spread of a run's
    average, not an average of spreads. It and worst are shown only for rows with every
    column; worst is the column with the lowest mean (highest where lower is better).

    A measurement condition the axes determine may differ between cells (architecture
    between tasks); where it differs between the columns of a row, macro and worst span
    several conditions and the table's notes name them and which column has which."""
    overlap = set(rows) & set(columns)
    if overlap:
        raise ResultsError(f"axis {sorted(overlap)} is both a row and a column axis")
    agg = aggregate(q, (*rows, *columns), metric, pool_protocols=pool_protocols)
    by_key = agg.cells()
    n = len(rows)
    cells = {(k[:n], k[n:]): c for k, c in by_key.items()}
    if pooled:
        cells = {
            k: Cell(c.pooled, None, c.seeds, c.values, c.episodes, c.pooled)
            for k, c in cells.items()
        }
    row_keys = sorted({k[0] for k in cells}, key=_sort_key)
    col_keys = sorted({k[1] for k in cells}, key=_sort_key)
    macro: dict[tuple[Any, ...], Cell] = {}
    worst: dict[tuple[Any, ...], Cell] = {}
    worst_col: dict[tuple[Any, ...], tuple[Any, ...]] = {}
    lower = metric in LOWER_IS_BETTER
    for r in row_keys:
        present = [cells.get((r, c)) for c in col_keys]
        if not col_keys or any(p is None or p.mean is None for p in present):
            continue
        full = [p for p in present if p is not None]
        macro_cell = _macro(full, pooled)
        if macro_cell is not None:
            macro[r] = macro_cell
        pick = max if lower else min
        idx = pick(range(len(full)), key=lambda i: full[i].mean)  # type: ignore[arg-type, return-value]
        worst[r], worst_col[r] = full[idx], col_keys[idx]
    shown = [r for r in row_keys if r in worst]
    notes = _spanning_notes(agg.spanning, shown, col_keys)
    return Table(
        metric, rows, columns, row_keys, col_keys, cells, macro, worst, worst_col,
        agg.warnings, q.filters, pooled, q.source, notes,
    )  # fmt: skip


def _spanning_notes(
    spanning: dict[str, dict[tuple[Any, ...], Any]],
    rows: list[tuple[Any, ...]],
    columns: list[tuple[Any, ...]],
) -> list[str]:
    """One note per condition that differs between the columns macro and worst span: each
    value and its columns; rows that differ in how say which row they are about."""
    notes: list[str] = []
    for col, by_key in spanning.items():
        texts: dict[str, list[str]] = {}
        for r in rows:
            where: dict[str, list[str]] = {}
            for c in columns:
                value = by_key.get((*r, *c))
                if value is not None:
                    where.setdefault(text_of(value), []).append(label_of(c))
            if len(where) > 1:
                parts = "; ".join(f"{v} ({', '.join(cs)})" for v, cs in where.items())
                texts.setdefault(parts, []).append(label_of(r) or "all records")
        for parts, labels in texts.items():
            whose = "" if len(texts) == 1 else f"{', '.join(labels)}: "
            notes.append(f"{whose}macro and worst span columns of different {col}: {parts}")
    return notes


def _macro(cells: list[Cell], pooled: bool) -> Cell | None:
    """Per-seed averages over the columns, then their mean and sample std."""
    if pooled:
        vals = [c.mean for c in cells if c.mean is not None]
        return Cell(statistics.fmean(vals), None, (), (), sum(c.episodes for c in cells))
    per_col = [dict(zip(c.seeds, c.values, strict=True)) for c in cells]
    common = set(per_col[0]).intersection(*per_col[1:])
    seeds = sorted(s for s in common if all(d[s] is not None for d in per_col))
    if not seeds:
        return None
    seed_means = [statistics.fmean(d[s] for d in per_col) for s in seeds]  # type: ignore[misc]
    std = sample_std(seed_means) if len(seed_means) > 1 else None
    episodes = sum(c.episodes for c in cells)
    return Cell(statistics.fmean(seed_means), std, tuple(seeds), tuple(seed_means), episodes)
