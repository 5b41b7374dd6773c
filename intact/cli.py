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


results_app = typer.Typer(no_args_is_help=True, help="Tables from a matrix's records.")
app.add_typer(results_app, name="results")

MatrixArg = Annotated[Path, typer.Argument(help="The matrix YAML file.")]
StoreOpt = Annotated[Path | None, typer.Option(help="Store directory (default: the matrix's).")]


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


def _print_table(loaded, st, code: str, fmt: str, protocol: str | None = None) -> None:  # noqa: ANN001
    """One table per protocol (and pair source): official and corrected scores are never
    pooled, so a matrix over several protocols prints each under its own title."""
    from orchestrator.graph import expand
    from orchestrator.local import matrix_eval_ids
    from results.table import render, success_table

    ids = matrix_eval_ids(expand(loaded.spec, code), st, code) & st.done_evals()
    rows = st.read_records(ids).to_pylist()
    if protocol is not None:
        rows = [r for r in rows if r["protocol"] == protocol]
    if not rows:
        other = len(st.done_evals() - ids)
        hint = (
            f" ({other} evaluation files in the store belong to other matrices or code "
            "versions: job ids include the code version, so edited code runs anew)"
            if other
            else ""
        )
        console.print(f"no records yet for this matrix{hint}", highlight=False)
        return
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["protocol"], r.get("pair_source") or "all"), []).append(r)
    for (proto, source), recs in sorted(groups.items()):
        table = success_table(recs)
        if len(groups) > 1 or proto != "official" or source != "all":
            title = f"protocol {proto}" + ("" if source == "all" else f", pairs from {source}")
            console.print(title if fmt in ("text", "markdown") else f"# {title}", highlight=False)
        console.print(render(table, fmt), highlight=False, markup=False, end="")
        if fmt == "text":
            for w in table.warnings:
                console.print(f"[yellow]warning[/]: {w}", highlight=False)


@results_app.command("table")
def results_table(
    matrix: MatrixArg,
    store: StoreOpt = None,
    format: Annotated[str, typer.Option(help="text, markdown, csv or latex.")] = "text",
    protocol: Annotated[
        str | None, typer.Option(help="Only this protocol (default: one table per protocol).")
    ] = None,
) -> None:
    """The success table (mean ± sample std over training seeds of per-checkpoint means)."""
    from intact.provenance import code_identity
    from orchestrator.store import Store

    if format not in ("text", "markdown", "csv", "latex"):
        console.print(f"[red]--format: unknown {format!r}; allowed: csv, latex, markdown, text")
        raise typer.Exit(2)
    loaded = _load(matrix)
    _print_table(loaded, Store(store or loaded.spec.store_path), code_identity(), format, protocol)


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
    loaded, _graph, state, st = _state(matrix, store)
    console.print(_kinds_table(f"{matrix}: matrix {loaded.spec.name!r}, store {st.root}", state))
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
