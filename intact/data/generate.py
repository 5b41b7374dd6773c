"""Generate the TwoRoom expert dataset: the TwoRoom entry point to the task-independent
generator in `intact.data.collect` (kept for its explicit signature and defaults)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

from intact.data.collect import (
    EPISODE_STREAM,
    MANIFEST_FILE,
    OFFICIAL_EVAL_SEEDS,
    SPLIT_STREAM,
    SUMS_FILE,
    GeneratedDataset,
    episode_rng,
    generate_dataset,
)
from intact.data.manifest import SPLIT_FRACTIONS
from intact.tasks import source_factory
from intact.tasks.tworoom.expert import DEFAULT_NOISE_STD

TASK = "tworoom"
DATASET_FILE = "tworoom.h5"

__all__ = [
    "DATASET_FILE",
    "EPISODE_STREAM",
    "MANIFEST_FILE",
    "OFFICIAL_EVAL_SEEDS",
    "SPLIT_STREAM",
    "SUMS_FILE",
    "TASK",
    "GeneratedDataset",
    "episode_rng",
    "generate_tworoom",
]


def generate_tworoom(
    out_dir: str | os.PathLike[str],
    *,
    episodes: int,
    resolution: int,
    seed: int,
    noise_std: float = DEFAULT_NOISE_STD,
    max_steps: int = 100,
    split_fractions: Sequence[float] = SPLIT_FRACTIONS,
    eval_seeds: Sequence[int] = OFFICIAL_EVAL_SEEDS,
    pairs_per_seed: int = 100,
    goal_offset: int = 25,
    budget: int = 50,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> GeneratedDataset:
    """Roll out the noisy door-then-target expert and write tworoom.h5, manifest.json and
    SHA256SUMS under out_dir (see `intact.data.collect.generate_dataset`)."""
    return generate_dataset(
        source_factory(TASK, noise_std=noise_std),
        out_dir,
        episodes=episodes,
        resolution=resolution,
        seed=seed,
        max_steps=max_steps,
        split_fractions=split_fractions,
        eval_seeds=eval_seeds,
        pairs_per_seed=pairs_per_seed,
        goal_offset=goal_offset,
        budget=budget,
        workers=workers,
        dataset_file=DATASET_FILE,
        progress=progress,
    )
