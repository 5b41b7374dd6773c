"""Aggregates that survive few runs: the interquartile mean, the optimality gap, the mean and
median of task means, the probability of improvement and performance profiles, each with a
stratified bootstrap confidence interval, as Agarwal et al. (2021) define them (the `rliable`
package, 1.2.0, whose `metrics` the tests use as the oracle).

A score is one training run's success rate on one task (the mean over its evaluation seeds
of per-seed success, as every table here): a matrix of runs x tasks per table row, in [0, 1].
The bootstrap is stratified by task: each replicate draws, for every task on its own, as
many runs as it has, with replacement (rliable's `StratifiedBootstrap` without task
resampling), so the interval says what another set of training seeds on the same tasks
would give. The interval is the percentile one (arch's `percentile` method: numpy's
linear percentiles of the replicates). Replicates are computed as one array per chunk, not
one call per replicate, and are drawn from a seeded numpy `Generator`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from results.errors import ResultsError

if TYPE_CHECKING:  # `results.aggregate` loads DuckDB: `intact --help` reads STATS and REPS
    from results.aggregate import Table

STATS: tuple[str, ...] = ("iqm", "mean", "median", "optimality_gap")
STAT_NAMES: dict[str, str] = {
    "iqm": "IQM",
    "mean": "mean",
    "median": "median",
    "optimality_gap": "optimality gap",
    "probability_of_improvement": "P(a > b)",
}
REPS = 50_000  # rliable's default for interval estimates
PROFILE_REPS = 2_000  # and for performance profiles
CONFIDENCE = 0.95
GAMMA = 1.0  # the optimality gap's threshold: a success rate of 100%
_CHUNK_CELLS = 4_000_000  # scores per replicate chunk (bounds memory, not the result)

Aggregate = Callable[[np.ndarray], np.ndarray]  # (reps, runs, tasks) -> (reps,)


def iqm(s: np.ndarray) -> np.ndarray:
    """The 25% trimmed mean of every run's score on every task (scipy's `trim_mean` with
    `axis=None`: int(0.25 n) scores cut from each end of the sorted n)."""
    flat = np.sort(s.reshape(s.shape[0], -1), axis=1)
    n = flat.shape[1]
    cut = int(0.25 * n)
    return flat[:, cut : n - cut].mean(axis=1)


def mean(s: np.ndarray) -> np.ndarray:
    """The mean over tasks of each task's mean over runs."""
    return s.mean(axis=1).mean(axis=1)


def median(s: np.ndarray) -> np.ndarray:
    """The median over tasks of each task's mean over runs."""
    return np.median(s.mean(axis=1), axis=1)


def optimality_gap(s: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """How far the scores fall short of `gamma` on average (scores above it count as it)."""
    return gamma - np.minimum(s, gamma).reshape(s.shape[0], -1).mean(axis=1)


AGGREGATES: dict[str, Aggregate] = {
    "iqm": iqm,
    "mean": mean,
    "median": median,
    "optimality_gap": optimality_gap,
}


def improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) averaged over tasks: per task the Mann-Whitney U of x's runs against y's over
    nx ny (a tie counts one half), for (reps, nx, tasks) and (reps, ny, tasks)."""
    gt = (x[:, :, None, :] > y[:, None, :, :]).mean(axis=(1, 2))
    eq = (x[:, :, None, :] == y[:, None, :, :]).mean(axis=(1, 2))
    return (gt + 0.5 * eq).mean(axis=1)


def stratified_indices(rng: np.random.Generator, reps: int, runs: int, tasks: int) -> np.ndarray:
    """For each replicate, task by task, `runs` run indices drawn with replacement."""
    return rng.integers(0, runs, size=(reps, runs, tasks))


def resample(scores: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Replicates (reps, runs, tasks) of `scores` (runs, tasks): column j from task j's draws."""
    return scores[idx, np.arange(scores.shape[1])]


def _chunks(reps: int, cells: int) -> list[int]:
    per = max(1, _CHUNK_CELLS // max(cells, 1))
    return [min(per, reps - i) for i in range(0, reps, per)]


def percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = (1.0 - confidence) / 2.0
    low, high = np.percentile(replicates, [100.0 * tail, 100.0 * (1.0 - tail)], axis=0)
    return float(low), float(high)


@dataclass(frozen=True)
class Estimate:
    """A point estimate and its stratified bootstrap interval, in the scores' unit."""

    point: float
    low: float
    high: float


def interval(
    scores: np.ndarray,
    stat: str | Aggregate,
    *,
    reps: int = REPS,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> Estimate:
    """`stat` of a (runs, tasks) score matrix with its stratified bootstrap interval."""
    fn = AGGREGATES[stat] if isinstance(stat, str) else stat
    s = np.asarray(scores, dtype=np.float64)
    point = float(fn(s[None])[0])
    if reps == 0:
        return Estimate(point, float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    n, m = s.shape
    reps_out = [fn(resample(s, stratified_indices(rng, k, n, m))) for k in _chunks(reps, n * m)]
    low, high = percentile_interval(np.concatenate(reps_out), confidence)
    return Estimate(point, low, high)


def improvement_interval(
    x: np.ndarray,
    y: np.ndarray,
    *,
    reps: int = REPS,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> Estimate:
    """P(X > Y) with an interval from resampling x's and y's runs independently, task by task
    (rliable's `StratifiedIndependentBootstrap`)."""
    xs, ys = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if xs.shape[1] != ys.shape[1]:
        raise ValueError(f"x has {xs.shape[1]} tasks, y {ys.shape[1]}")
    point = float(improvement(xs[None], ys[None])[0])
    if reps == 0:
        return Estimate(point, float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    (nx, m), ny = xs.shape, ys.shape[0]
    out = []
    for k in _chunks(reps, nx * ny * m):
        rx = resample(xs, stratified_indices(rng, k, nx, m))
        ry = resample(ys, stratified_indices(rng, k, ny, m))
        out.append(improvement(rx, ry))
    low, high = percentile_interval(np.concatenate(out), confidence)
    return Estimate(point, low, high)


def profile(
    scores: np.ndarray,
    taus: Sequence[float] | np.ndarray,
    *,
    reps: int = PROFILE_REPS,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The score distribution (the fraction of run x task scores above each tau) with its
    pointwise stratified bootstrap band: (profile, low, high), each shaped like `taus`."""
    s = np.asarray(scores, dtype=np.float64)
    t = np.asarray(taus, dtype=np.float64)

    def frac(r: np.ndarray) -> np.ndarray:  # (reps, runs, tasks) -> (reps, taus)
        return (r.reshape(r.shape[0], -1)[:, :, None] > t).mean(axis=1)

    point = frac(s[None])[0]
    rng = np.random.default_rng(seed)
    n, m = s.shape
    reps_out = np.concatenate(
        [frac(resample(s, stratified_indices(rng, k, n, m))) for k in _chunks(reps, n * m * t.size)]
    )
    tail = (1.0 - confidence) / 2.0
    low, high = np.percentile(reps_out, [100.0 * tail, 100.0 * (1.0 - tail)], axis=0)
    return point, low, high


# -- score matrices out of a results table ----------------------------------------------------
@dataclass(frozen=True)
class Scores:
    """One table row's runs x strata success rates in [0, 1]."""

    row: tuple[Any, ...]
    runs: tuple[Any, ...]  # training seeds
    strata: tuple[tuple[Any, ...], ...]  # the table's columns (tasks)
    matrix: np.ndarray


def scores_of(t: Table) -> list[Scores]:
    """Each row's score matrix: its training seeds x the table's columns. A row needs every
    seed on every column (the bootstrap resamples a full matrix); one that lacks some is
    refused, naming what is missing."""
    from results.aggregate import label_of

    if t.metric != "success":
        raise ResultsError(f"reliable aggregates are defined on success rates, not {t.metric!r}")
    out: list[Scores] = []
    problems: list[str] = []
    for r in t.rows:
        cells = [t.cell(r, c) for c in t.columns]
        seeds = sorted({s for c in cells if c is not None for s in c.seeds}, key=str)
        matrix = np.full((len(seeds), len(t.columns)), np.nan)
        for j, c in enumerate(cells):
            if c is None:
                continue
            for s, v in zip(c.seeds, c.values, strict=True):
                if v is not None:
                    matrix[seeds.index(s), j] = v / 100.0
        holes = [
            f"{label_of(t.columns[j])} lacks training seed {seeds[i]}"
            for i, j in zip(*np.nonzero(np.isnan(matrix)), strict=True)
        ]
        if holes or not seeds:
            what = label_of(r) or "the records"
            problems.append(f"{what}: " + ("; ".join(holes) if holes else "no runs"))
            continue
        out.append(Scores(r, tuple(seeds), tuple(t.columns), matrix))
    if problems:
        raise ResultsError(
            "reliable aggregates need every training run on every column: "
            + " | ".join(problems)
            + " (filter the incomplete rows out, or train the missing runs)"
        )
    return out


@dataclass
class ReliableTable:
    """Per row: one aggregate over its runs x strata with its stratified bootstrap interval
    (in percent of success, or points for the optimality gap)."""

    stat: str
    row_axes: tuple[str, ...]
    strata_axes: tuple[str, ...]
    rows: list[Scores]
    estimates: list[Estimate]
    reps: int
    seed: int
    confidence: float
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    filters: dict[str, tuple[Any, ...]] = field(default_factory=dict)

    @property
    def higher_is_better(self) -> bool:
        return self.stat != "optimality_gap"

    def title(self) -> str:
        strata = "/".join(self.strata_axes) or "column"
        how = (
            f"{STAT_NAMES[self.stat]} of success (%) over training runs x {strata}, "
            f"{round(self.confidence * 100)}% stratified bootstrap CI ({self.reps:,} "
            f"resamples of runs within each {strata}, seed {self.seed})"
        )
        narrowed = ", ".join(
            f"{k}={v[0] if len(v) == 1 else list(v)}" for k, v in self.filters.items()
        )
        return how + (f"; {narrowed}" if narrowed else "")


def reliable_table(
    t: Table, stat: str, *, reps: int = REPS, seed: int = 0, confidence: float = CONFIDENCE
) -> ReliableTable:
    """`stat` (one of `STATS`) for every row of `t`, its columns the strata."""
    if stat not in AGGREGATES:
        raise ResultsError(f"--stat: unknown {stat!r}; allowed: {', '.join(STATS)}")
    rows = scores_of(t)
    est = [
        _percent(interval(s.matrix, stat, reps=reps, seed=seed, confidence=confidence))
        for s in rows
    ]
    notes = [n.replace("macro and worst span", "the aggregate spans") for n in t.notes]
    return ReliableTable(
        stat, t.row_axes, t.column_axes, rows, est, reps, seed, confidence,
        list(t.warnings), notes, dict(t.filters),
    )  # fmt: skip


def _percent(e: Estimate) -> Estimate:
    return Estimate(100.0 * e.point, 100.0 * e.low, 100.0 * e.high)


@dataclass
class Improvement:
    """P(a > b) over the strata both sides have, with its interval."""

    a: dict[str, Any]
    b: dict[str, Any]
    strata_axes: tuple[str, ...]
    strata: tuple[tuple[Any, ...], ...]
    runs_a: int
    runs_b: int
    estimate: Estimate
    reps: int
    seed: int
    confidence: float
    warnings: list[str] = field(default_factory=list)


def improvement_of(
    ta: Table,
    tb: Table,
    a: dict[str, Any],
    b: dict[str, Any],
    *,
    reps: int = REPS,
    seed: int = 0,
    confidence: float = CONFIDENCE,
) -> Improvement:
    """P(a > b) from two one-row tables over the same strata (`a` and `b` label them)."""
    from results.aggregate import label_of

    sa, sb = scores_of(ta), scores_of(tb)
    for side, got in (("a", sa), ("b", sb)):
        if len(got) != 1:
            rows = [label_of(s.row) for s in got]
            raise ResultsError(
                f"--{side} selects {len(got)} rows {rows}: narrow it to one condition"
            )
    x, y = sa[0], sb[0]
    common = [c for c in x.strata if c in y.strata]
    if not common:
        raise ResultsError("a and b share no task: nothing to compare")
    warnings = [
        f"{label_of(c)} only in {side}: left out"
        for side, s in (("a", x), ("b", y))
        for c in s.strata
        if c not in common
    ]
    xi = [x.strata.index(c) for c in common]
    yi = [y.strata.index(c) for c in common]
    est = improvement_interval(
        x.matrix[:, xi], y.matrix[:, yi], reps=reps, seed=seed, confidence=confidence
    )
    return Improvement(
        a, b, ta.column_axes, tuple(common), len(x.runs), len(y.runs), est, reps, seed,
        confidence, [*ta.warnings, *tb.warnings, *warnings],
    )  # fmt: skip
