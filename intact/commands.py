"""The science-only command of `intact`: generate one task's dataset without a matrix.

Bad input raises `typer.BadParameter`; the console script turns it into one line on stderr and
exit code 2."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console


def register(app: typer.Typer, console: Console) -> None:
    """Adds `data` to `app`."""

    @app.command()
    def data(
        task: Annotated[str, typer.Argument(help="pusht, cube, reacher or tworoom.")],
        out: Annotated[Path, typer.Option(help="Directory for the HDF5 file and manifest.")],
        preset: Annotated[str, typer.Option(help="Data settings of this preset.")] = "laptop",
        seed: Annotated[int, typer.Option(help="Data seed.")] = 0,
        episodes: Annotated[int | None, typer.Option(help="Episodes (default: preset's).")] = None,
        workers: Annotated[int, typer.Option(help="Rollout/render processes.")] = (
            os.cpu_count() or 1
        ),
    ) -> None:
        """Generate one task's expert dataset (HDF5 in the LeWM layout, manifest, SHA256SUMS)
        with a progress bar, and report the expert's own success at the goals it was
        given."""
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        from intact.presets import PRESETS
        from intact.tasks import TASKS

        problems = []
        if task not in TASKS:
            problems.append(f"TASK: unknown task {task!r}; allowed: {', '.join(sorted(TASKS))}")
        if preset not in PRESETS:
            problems.append(
                f"--preset: unknown preset {preset!r}; allowed: {', '.join(sorted(PRESETS))}"
            )
        if episodes is not None and episodes < 1:
            problems.append(f"--episodes: must be >= 1, got {episodes}")
        if workers < 1:
            problems.append(f"--workers: must be >= 1, got {workers}")
        if problems:
            raise typer.BadParameter("\n".join(problems))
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
            f"wrote {res.dataset_path} (sha256 {res.dataset_sha256[:12]}...), "
            f"{res.manifest_path}; expert success {100 * res.expert_success:.1f}%",
            highlight=False,
        )
