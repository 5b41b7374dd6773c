"""The dataset job: one task's expert data, from a resolved `DataConfig`.

What this module imports is a dataset's code identity (`intact.provenance`), with the task's
own data source: keep it to the data code."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from intact.data.collect import GeneratedDataset, generate_dataset
from intact.data.config import DataConfig
from intact.tasks import source_factory


def run(
    out_dir: str | Path,
    *,
    task: str,
    data: DataConfig,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> GeneratedDataset:
    """Generates `task`'s expert data as `data` says into `out_dir` (`workers` rendering
    processes change the time it takes, not the bytes)."""
    return generate_dataset(
        source_factory(task, **data.source_kwargs()),
        out_dir,
        episodes=data.episodes,
        resolution=data.resolution,
        seed=seed,
        max_steps=data.max_steps,
        pairs_per_seed=data.pairs_per_seed,
        split_fractions=data.split,
        workers=workers,
        progress=progress,
    )
