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
) -> None:
    """Run what the store does not hold yet: on Ray (a local one on 127.0.0.1 unless an
    address is given), or serially in-process with --local."""
    from intact.provenance import code_version
    from orchestrator.store import Store

    loaded = _load(matrix)
    st = Store(store or loaded.spec.store_path)
    if local:
        from orchestrator.local import run_matrix
    else:
        addr = address or loaded.spec.executor.ray.address
        if addr:
            os.environ["RAY_ADDRESS"] = addr  # read by orchestrator.ray_exec at import
        from orchestrator.ray_exec import run_matrix_ray as run_matrix
    rep = run_matrix(loaded, st, code_version(), log=console.print)
    console.print(
        f"ran {dict(rep.ran)}, already done {dict(rep.skipped)}, failed {len(rep.failed)}"
    )
    _print_table(st, "text")
    if rep.failed:
        raise typer.Exit(1)


def _print_table(st, fmt: str) -> None:  # noqa: ANN001
    from results.table import render, success_table

    rows = st.read_records().to_pylist()
    if not rows:
        console.print("no records yet")
        return
    console.print(render(success_table(rows), fmt), highlight=False, markup=False, end="")


@results_app.command("table")
def results_table(
    matrix: MatrixArg,
    store: StoreOpt = None,
    format: Annotated[str, typer.Option(help="text, markdown, csv or latex.")] = "text",
) -> None:
    """The success table (mean ± sample std over training seeds of per-checkpoint means)."""
    from orchestrator.store import Store

    if format not in ("text", "markdown", "csv", "latex"):
        console.print(f"[red]--format: unknown {format!r}; allowed: csv, latex, markdown, text")
        raise typer.Exit(2)
    loaded = _load(matrix)
    _print_table(Store(store or loaded.spec.store_path), format)


@app.command()
def plan(matrix: MatrixArg) -> None:
    """Validate a matrix and show the jobs it expands to, per kind."""
    from intact.provenance import code_version
    from orchestrator.graph import expand

    loaded = _load(matrix)
    graph = expand(loaded.spec, code_version())
    table = Table(title=f"{matrix}: matrix {loaded.spec.name!r}", title_justify="left")
    table.add_column("kind")
    table.add_column("jobs", justify="right")
    for kind, n in graph.counts().items():
        table.add_row(kind, str(n))
    console.print(table)


if __name__ == "__main__":
    app()
