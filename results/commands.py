"""The `intact results` commands: tables, paired tests, correlations, plots, reports and the
training diagnostics, from per-episode records.

The analysis room knows records, not matrices: when SOURCE is a matrix YAML, the records
and training cells come from a `MatrixSource` the console script hands in (the
orchestrator's), so this module imports nothing from the other rooms. Bad input raises
`typer.BadParameter` or `ResultsError`; the console script turns both into one line on stderr
and exit code 2. The renderers, plots, report and diagnostics are imported by the commands
that use them, so rich and matplotlib stay out of every other command's start-up; the query
layer (DuckDB, Arrow) is imported the same way, so `intact --help` builds these commands
without it."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Protocol

import typer

from results import ResultsError
from results.columns import OFFICIAL, PAIR_SOURCE_DEFAULT, PROTOCOL
from results.reliable import REPS, STATS
from results.stats import holm

if TYPE_CHECKING:
    from results.query import Results

MACHINE_FORMATS = ("csv", "json", "latex", "html")


class MatrixRecords(Protocol):
    """A matrix's records as the orchestrator finds them in its store: what `results.load`
    reads (Parquet files or an Arrow table), how a report names them, and where its report
    goes by default. `sources` is empty, with `empty_reason`, before any evaluation lands.
    `jobs`, when not None, are the evaluation ids to keep: compacted parts may hold other
    matrices' rows too."""

    sources: Sequence[str] | Any
    name: str
    about: list[str]
    report_dir: Path
    empty_reason: str
    jobs: Collection[str] | None
    audit: Path | None  # the store's latest `intact audit` JSON, for the report
    decide: dict[str, Any] | None  # a decide: matrix's log of looks (`orchestrator.decide`)


class MatrixSource(Protocol):
    """What the analysis needs of a matrix; the orchestrator provides it."""

    def records(self, matrix: Path, store: str | None) -> MatrixRecords: ...

    def cells(self, matrix: Path, store: str | None) -> list[tuple[str, int, Path]]:
        """(objective, training seed, metrics file) of every training cell."""
        ...

    def rows(self, matrix: Path, store: str | None, kind: str) -> Any:
        """This matrix's rows of a registered checkpoint kind (`analyze`), an Arrow table."""
        ...

    def store_records(self, uri: str) -> MatrixRecords:
        """Every evaluation record of a store given by URI (`s3://bucket/prefix`), which
        the results room cannot list itself."""
        ...

    def decide_ask(self, matrix: Path) -> dict[str, Any] | None:
        """A `decide:` matrix's comparisons, rungs and alpha at its last look (None for a
        matrix without `decide:`)."""
        ...


# a string, not a Path: a store may be a URI (s3://bucket/prefix), which Path would mangle
StoreOpt = Annotated[
    str | None,
    typer.Option(help="Store directory or s3:// URI (default: the matrix's)."),
]
# a string, as the store option: a store's URI is a source too, and Path would mangle it
SourceArg = Annotated[
    str,
    typer.Argument(
        help="A matrix YAML (its records in its store), or records from anywhere: a store "
        "(a folder or an s3:// URI), a directory of Parquet files (hive partitions too), a "
        ".parquet or .csv file."
    ),
]


def source_of(text: str | Path) -> Path | str:
    """A SOURCE as given: a URI stays a string (`s3://bucket/prefix`), anything else is a
    path."""
    return text if isinstance(text, str) and "://" in text else Path(text)


def source_name(source: Path | str) -> str:
    """What a report calls its source: a matrix's stem, a folder's or a URI's last part."""
    if isinstance(source, str):
        return source.rstrip("/").rsplit("/", 1)[-1]
    return source.stem if is_matrix(source) else source.name


FilterOpt = Annotated[
    list[str] | None,
    typer.Option("--filter", "-f", help="KEY=VALUE[,VALUE...]; repeat for several columns."),
]
FormatOpt = Annotated[str, typer.Option(help="text, markdown, csv, json, latex or html.")]
PoolOpt = Annotated[
    bool,
    typer.Option(
        "--pool",
        "--pool-protocols",
        help=f"Pool every measurement condition ({', '.join(PROTOCOL)}); never done unless asked.",
    ),
]


def is_matrix(path: Path | str) -> bool:
    return isinstance(path, Path) and path.suffix.lower() in (".yaml", ".yml")


@dataclass
class Loaded:
    """Records ready to query, with the lines a report says about them; `results` is None
    (with `empty_reason`) for a matrix that has no records yet."""

    results: Results | None
    about: list[str]
    report_dir: Path
    empty_reason: str = ""
    audit: Path | None = None  # the latest determinism audit of the records' store
    decide: dict[str, Any] | None = None  # a decide: matrix's log of looks


def load_source(source: Path | str, store: str | None, matrices: MatrixSource) -> Loaded:
    """A matrix's records from its store, a store's by URI, or any records file or
    directory, checked (`Results.check`: every problem at once)."""
    from results import load

    source = source_of(source)
    if isinstance(source, str) or is_matrix(source):
        if isinstance(source, str) and store is not None:
            raise typer.BadParameter(
                "--store: only with a matrix YAML; give the store itself as SOURCE"
            )
        recs = (
            matrices.store_records(source)
            if isinstance(source, str)
            else matrices.records(source, store)
        )
        if not recs.sources:
            return Loaded(None, recs.about, recs.report_dir, recs.empty_reason)
        records = load(recs.sources, name=recs.name, jobs=recs.jobs)
        got = Loaded(
            records,
            recs.about,
            recs.report_dir,
            audit=getattr(recs, "audit", None),
            decide=getattr(recs, "decide", None),
        )
    elif store is not None:
        raise typer.BadParameter(
            "--store: only with a matrix YAML; give the store itself as SOURCE"
        )
    else:
        audit = latest_audit(source / "audit") if source.is_dir() else None
        got = Loaded(load(source), [f"records `{source}`"], Path("report"), audit=audit)
    assert got.results is not None
    problems = got.results.check()
    if problems:
        raise ResultsError("\n".join(problems))
    return got


def latest_audit(folder: Path) -> Path | None:
    """The newest `audit-*.json` that `intact audit` wrote in a store's `audit/` folder (read
    here as plain files: the analysis room does not import the orchestrator)."""
    if not folder.is_dir():
        return None
    found = sorted(folder.glob("audit-*.json"), key=lambda p: (p.stat().st_mtime_ns, p.name))
    return found[-1] if found else None


def read_audit(path: Path | None) -> dict[str, Any] | None:
    """An audit file's contents; one that does not parse is reported in the report, not
    raised (a damaged audit must not stop the report of the records)."""
    import json

    if path is None:
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return {"path": str(path), "unreadable": f"{type(exc).__name__}: {exc}"}
    if not isinstance(doc, dict):
        return {"path": str(path), "unreadable": "not a JSON object"}
    return {**doc, "path": str(path)}


def assignments(option: str, items: list[str] | None) -> dict[str, list[str]]:
    """`KEY=VALUE[,VALUE...]` per item (the value may itself hold `=`, as JSON does)."""
    out: dict[str, list[str]] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value:
            raise typer.BadParameter(f"{option}: expected KEY=VALUE[,VALUE...], got {item!r}")
        out[key.strip()] = value.split(",")
    return out


def one_each(option: str, items: list[str] | None) -> dict[str, str]:
    """A condition of a paired test: one value per column (--a planner=direct)."""
    conds = assignments(option, items)
    if not conds or any(len(v) != 1 for v in conds.values()):
        raise typer.BadParameter(
            f"{option}: expected KEY=VALUE with one value per key, got {items!r}"
        )
    return {k: v[0] for k, v in conds.items()}


def axes(text: str) -> tuple[str, ...]:
    return tuple(a.strip() for a in text.split(",") if a.strip())


def check_format(fmt: str, allowed: Sequence[str] | None = None) -> None:
    from results.render import FORMATS

    allowed = tuple(allowed or FORMATS)
    if fmt not in allowed:
        raise typer.BadParameter(f"--format: unknown {fmt!r}; allowed: {', '.join(allowed)}")


def emit(text: str, warnings: list[str], fmt: str, notes: Sequence[str] = ()) -> None:
    """Rendered output on stdout; for the machine formats the notes and warnings go to
    stderr so the output stays parseable (text and Markdown carry them under the table)."""
    typer.echo(text, nl=False)
    if fmt in MACHINE_FORMATS:
        for n in notes:
            typer.echo(f"note: {n}", err=True)
        for w in warnings:
            typer.echo(f"warning: {w}", err=True)


def print_tables(
    q: Results,
    fmt: str,
    rows: tuple[str, ...] = ("objective", "planner"),
    columns: tuple[str, ...] = ("task",),
    metric: str = "success",
    pooled: bool = False,
    pool_protocols: bool = False,
) -> None:
    """One table per measurement condition (architecture, protocol, evaluator version, pair
    source, planning history) unless it is an axis, filtered or explicitly pooled: scores of
    different measurement conditions are never pooled. One that the table's axes determine
    (architecture by task) may differ between cells and stays in one table, whose notes say
    which columns macro and worst span (`results.aggregate.table`)."""
    from results.aggregate import kept_apart
    from results.render import render

    split = [] if pool_protocols else kept_apart(q, (*rows, *columns))
    parts = q.partitions(*[c for c in split if c not in q.filters])
    for values, part in parts:
        t = part.table(rows, columns, metric=metric, pooled=pooled, pool_protocols=pool_protocols)
        if values and (len(parts) > 1 or not _official(values)):
            title = ", ".join(f"{k} {v}" for k, v in values.items())
            typer.echo(title if fmt in ("text", "markdown") else f"# {title}")
        emit(render(t, fmt), t.warnings, fmt, t.notes)


def print_reliable(
    q: Results,
    fmt: str,
    stat: str,
    rows: tuple[str, ...],
    columns: tuple[str, ...],
    reps: int,
    seed: int,
    pool_protocols: bool,
) -> None:
    """`print_tables` for a reliable aggregate: one table per measurement condition."""
    from results.aggregate import kept_apart
    from results.render import render

    split = [] if pool_protocols else kept_apart(q, (*rows, *columns))
    parts = q.partitions(*[c for c in split if c not in q.filters])
    for values, part in parts:
        t = part.reliable(stat, rows, columns, reps=reps, seed=seed,
                          pool_protocols=pool_protocols)  # fmt: skip
        if values and (len(parts) > 1 or not _official(values)):
            title = ", ".join(f"{k} {v}" for k, v in values.items())
            typer.echo(title if fmt in ("text", "markdown") else f"# {title}")
        emit(render(t, fmt), t.warnings, fmt, t.notes)


def _official(values: dict[str, Any]) -> bool:
    """Whether a table's measurement conditions are the paper's (official protocol, pairs
    from every episode), so that a lone table needs no title saying them."""
    pair_source = values.get("pair_source", PAIR_SOURCE_DEFAULT)
    return values.get("protocol") == OFFICIAL and pair_source in (PAIR_SOURCE_DEFAULT, None)


def matrix_table(matrices: MatrixSource, matrix: Path, store: str | None) -> None:
    """The success table a matrix run ends with (the one `intact results table` prints)."""
    got = load_source(matrix, store, matrices)
    if got.results is None:
        typer.echo(got.empty_reason)
        return
    print_tables(got.results, "text")


def confirm_table(
    matrices: MatrixSource, matrix: Path, store: str | None, names: list[str], planner: str
) -> None:
    """A search's confirmation: each candidate against `default` on matched test episodes
    (exact McNemar, paired difference with its cluster-bootstrap CI), the p-values adjusted
    across the candidates by Holm's method."""
    got = load_source(matrix, store, matrices)
    if got.results is None:
        typer.echo(got.empty_reason)
        return
    q = got.results.filter({"planner": planner})
    # the planner named on both sides: a candidate's planner parameters differ from the
    # default's by design (`DEPENDENT`), so they are compared, not required to be equal
    pairs = [q.compare({"objective": n, "planner": planner},
                       {"objective": "default", "planner": planner}) for n in names]  # fmt: skip
    adjusted = holm([p.p_value for p in pairs])
    typer.echo(f"{'candidate':<14} {'success':>8} {'default':>8} {'diff [95% CI]':>24} "
               f"{'a/b only':>9} {'McNemar p':>10} {'Holm p':>8}")  # fmt: skip
    for n, p, h in zip(names, pairs, adjusted, strict=True):
        ci = f"{p.diff:+.2f} [{p.ci[0]:+.2f}, {p.ci[1]:+.2f}]"  # percentage points
        typer.echo(f"{n:<14} {p.success_a:>8.2f} {p.success_b:>8.2f} {ci:>24} "
                   f"{f'{p.a_only}/{p.b_only}':>9} {p.p_value:>10.3g} {h:>8.3g}")  # fmt: skip


# -- the commands: `build` registers them; each finds the matrices as its context's `obj` --


def matrices_of(ctx: typer.Context) -> MatrixSource:
    """The `MatrixSource` that `build` was given (typer hands it down as `ctx.obj`)."""
    matrices: MatrixSource = ctx.obj
    return matrices


def loaded_or_exit(ctx: typer.Context, source: str, store: str | None, empty_code: int) -> Loaded:
    """SOURCE's records, checked; a matrix without records yet says so and exits."""
    got = load_source(source, store, matrices_of(ctx))
    if got.results is None:
        typer.echo(got.empty_reason)
        raise typer.Exit(empty_code)
    return got


def records_or_exit(ctx: typer.Context, source: str, store: str | None, empty_code: int) -> Results:
    """SOURCE's records alone (`loaded_or_exit`)."""
    got = loaded_or_exit(ctx, source, store, empty_code)
    assert got.results is not None
    return got.results


def table_command(
    ctx: typer.Context,
    source: SourceArg,
    store: StoreOpt = None,
    format: FormatOpt = "text",
    protocol: Annotated[
        str | None, typer.Option(help="Only this protocol (default: one table per protocol).")
    ] = None,
    rows: Annotated[str, typer.Option(help="Row axes, comma-separated.")] = "objective,planner",
    columns: Annotated[str, typer.Option(help="Column axes, comma-separated.")] = "task",
    metric: Annotated[str, typer.Option(help="A record column: success, planning_ms, ...")] = (
        "success"
    ),
    filter: FilterOpt = None,
    pooled: Annotated[bool, typer.Option(help="Success pooled over all episodes.")] = False,
    pool_protocols: PoolOpt = False,
    stat: Annotated[
        str,
        typer.Option(
            help="seeds: the reporting contract (per cell mean ± std over training seeds); "
            "iqm, mean, median or optimality_gap: one aggregate per row over its training "
            "runs x columns (tasks) with a stratified bootstrap CI (Agarwal et al. 2021)."
        ),
    ] = "seeds",
    reps: Annotated[int, typer.Option(help="--stat: bootstrap resamples.")] = REPS,
    seed: Annotated[int, typer.Option(help="--stat: bootstrap seed.")] = 0,
) -> None:
    """A table of the reporting contract: per cell the mean ± sample std over training
    seeds of per-checkpoint means over evaluation seeds; macro and worst over the
    columns; `--` for a missing cell; warnings for groups missing seeds or episodes.
    With --stat iqm|mean|median|optimality_gap: per row one aggregate over its runs x
    columns and its stratified bootstrap CI."""
    check_format(format)
    if stat != "seeds" and stat not in STATS:
        raise typer.BadParameter(f"--stat: unknown {stat!r}; allowed: seeds, {', '.join(STATS)}")
    if stat != "seeds" and (pooled or metric != "success"):
        raise typer.BadParameter(f"--stat {stat}: defined on success per run; drop --pooled "
                                 "and --metric")  # fmt: skip
    if reps < 1:
        raise typer.BadParameter(f"--reps: must be >= 1, got {reps}")
    conds = assignments("--filter", filter)
    q = records_or_exit(ctx, source, store, empty_code=0).filter(conds)
    if protocol is not None:
        q = q.filter(protocol=protocol)
    if stat == "seeds":
        print_tables(q, format, axes(rows), axes(columns), metric, pooled, pool_protocols)
    else:
        print_reliable(q, format, stat, axes(rows), axes(columns), reps, seed, pool_protocols)


def compare_command(
    ctx: typer.Context,
    source: SourceArg,
    a: Annotated[list[str], typer.Option("--a", help="Condition a: KEY=VALUE (repeatable).")],
    b: Annotated[list[str], typer.Option("--b", help="Condition b: KEY=VALUE (repeatable).")],
    store: StoreOpt = None,
    filter: FilterOpt = None,
    format: FormatOpt = "text",
    within: Annotated[
        str, typer.Option(help="Pair within these columns and pool over them.")
    ] = "task",
    boot: Annotated[int, typer.Option(help="Cluster-bootstrap resamples.")] = 10_000,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    pool_protocols: PoolOpt = False,
    stat: Annotated[
        str,
        typer.Option(
            help="paired: exact McNemar on matched episodes and the paired difference; "
            "probability_of_improvement: P(a run of a beats a run of b on a task), averaged "
            "over the tasks, with a stratified bootstrap CI (--boot resamples)."
        ),
    ] = "paired",
) -> None:
    """Paired comparison on matched episodes (task, training seed, evaluation seed,
    episode): exact McNemar with the counts of each flip, and the paired difference in
    success with a cluster-bootstrap CI over training runs. Example: --a planner=direct
    --b planner=pure_cem --filter objective=goal_intact. --stat probability_of_improvement
    compares the runs instead (Agarwal et al. 2021)."""
    from results.render import render

    check_format(format)
    cond_a, cond_b = one_each("--a", a), one_each("--b", b)
    stats = ("paired", "probability_of_improvement")
    if stat not in stats:
        raise typer.BadParameter(f"--stat: unknown {stat!r}; allowed: {', '.join(stats)}")
    if boot < 0 or (stat != "paired" and boot < 1):
        least = 0 if stat == "paired" else 1
        raise typer.BadParameter(f"--boot: must be >= {least}, got {boot}")
    conds = assignments("--filter", filter)
    q = records_or_exit(ctx, source, store, empty_code=1).filter(conds)
    if stat == "probability_of_improvement":
        imp = q.improvement(cond_a, cond_b, within=axes(within), reps=boot, seed=seed,
                            pool_protocols=pool_protocols)  # fmt: skip
        emit(render(imp, format), imp.warnings, format)
        return
    p = q.compare(
        cond_a, cond_b, within=axes(within), boot=boot, seed=seed, pool_protocols=pool_protocols
    )
    emit(render(p, format), p.warnings, format)


# The correlation estimators: the paper's exploratory task-centred one (the default) and its
# headline pooled checkpoint-level one.
ESTIMATORS: tuple[str, ...] = ("task-centred", "pooled")


EstimatorOpt = Annotated[
    str,
    typer.Option(
        help="task-centred: the paper's exploratory (checkpoint, task) estimator; pooled: "
        "its headline one, one point per checkpoint averaging the tasks equally, "
        "run-cluster bootstrap CIs."
    ),
]
CohortOpt = Annotated[
    str | None,
    typer.Option(
        help="pooled: headline (the default; the checkpoints the analyze kind marks as "
        "the paper's cohort) or all."
    ),
]
MissingTasksOpt = Annotated[
    str, typer.Option(help="pooled: refuse a checkpoint lacking a task, or drop it (listed).")
]


def correlate_command(
    ctx: typer.Context,
    source: SourceArg,
    metric: Annotated[
        str,
        typer.Option(help="Per-checkpoint metric: a record column, or a column of --metrics."),
    ],
    target: Annotated[str, typer.Option(help="What it is correlated with.")] = "success",
    store: StoreOpt = None,
    metrics: Annotated[
        Path | None,
        typer.Option(
            help="A per-checkpoint table (Parquet/CSV) holding METRIC, or the name of a "
            "checkpoint kind whose rows the matrix's store holds (analyze: METRIC is "
            "family.metric, e.g. geometry.effective_rank)."
        ),
    ] = None,
    center: Annotated[str, typer.Option(help="Centre within these groups.")] = "task",
    leave_out: Annotated[
        str | None, typer.Option(help="Also recompute leaving out each value of this column.")
    ] = None,
    filter: FilterOpt = None,
    format: FormatOpt = "text",
    boot: Annotated[int, typer.Option(help="Bootstrap resamples.")] = 2_000,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    cluster: Annotated[
        str,
        typer.Option(
            help="Resample whole runs named by these columns (objective,train_seed) "
            "instead of points."
        ),
    ] = "",
    plot: Annotated[Path | None, typer.Option(help="Also write the scatter (PNG + PDF).")] = None,
    estimator: EstimatorOpt = "task-centred",
    cohort: CohortOpt = None,
    missing_tasks: MissingTasksOpt = "refuse",
) -> None:
    """Pearson and Spearman correlation of a per-checkpoint metric with success. The
    default, exploratory estimator centres within tasks, with stratified (or run-cluster)
    bootstrap CIs, an optional leave-one-group-out, and the partial correlation
    controlling epoch (and cohort); `--estimator pooled` is the paper's headline one."""
    from results.plots import scatter
    from results.render import render

    check_format(format)
    if estimator not in ESTIMATORS:
        raise typer.BadParameter(
            f"--estimator: unknown {estimator!r}; allowed: {', '.join(ESTIMATORS)}"
        )
    conds = assignments("--filter", filter)
    q = records_or_exit(ctx, source, store, empty_code=1)
    side: Any = metrics
    if metrics is not None and not metrics.exists() and is_matrix(source_of(source)):
        from results.correlate import per_checkpoint

        rows = matrices_of(ctx).rows(Path(source), store, str(metrics))
        side = per_checkpoint(rows, str(metrics))
    if estimator == "pooled":
        from results.pooled import pooled

        for flag, given in (("--center", center != "task"), ("--cluster", bool(cluster)),
                            ("--plot", plot is not None)):  # fmt: skip
            if given:
                raise typer.BadParameter(f"{flag}: belongs to the task-centred estimator")
        p = pooled(
            q.filter(conds), metric, target, metrics=side, cohort=cohort or "headline",
            missing=missing_tasks, leave_out=leave_out, boot=boot, seed=seed,
        )  # fmt: skip
        emit(render(p, format), [f"left out checkpoint {d}" for d in p.dropped], format)
        return
    if cohort not in (None, "all"):
        raise typer.BadParameter(f"--cohort {cohort}: a cohort belongs to --estimator pooled")
    c = q.filter(conds).correlate(
        metric, target, center=axes(center), leave_out=leave_out,
        metrics=side, boot=boot, seed=seed, cluster=axes(cluster),
    )  # fmt: skip
    emit(render(c, format), [], format)
    if plot is not None:
        for path in scatter(c, plot):
            typer.echo(f"wrote {path}", err=True)


def analysis_command(
    ctx: typer.Context,
    source: Annotated[Path, typer.Argument(help="A matrix YAML with an `analyze:` block.")],
    store: StoreOpt = None,
    metric: Annotated[
        str | None,
        typer.Option(help="family.metric names, comma-separated (default: the paper's)."),
    ] = None,
    epoch: Annotated[
        int | None, typer.Option(help="This epoch (default: each cell's last analysed).")
    ] = None,
    format: FormatOpt = "text",
) -> None:
    """The matrix's mechanism analyses (`analyze` rows) as a table: per objective and
    metric, per task, mean ± sample std over training seeds."""
    from results.analysis import DEFAULT_METRICS, analysis_table
    from results.render import render

    check_format(format)
    if not is_matrix(source):
        raise typer.BadParameter(f"SOURCE: {source} is not a matrix YAML")
    wanted = axes(metric) if metric else DEFAULT_METRICS
    rows = matrices_of(ctx).rows(source, store, "analyze")
    if rows.num_rows == 0:
        typer.echo("no analysis rows for this matrix yet: run it (`intact run`) first")
        raise typer.Exit(1)
    emit(render(analysis_table(rows, wanted, epoch), format), [], format)


def plot_command(
    ctx: typer.Context,
    source: SourceArg,
    kind: Annotated[str, typer.Argument(help="bars, heatmap, epochs, scatter or profile.")],
    out: Annotated[Path, typer.Option(help="Output path without suffix (writes .png and .pdf).")],
    store: StoreOpt = None,
    rows: Annotated[str, typer.Option(help="Row axes (bars, heatmap); series (epochs).")] = (
        "objective,planner"
    ),
    columns: Annotated[str, typer.Option(help="Column axes; panels for epochs.")] = "task",
    metric: Annotated[str, typer.Option(help="The metric (scatter: the correlated one).")] = (
        "success"
    ),
    center: Annotated[str, typer.Option(help="scatter: centre within these groups.")] = "task",
    filter: FilterOpt = None,
) -> None:
    """One figure as PNG and PDF: grouped bars with std error bars per task, a row x
    task heatmap, success against epoch, a metric against success with its
    correlation, or performance profiles (per row, the fraction of run x task scores
    above each success threshold, with stratified bootstrap 95% bands)."""
    from results import plots

    kinds = ("bars", "heatmap", "epochs", "scatter", "profile")
    if kind not in kinds:
        raise typer.BadParameter(f"KIND: unknown {kind!r}; allowed: {', '.join(kinds)}")
    conds = assignments("--filter", filter)
    q = records_or_exit(ctx, source, store, empty_code=1).filter(conds)
    r, c = axes(rows), axes(columns)
    if kind == "profile":
        files = plots.profiles(q.table(r, c), out)
    elif kind == "scatter":
        files = plots.scatter(q.correlate(metric, center=axes(center)), out)
    elif kind == "epochs":
        files = plots.epochs(q, out, series=r, facet=c, metric=metric)
    else:
        t = q.table(r, c, metric=metric)
        files = (plots.bars if kind == "bars" else plots.heatmap)(t, out)
    for path in files:
        typer.echo(f"wrote {path}")


def report_command(
    ctx: typer.Context,
    source: SourceArg,
    store: StoreOpt = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Output folder (default: <store>/report; ./report/<matrix> for a bucket)."
        ),
    ] = None,
    title: Annotated[str | None, typer.Option(help="The report's title.")] = None,
    filter: FilterOpt = None,
) -> None:
    """One Markdown and HTML report with every table, paired test and plot of the
    records, the fingerprints they rest on (code version, checkpoint, dataset and
    manifest hashes) and the incomplete groups."""
    from results.report import write_report

    conds = assignments("--filter", filter)
    got = loaded_or_exit(ctx, source, store, empty_code=1)
    assert got.results is not None
    name = source_name(source_of(source))
    files = write_report(
        got.results.filter(conds),
        out or got.report_dir,
        title=title or f"Results: {name}",
        about=got.about,
        audit=read_audit(got.audit),
        decide=got.decide,
    )
    typer.echo(f"wrote {files.markdown}, {files.html} and {len(files.figures)} figure files")


def diagnostics_command(
    ctx: typer.Context,
    matrix: Annotated[Path, typer.Argument(help="The matrix YAML file.")],
    store: StoreOpt = None,
    epoch: Annotated[
        int | None, typer.Option(help="This epoch (default: each cell's last).")
    ] = None,
    format: Annotated[str, typer.Option(help="text, markdown, csv, json or latex.")] = "text",
) -> None:
    """The training cells' sharing diagnostics (table `actor_sharing_diagnostics`):
    shared fraction, gradient cosine, shuffle-goal MAE, consistency MSE and both
    likelihoods."""
    from results.training import CellMetrics, render_diagnostics

    check_format(format, ("text", "markdown", "csv", "json", "latex"))
    found = matrices_of(ctx).cells(matrix, store)
    cells = [CellMetrics(obj, seed, path) for obj, seed, path in found]
    text, warnings = render_diagnostics(cells, format, epoch)
    emit(text, warnings, format)
    if format in ("text", "markdown"):
        for w in warnings:
            typer.echo(f"warning: {w}")


def build(matrices: MatrixSource) -> typer.Typer:
    """The `results` command group, reading matrices through `matrices`: typer gives it to
    every command as its context's `obj`, so the commands are plain functions."""
    app = typer.Typer(
        no_args_is_help=True,
        help="Tables, paired tests, correlations, plots and reports from per-episode records.",
        context_settings={"obj": matrices},
    )
    app.command("table")(table_command)
    app.command("compare")(compare_command)
    app.command("mcnemar", help="Same as `compare` (exact McNemar on matched episodes).")(
        compare_command
    )
    app.command("correlate")(correlate_command)
    app.command("analysis")(analysis_command)
    app.command("plot")(plot_command)
    app.command("report")(report_command)
    app.command("diagnostics")(diagnostics_command)
    app.command("decide")(decide_command)
    return app


__all__ = [
    "MatrixRecords",
    "MatrixSource",
    "ResultsError",
    "build",
    "confirm_table",
    "load_source",
    "matrix_table",
    "print_tables",
]


def power_table(matrices: MatrixSource, matrix: Path, store: str | None, ask: Any) -> None:
    """`intact plan MATRIX --power P`: the pilot (the matrix's records, another source, or a
    stated effect), the cheapest design per number of training seeds, the matrix's own
    design beside them (`results.power`)."""
    from results.paired import run_counts
    from results.power import Design, pilot_model, plan_power, power, stated_model

    if not 0.0 < ask.target < 1.0 or not 0.0 < ask.alpha < 1.0:
        raise typer.BadParameter(f"--power {ask.target} and --alpha {ask.alpha}: in (0, 1)")
    if ask.effect is not None:
        strata = [ask.filters["task"]] if "task" in ask.filters else list(ask.tasks)
        model = stated_model(ask.effect, ask.success, strata)
    else:
        source = ask.pilot if ask.pilot is not None else matrix
        got = load_source(source, store if ask.pilot is None else None, matrices)
        if got.results is None:
            raise ResultsError(
                f"{source}: {got.empty_reason}; give a pilot (--pilot SOURCE) or a stated "
                "effect (--effect POINTS --success PERCENT)"
            )
        q = got.results.filter({k: [v] for k, v in ask.filters.items()})
        counts = run_counts(q, ask.a, ask.b)
        model = pilot_model(counts, f"pilot: {source}, {sum(len(r) for r in counts.values())} "
                            f"runs over {len(counts)} strata")  # fmt: skip
    n_train, n_eval, episodes = ask.declared
    # two training seeds at least: a spread over runs needs two (the tables' std, the CIs)
    seeds = list(range(min(2, n_train), max(2 * n_train, n_train + 3) + 1))
    plan = plan_power(model, alpha=ask.alpha, target=ask.target, train_seeds=seeds,
                      eval_seeds=n_eval, cost=ask.core_h, sims=ask.sims, seed=ask.seed)  # fmt: skip
    declared = Design(n_train, n_eval, episodes)
    p_declared = power(model, declared, ask.alpha, ask.sims, ask.seed)
    name = lambda c: ",".join(f"{k}={v}" for k, v in c.items())  # noqa: E731
    typer.echo(
        f"power of the exact McNemar test of {name(ask.a)} against {name(ask.b)} at alpha "
        f"{ask.alpha:g}, target {ask.target:g}; {model.source}; effect a - b "
        f"{model.effect:+.2f} points over {len(model.strata)} strata; {ask.sims:,} simulated "
        f"matrices per design (seed {ask.seed})"
    )
    header = ["training seeds", "eval seeds", "episodes", "pairs", "power", "core-h", ""]
    body = []

    def hours(h: float | None) -> str:
        return "not measured" if h is None else f"{h:.2f}"

    for o in plan.options:
        mark = "cheapest" if o is plan.best else ""
        d = o.design
        body.append([str(d.train_seeds), str(d.eval_seeds), f"{d.episodes:,}", f"{o.pairs:,}",
                     f"{o.power:.3f}", hours(o.core_h), mark])  # fmt: skip
    body.append([str(n_train), str(n_eval), f"{episodes:,}",
                 f"{declared.pairs(len(model.strata)):,}", f"{p_declared:.3f}",
                 hours(ask.core_h(declared)), "as declared"])  # fmt: skip
    from results.render import text_table

    typer.echo(text_table("", header, body, 0), nl=False)
    for note in plan.notes:
        typer.echo(f"note: {note}")


def decide_looks(
    matrices: MatrixSource, matrix: Path, store: str | None, ask: dict[str, Any]
) -> list[dict[str, Any]]:
    """After a rung of a `decide:` matrix: each comparison tested at every look so far on
    the matrix's records of the rungs up to that look (`results.sequential`), as dicts for
    the driver's log."""
    from dataclasses import asdict

    got = load_source(matrix, store, matrices)
    return [asdict(d) for d in looks_of(got.results, ask)]


def _look_counts(
    q: Results | None, c: dict[str, Any], split: tuple[list[int], list[int], list[int]]
) -> tuple[int, int, int]:
    """A comparison's matched counts at one look: the training seeds that count with every
    evaluation seed, plus the current training rung's with the evaluation seeds so far
    (disjoint runs, so their counts add)."""
    if q is None:
        return (0, 0, 0)
    full, part, seeds = split
    a, b = c["a"], c["b"]
    q = q.filter({k: [v] for k, v in c["where"].items()}) if c["where"] else q
    total = [0, 0, 0]
    parts = [q.filter({"train_seed": part, "eval_seed": seeds})]
    if full:
        parts.append(q.filter({"train_seed": full}))
    for sub in parts:
        try:
            p = sub.compare(a, b, boot=0)
        except ResultsError:  # nothing matched yet
            continue
        total = [total[0] + p.a_only, total[1] + p.b_only, total[2] + p.pairs]
    return (total[0], total[1], total[2])


def looks_of(q: Results | None, ask: dict[str, Any]) -> list[Any]:
    """The family's decisions at the looks `ask` names, from records `q`."""
    from results.sequential import family

    counts = {
        name: [_look_counts(q, c, ask["splits"][k - 1]) for k in range(1, ask["looks"] + 1)]
        for name, c in ask["comparisons"].items()
    }
    return family(counts, ask["fractions"], ask["alpha"])


def decide_command(
    ctx: typer.Context,
    matrix: Annotated[Path, typer.Argument(help="A matrix YAML with a decide: block.")],
    store: StoreOpt = None,
    records: Annotated[
        str | None,
        typer.Option(help="Replay on these records (a store, a file) instead of the matrix's."),
    ] = None,
) -> None:
    """The decide: rule replayed on finished records: per comparison the look that decided
    it (or that it stayed open), and the episodes and measured planning time a decide run
    spends against the fixed design's (every rung for every comparison)."""
    ask = matrices_of(ctx).decide_ask(matrix)
    if ask is None:
        raise typer.BadParameter(f"{matrix}: has no decide: block")
    if records is not None and store is not None:
        raise typer.BadParameter("--records or --store, not both")
    got = load_source(records if records is not None else matrix, store, matrices_of(ctx))
    if got.results is None:
        typer.echo(got.empty_reason)
        raise typer.Exit(1)
    q = got.results
    decisions = looks_of(q, ask)
    rungs: list[list[int]] = ask["rungs"]
    body = []
    for d in decisions:
        state = f"{d.winner} better" if d.decided else "open"
        body.append([d.name, state, f"{d.look}/{ask['looks']}", f"{d.p_value:.3g}",
                     f"{d.level:.3g}", f"{d.a_only} / {d.b_only} / {d.pairs}"])  # fmt: skip
    from results.render import text_table

    typer.echo(f"decide: alpha {ask['alpha']:g} over {len(decisions)} comparisons, rungs "
               f"{rungs} x training rungs {ask['train_rungs']} "
               f"({got.about[0] if got.about else ''})")  # fmt: skip
    header = ["comparison", "decision", "look", "p", "level", "a only / b only / pairs"]
    typer.echo(text_table("", header, body, 2), nl=False)
    used, fixed = _budget(q, ask, decisions)
    typer.echo(
        f"episodes: {used[0]:,} of the fixed design's {fixed[0]:,} "
        f"({100 * used[0] / max(fixed[0], 1):.1f}%); measured planning time "
        f"{used[1] / 3.6e6:.3f} of {fixed[1] / 3.6e6:.3f} core-h "
        f"({100 * used[1] / max(fixed[1], 1e-9):.1f}%)"
    )


Budget = tuple[int, float]  # episodes, planning milliseconds


def _budget(q: Results, ask: dict[str, Any], decisions: list[Any]) -> tuple[Budget, Budget]:
    """(episodes, planning ms) a decide run evaluates against the fixed design: an episode
    of a comparison's side runs if its look came while some comparison it serves was open;
    episodes no comparison names always run."""
    from results.records import quote

    look_of: dict[tuple[int, int], int] = ask["look_of"]
    last = {d.name: (d.look if d.decided else ask["looks"]) for d in decisions}
    sides = [(name, {**c["where"], **side}) for name, c in ask["comparisons"].items()
             for side in (c["a"], c["b"])]  # fmt: skip
    cols = sorted({k for _, side in sides for k in side} | {"eval_seed", "train_seed"})
    have = [c for c in cols if c in q.types]
    ms = "planning_ms" if "planning_ms" in q.types else "0"
    rows = q.fetch(f"{', '.join(quote(c) for c in have)}, count(*) AS n, sum({ms}) AS t",
                   "GROUP BY ALL")  # fmt: skip
    used_n = used_t = fixed_n = fixed_t = 0.0
    for *values, n, t in rows:
        row = dict(zip(have, values, strict=True))
        fixed_n += n
        fixed_t += t or 0.0
        mine = [name for name, side in sides
                if all(str(row.get(k)) == str(v) for k, v in side.items())]  # fmt: skip
        look = look_of.get((row.get("train_seed"), row.get("eval_seed")), 1)
        if not mine or any(last[m] >= look for m in mine):
            used_n += n
            used_t += t or 0.0
    return (int(used_n), used_t), (int(fixed_n), fixed_t)
