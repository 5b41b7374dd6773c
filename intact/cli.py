"""The `intact` command. The matrix commands (run, plan, status, results) arrive with the
orchestrator; today it runs the TwoRoom science spine end to end."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True)
console = Console()


@app.callback()
def main() -> None:
    """INTACT world-model experiments, reproducibly, from a laptop to a cluster."""


def _seeds(option: str, text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(s) for s in text.split(","))
    except ValueError:
        console.print(f"[red]{option}: expected comma-separated integers, got {text!r}")
        raise typer.Exit(2) from None
    if not seeds:
        console.print(f"[red]{option}: give at least one seed")
        raise typer.Exit(2)
    return seeds


@app.command()
def tworoom(
    out: Annotated[Path, typer.Option(help="Directory for data, checkpoints, records.")] = Path(
        "runs/tworoom"
    ),
    preset: Annotated[str, typer.Option(help="Model/data preset: laptop or paper.")] = "laptop",
    train_seeds: Annotated[str, typer.Option(help="Comma-separated training seeds.")] = "0,42",
    eval_seeds: Annotated[str, typer.Option(help="Comma-separated evaluation seeds.")] = "0,1,42",
    episodes: Annotated[int, typer.Option(help="Episodes per evaluation seed.")] = 50,
) -> None:
    """Generate TwoRoom data, train LeWM and goal-INTACT, evaluate Direct / CEM / random."""
    from intact.presets import PRESETS

    if preset not in PRESETS:
        console.print(f"[red]--preset: unknown preset {preset!r}; allowed: {sorted(PRESETS)}")
        raise typer.Exit(2)
    if episodes < 1:
        console.print(f"[red]--episodes: must be >= 1, got {episodes}")
        raise typer.Exit(2)
    ts, es = _seeds("--train-seeds", train_seeds), _seeds("--eval-seeds", eval_seeds)

    import torch

    from intact.spine import run_spine

    torch.set_num_threads(os.cpu_count() or 1)
    res = run_spine(
        out, preset=preset, train_seeds=ts, eval_seeds=es, episodes=episodes, log=console.print
    )
    from results.table import render, success_table

    t = success_table(res.records)
    console.print(f"TwoRoom official success (%), preset {preset}")
    console.print(render(t, "text"), highlight=False, markup=False, end="")
    for (row, task), cell in sorted(t.cells.items()):
        per_seed = ", ".join(
            f"seed {s}: {v:.2f}" for s, v in zip(cell.seeds, cell.values, strict=True)
        )
        console.print(f"  {row[0]}/{row[1]}/{task}: {per_seed}", highlight=False)
    console.print({k: round(v, 1) for k, v in res.timings.items()})


@app.command()
def data(
    task: Annotated[str, typer.Argument(help="pusht, cube, reacher or tworoom.")],
    out: Annotated[Path, typer.Option(help="Directory for the HDF5 file and manifest.")],
    preset: Annotated[str, typer.Option(help="Data settings of this preset.")] = "laptop",
    seed: Annotated[int, typer.Option(help="Data seed.")] = 0,
    episodes: Annotated[int | None, typer.Option(help="Episodes (default: preset's).")] = None,
    workers: Annotated[int, typer.Option(help="Rollout/render processes.")] = os.cpu_count() or 1,
) -> None:
    """Generate one task's expert dataset (HDF5 in the LeWM layout, manifest, SHA256SUMS)
    with a progress bar, and report the expert's own success at the goals it was given."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from intact.presets import PRESETS
    from intact.tasks import TASKS

    if task not in TASKS:
        console.print(f"[red]TASK: unknown task {task!r}; allowed: {', '.join(sorted(TASKS))}")
        raise typer.Exit(2)
    if preset not in PRESETS:
        console.print(f"[red]--preset: unknown preset {preset!r}; allowed: {sorted(PRESETS)}")
        raise typer.Exit(2)
    from intact.jobs import dataset_job

    cols = (BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress("{task.description}", *cols, console=console) as bar:
        roll = bar.add_task(f"{task} episodes", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(roll, completed=done, total=total)

        res = dataset_job(
            out,
            task=task,
            preset=preset,
            seed=seed,
            episodes=episodes,
            workers=workers,
            progress=progress,
        )
    console.print(
        f"wrote {res.dataset_path} (sha256 {res.dataset_sha256[:12]}...), {res.manifest_path}; "
        f"expert success {100 * res.expert_success:.1f}%",
        highlight=False,
    )


results_app = typer.Typer(
    no_args_is_help=True,
    help="Tables, paired tests, correlations, plots and reports from per-episode records.",
)
app.add_typer(results_app, name="results")

MatrixArg = Annotated[Path, typer.Argument(help="The matrix YAML file.")]
StoreOpt = Annotated[Path | None, typer.Option(help="Store directory (default: the matrix's).")]
SourceArg = Annotated[
    Path,
    typer.Argument(
        help="A matrix YAML (its records in its store), or records from anywhere: a store, "
        "a directory of Parquet files (hive partitions too), a .parquet or .csv file."
    ),
]
FilterOpt = Annotated[
    list[str] | None,
    typer.Option("--filter", "-f", help="KEY=VALUE[,VALUE...]; repeat for several columns."),
]
FormatOpt = Annotated[str, typer.Option(help="text, markdown, csv, json, latex or html.")]
PoolOpt = Annotated[bool, typer.Option(help="Pool different protocols (never done unless asked).")]


def _load(matrix: Path):  # noqa: ANN202 - LoadedMatrix, imported lazily
    from orchestrator.spec import MatrixError, load_matrix

    try:
        return load_matrix(matrix)
    except MatrixError as exc:
        console.print(f"[red]{exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(2) from None


@app.command()
def run(
    matrix: MatrixArg,
    store: StoreOpt = None,
    address: Annotated[
        str | None, typer.Option(help="Ray cluster address (default: the matrix's executor).")
    ] = None,
    local: Annotated[bool, typer.Option(help="Serial in-process executor, no Ray.")] = False,
    progress: Annotated[bool, typer.Option(help="Progress bars per stage with an ETA.")] = True,
) -> None:
    """Run what the store does not hold yet: on Ray (a local one on 127.0.0.1 unless an
    address is given), or serially in-process with --local. Interrupt at any time: what
    finished is kept and a re-run resumes."""
    import time

    from intact.provenance import code_identity
    from orchestrator.monitor import RunProgress
    from orchestrator.store import Store
    from orchestrator.tracking import Tracker

    loaded = _load(matrix)
    spec = loaded.spec
    st = Store(store or spec.store_path)
    if local:
        from orchestrator.local import run_matrix
    else:
        addr = address or spec.executor.ray.address
        if addr:
            os.environ["RAY_ADDRESS"] = addr  # read by orchestrator.ray_exec at import
        from orchestrator.ray_exec import run_matrix_ray as run_matrix
    prog = RunProgress(console, enabled=progress)
    tracker = Tracker(
        st.root, spec.name, uri=spec.tracking.uri, log=prog.log, enabled=spec.tracking.enabled
    )
    code = code_identity()
    t0 = time.perf_counter()
    try:
        with prog.running():
            rep = run_matrix(loaded, st, code, progress=prog, tracker=tracker)
    except KeyboardInterrupt:
        console.print(
            "[yellow]interrupted[/]: finished jobs are in the store; run the same command "
            "again to resume"
        )
        raise typer.Exit(130) from None
    console.print(
        f"ran {dict(rep.ran)}, already done {dict(rep.skipped)}, failed {len(rep.failed)}"
        f"{f', blocked {rep.blocked}' if rep.blocked else ''} "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    _print_table(loaded, st, code, "text")
    if rep.failed:
        console.print(f"failures are listed by `intact status {matrix}`")
        raise typer.Exit(1)


class _NoRecords(Exception):
    """A matrix whose store holds none of its evaluations yet (not bad input)."""


def _bad(message: str) -> typer.Exit:
    """Bad input: one line on stderr naming the option, file or column; exit code 2."""
    typer.echo(message, err=True)
    return typer.Exit(2)


def _matrix_records(loaded, st, code: str):  # noqa: ANN001, ANN202 - Results, lazily
    """This matrix's records only (a store may hold several matrices' and code versions')."""
    import pyarrow.fs as pafs

    from orchestrator.graph import expand
    from orchestrator.local import matrix_eval_ids
    from results import load

    ids = matrix_eval_ids(expand(loaded.spec, code), st, code) & st.done_evals()
    if not ids:
        other = len(st.done_evals())
        hint = (
            f" ({other} evaluation files in the store belong to other matrices or code "
            "versions: job ids include the code version, so edited code runs anew)"
            if other
            else ""
        )
        raise _NoRecords(f"no records yet for this matrix{hint}")
    if isinstance(st.fs, pafs.LocalFileSystem):
        return load([st.records_path(i) for i in sorted(ids)], name=f"{st.root}/records")
    return load(st.read_records(ids), name=f"{st.root}/records")


def _records(source: Path, store: Path | None):  # noqa: ANN202 - (Results, about, out dir)
    """A matrix's records from its store, or any records file/directory, with lines saying
    what they are for the report, and the default folder for its output."""
    from results import ResultsError, load

    if source.suffix.lower() in (".yaml", ".yml"):
        from intact.provenance import code_identity
        from orchestrator.store import Store

        loaded = _load(source)
        st = Store(store or loaded.spec.store_path)
        q = _matrix_records(loaded, st, code_identity())
        about = [f"matrix `{loaded.spec.name}` ({source})", f"store `{st.root}`"]
        return q, about, Path(st.root) / "report"
    if store is not None:
        raise _bad("--store: only with a matrix YAML; give the store itself as SOURCE")
    try:
        return load(source), [f"records `{source}`"], Path("report")
    except ResultsError as exc:
        raise _bad(str(exc)) from None


def _assignments(option: str, items: list[str] | None) -> dict[str, list[str]]:
    """`KEY=VALUE[,VALUE...]` per item (the value may itself hold `=`, as JSON does)."""
    out: dict[str, list[str]] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value:
            raise _bad(f"{option}: expected KEY=VALUE[,VALUE...], got {item!r}")
        out[key.strip()] = value.split(",")
    return out


def _one_each(option: str, items: list[str] | None) -> dict[str, str]:
    """A condition of a paired test: one value per column (--a planner=direct)."""
    conds = _assignments(option, items)
    if not conds or any(len(v) != 1 for v in conds.values()):
        raise _bad(f"{option}: expected KEY=VALUE with one value per key, got {items!r}")
    return {k: v[0] for k, v in conds.items()}


def _axes(text: str) -> tuple[str, ...]:
    return tuple(a.strip() for a in text.split(",") if a.strip())


def _check_format(fmt: str) -> None:
    from results.render import FORMATS

    if fmt not in FORMATS:
        raise _bad(f"--format: unknown {fmt!r}; allowed: {', '.join(FORMATS)}")


def _emit(text: str, warnings: list[str], fmt: str) -> None:
    """Rendered output on stdout; for the machine formats the warnings go to stderr so the
    output stays parseable (text and Markdown carry them under the table)."""
    typer.echo(text, nl=False)
    if fmt in ("csv", "json", "latex", "html"):
        for w in warnings:
            typer.echo(f"warning: {w}", err=True)


def _tables(
    q,  # noqa: ANN001 - Results
    fmt: str,
    rows: tuple[str, ...],
    columns: tuple[str, ...],
    metric: str,
    pooled: bool,
    pool_protocols: bool,
) -> None:
    """One table per protocol, evaluator version and pair source unless they are axes,
    filtered or explicitly pooled: official and corrected scores are never pooled."""
    from results.aggregate import PROTOCOL
    from results.render import render

    split = [] if pool_protocols else [c for c in PROTOCOL if c not in (*rows, *columns)]
    parts = q.partitions(*[c for c in split if c not in q.filters])
    for values, part in parts:
        t = part.table(rows, columns, metric=metric, pooled=pooled, pool_protocols=pool_protocols)
        plain = values.get("protocol") == "official" and values.get("pair_source", "all") in (
            "all", None
        )  # fmt: skip
        if values and (len(parts) > 1 or not plain):
            title = ", ".join(f"{k} {v}" for k, v in values.items())
            typer.echo(title if fmt in ("text", "markdown") else f"# {title}")
        _emit(render(t, fmt), t.warnings, fmt)


def _print_table(loaded, st, code: str, fmt: str, protocol: str | None = None) -> None:  # noqa: ANN001
    """The success table of a matrix after `intact run` and by `intact results table`."""
    from results import ResultsError

    try:
        q = _matrix_records(loaded, st, code)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        return
    try:
        if protocol is not None:
            q = q.filter(protocol=protocol)
        _tables(q, fmt, ("objective", "planner"), ("task",), "success", False, False)
    except ResultsError as exc:
        raise _bad(str(exc)) from None


@results_app.command("table")
def results_table(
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
) -> None:
    """A table of the reporting contract: per cell the mean ± sample std over training seeds of
    per-checkpoint means over evaluation seeds; macro and worst over the columns; `--` for
    a missing cell; warnings for groups missing seeds or episodes."""
    from results import ResultsError

    _check_format(format)
    try:
        q, _, _ = _records(source, store)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        return
    try:
        q = q.filter(_assignments("--filter", filter))
        if protocol is not None:
            q = q.filter(protocol=protocol)
        _tables(
            q, format, _axes(rows), _axes(columns), metric, pooled,
            pool_protocols,
        )  # fmt: skip
    except ResultsError as exc:
        raise _bad(str(exc)) from None


@results_app.command("compare")
def results_compare(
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
) -> None:
    """Paired comparison on matched episodes (task, training seed, evaluation seed, episode):
    exact McNemar with the counts of each flip, and the paired difference in success with a
    cluster-bootstrap CI over training runs. Example: --a planner=direct --b planner=pure_cem
    --filter objective=goal_intact."""
    from results import ResultsError
    from results.render import render

    _check_format(format)
    cond_a, cond_b = _one_each("--a", a), _one_each("--b", b)
    if boot < 0:
        raise _bad(f"--boot: must be >= 0, got {boot}")
    try:
        q, _, _ = _records(source, store)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        raise typer.Exit(1) from None
    try:
        q = q.filter(_assignments("--filter", filter))
        p = q.compare(
            cond_a, cond_b, within=_axes(within), boot=boot, seed=seed,
            pool_protocols=pool_protocols,
        )  # fmt: skip
    except ResultsError as exc:
        raise _bad(str(exc)) from None
    _emit(render(p, format), p.warnings, format)


results_app.command("mcnemar", help="Same as `compare` (exact McNemar on matched episodes).")(
    results_compare
)


@results_app.command("correlate")
def results_correlate(
    source: SourceArg,
    metric: Annotated[
        str, typer.Option(help="Per-checkpoint metric: a record column, or a column of --metrics.")
    ],  # fmt: skip
    target: Annotated[str, typer.Option(help="What it is correlated with.")] = "success",
    store: StoreOpt = None,
    metrics: Annotated[
        Path | None, typer.Option(help="A per-checkpoint table (Parquet/CSV) holding METRIC.")
    ] = None,
    center: Annotated[str, typer.Option(help="Centre within these groups.")] = "task",
    leave_out: Annotated[
        str | None, typer.Option(help="Also recompute leaving out each value of this column.")
    ] = None,
    filter: FilterOpt = None,
    format: FormatOpt = "text",
    boot: Annotated[int, typer.Option(help="Bootstrap resamples.")] = 2_000,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    plot: Annotated[Path | None, typer.Option(help="Also write the scatter (PNG + PDF).")] = None,
) -> None:
    """Task-centred Pearson and Spearman correlation of a per-checkpoint metric with success,
    with stratified bootstrap CIs and an optional leave-one-group-out."""
    from results import ResultsError
    from results.plots import scatter
    from results.render import render

    _check_format(format)
    try:
        q, _, _ = _records(source, store)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        raise typer.Exit(1) from None
    try:
        q = q.filter(_assignments("--filter", filter))
        c = q.correlate(
            metric, target, center=_axes(center), leave_out=leave_out,
            metrics=metrics, boot=boot, seed=seed,
        )  # fmt: skip
    except ResultsError as exc:
        raise _bad(str(exc)) from None
    _emit(render(c, format), [], format)
    if plot is not None:
        for path in scatter(c, plot):
            typer.echo(f"wrote {path}", err=True)


@results_app.command("plot")
def results_plot(
    source: SourceArg,
    kind: Annotated[str, typer.Argument(help="bars, heatmap, epochs or scatter.")],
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
    """One figure as PNG and PDF: grouped bars with std error bars per task, a row x task
    heatmap, success against epoch, or a metric against success with its correlation."""
    from results import ResultsError, plots

    kinds = ("bars", "heatmap", "epochs", "scatter")
    if kind not in kinds:
        raise _bad(f"KIND: unknown {kind!r}; allowed: {', '.join(kinds)}")
    try:
        q, _, _ = _records(source, store)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        raise typer.Exit(1) from None
    r, c = _axes(rows), _axes(columns)
    try:
        q = q.filter(_assignments("--filter", filter))
        if kind == "scatter":
            files = plots.scatter(q.correlate(metric, center=_axes(center)), out)
        elif kind == "epochs":
            files = plots.epochs(q, out, series=r, facet=c, metric=metric)
        else:
            t = q.table(r, c, metric=metric)
            files = (plots.bars if kind == "bars" else plots.heatmap)(t, out)
    except ResultsError as exc:
        raise _bad(str(exc)) from None
    for path in files:
        typer.echo(f"wrote {path}")


@results_app.command("report")
def results_report(
    source: SourceArg,
    store: StoreOpt = None,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default: <store>/report).")
    ] = None,
    title: Annotated[str | None, typer.Option(help="The report's title.")] = None,
    filter: FilterOpt = None,
) -> None:
    """One Markdown and HTML report with every table, paired test and plot of the records,
    the fingerprints they rest on (code version, checkpoint, dataset and manifest hashes)
    and the incomplete groups."""
    from results import ResultsError
    from results.report import write_report

    try:
        q, about, default_out = _records(source, store)
    except _NoRecords as exc:
        console.print(str(exc), highlight=False)
        raise typer.Exit(1) from None
    name = source.stem if source.suffix.lower() in (".yaml", ".yml") else source.name
    try:
        q = q.filter(_assignments("--filter", filter))
        files = write_report(q, out or default_out, title=title or f"Results: {name}", about=about)
    except ResultsError as exc:
        raise _bad(str(exc)) from None
    typer.echo(f"wrote {files.markdown}, {files.html} and {len(files.figures)} figure files")


@results_app.command("diagnostics")
def results_diagnostics(
    matrix: MatrixArg,
    store: StoreOpt = None,
    epoch: Annotated[
        int | None, typer.Option(help="This epoch (default: each cell's last).")
    ] = None,
    format: Annotated[str, typer.Option(help="text, markdown, csv, json or latex.")] = "text",
) -> None:
    """The training cells' sharing diagnostics (table `actor_sharing_diagnostics`): shared
    fraction, gradient cosine, shuffle-goal MAE, consistency MSE and both likelihoods."""
    from orchestrator.graph import expand
    from orchestrator.store import Store
    from results.training import CellMetrics, render_diagnostics

    if format not in ("text", "markdown", "csv", "json", "latex"):
        raise _bad(f"--format: unknown {format!r}; allowed: csv, json, latex, markdown, text")
    from intact.provenance import code_identity

    loaded = _load(matrix)
    st = Store(store or loaded.spec.store_path)
    cells = [
        CellMetrics(
            t.axes["objective"],
            int(t.axes["seed"]),
            Path(st.local_dir("checkpoints", t.id)) / "metrics.jsonl",
        )
        for t in expand(loaded.spec, code_identity()).trains
    ]
    text, warnings = render_diagnostics(cells, format, epoch)
    _emit(text, warnings, format)
    if format in ("text", "markdown"):
        for w in warnings:
            typer.echo(f"warning: {w}")


def _state(matrix: Path, store: Path | None):  # noqa: ANN202
    from dataclasses import replace

    from intact.presets import get_preset
    from intact.provenance import code_identity
    from orchestrator.graph import expand
    from orchestrator.status import matrix_state
    from orchestrator.store import Store

    loaded = _load(matrix)
    spec = loaded.spec
    code = code_identity()
    graph = expand(spec, code)
    preset = get_preset(spec.train.preset)
    epochs = replace(preset.train, **spec.train.overrides).epochs
    st = Store(store or spec.store_path)
    return loaded, graph, matrix_state(graph, st, code, epochs), st


def _data_table(graph) -> Table:  # noqa: ANN001
    """The size of every dataset the matrix generates, as its preset (or `data.episodes`)
    sets it for that task: a paper-size run shows the public datasets' sizes here."""
    from intact.presets import get_preset

    table = Table(title="datasets", title_justify="left")
    for col in ("task", "preset", "episodes", "max steps", "px", "split"):
        table.add_column(col, justify="left" if col in ("task", "preset") else "right")
    for job in graph.datasets:
        cfg = job.config
        d = get_preset(cfg["preset"]).data_for(cfg["task"])
        split = "/".join(f"{f:g}" for f in d.split)
        episodes = int(cfg.get("episodes", d.episodes))
        table.add_row(
            cfg["task"], cfg["preset"], f"{episodes:,}", str(d.max_steps), str(d.resolution), split
        )
    return table


def _kinds_table(title: str, state) -> Table:  # noqa: ANN001
    table = Table(title=title, title_justify="left")
    for col in ("kind", "jobs", "done", "failed", "to run"):
        table.add_column(col, justify="left" if col == "kind" else "right")
    for kind, k in state.kinds.items():
        table.add_row(kind, str(k.total), str(k.done), str(k.failed), str(k.to_run))
    return table


@app.command()
def plan(matrix: MatrixArg, store: StoreOpt = None) -> None:
    """Validate a matrix and show the jobs it expands to per kind: done, failed, to run."""
    loaded, graph, state, st = _state(matrix, store)
    console.print(_kinds_table(f"{matrix}: matrix {loaded.spec.name!r}, store {st.root}", state))
    console.print(_data_table(graph))
    if state.waiting:
        console.print(
            f"{state.waiting} evaluations wait for checkpoints that training will write",
            highlight=False,
        )


@app.command()
def status(matrix: MatrixArg, store: StoreOpt = None) -> None:
    """Where a matrix stands, from the store: jobs per kind, each training cell's progress,
    and every failure with its error (the traceback is in the store's ledger)."""
    loaded, _graph, state, st = _state(matrix, store)
    console.print(_kinds_table(f"matrix {loaded.spec.name!r}, store {st.root}", state))
    cells = Table(title="training cells", title_justify="left")
    for col in ("cell", "epochs", "step", "state"):
        cells.add_column(col)
    for c in state.cells:
        step = f"{c.step}/{c.total_steps}" if c.step is not None else "-"
        cells.add_row(
            c.name,
            f"{c.epochs_done}/{c.epochs}",
            step,
            "done" if c.done else ("started" if c.step is not None else "not started"),
        )
    console.print(cells)
    for f in state.failures:
        console.print(
            f"[red]failed[/] {f.job_id} ({f.attempts} attempt(s)): {f.error}", highlight=False
        )
    if state.failures:
        console.print(f"tracebacks: {st.root}/ledger/<job-id>.json", highlight=False)


if __name__ == "__main__":
    app()
