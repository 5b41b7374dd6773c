"""The job kinds as plain functions: dataset -> train -> evaluate.

Each takes a resolved configuration and input artifacts and returns output artifacts or
records; the orchestrator runs them on Ray, a test runs them in-process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from intact.data.collect import GeneratedDataset, generate_dataset
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.data.sources import source_factory
from intact.evaluation import evaluate
from intact.objectives import Objective, get_objective
from intact.presets import Preset, get_preset
from intact.train import MetricsCallback, TrainResult, train

MANIFEST_FILE = "manifest.json"


def dataset_job(
    out_dir: str | Path,
    *,
    task: str = "tworoom",
    preset: str | Preset = "laptop",
    seed: int = 0,
    episodes: int | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> GeneratedDataset:
    """Generates `task`'s expert data with the preset's data settings for that task."""
    p = get_preset(preset) if isinstance(preset, str) else preset
    d = p.data_for(task)
    return generate_dataset(
        source_factory(task, **d.source_kwargs()),
        out_dir,
        episodes=episodes or d.episodes,
        resolution=d.resolution,
        seed=seed,
        max_steps=d.max_steps,
        pairs_per_seed=d.pairs_per_seed,
        workers=workers,
        progress=progress,
    )


def train_job(
    *,
    dataset_dir: str | Path,
    out_dir: str | Path,
    preset: str | Preset = "laptop",
    objective: str | Objective = "goal_intact",
    seed: int = 0,
    train_overrides: dict[str, Any] | None = None,
    on_metrics: MetricsCallback | None = None,
    device: str = "cpu",
    threads: int | None = None,
) -> TrainResult:
    """Trains one cell on the manifest's train split of the dataset in `dataset_dir`."""
    p = get_preset(preset) if isinstance(preset, str) else preset
    obj = get_objective(objective) if isinstance(objective, str) else objective
    ddir = Path(dataset_dir)
    manifest = load_manifest(ddir / MANIFEST_FILE)
    ds = EpisodeDataset(manifest.dataset_path)
    if int(ds.attrs.get("resolution", p.model.image_size)) != p.model.image_size:
        raise ValueError(
            f"{ddir}: dataset resolution {ds.attrs.get('resolution')} does not match preset "
            f"{p.name!r} image_size {p.model.image_size}"
        )
    train_cfg = replace(p.train, **(train_overrides or {}))
    actions = ds["action"]
    # each task keeps its own action dimension (the preset describes the architecture)
    model_cfg = replace(p.model, action_dim=int(actions.shape[1]))
    return train(
        pixels=ds["pixels"],
        actions=actions,
        ep_len=ds.ep_len,
        ep_offset=ds.ep_offset,
        train_episodes=np.asarray(manifest.split["train"], dtype=np.int64),
        model_cfg=model_cfg,
        train_cfg=train_cfg,
        objective=obj,
        seed=seed,
        out_dir=out_dir,
        provenance={
            "preset": p.name,
            "task": manifest.task,
            "dataset_sha256": manifest.dataset_sha256,
            "dataset_content_sha256": manifest.content_sha256,
        },
        on_metrics=on_metrics,
        device=device,
        threads=threads,
    )


def evaluate_job(
    *,
    checkpoint: str | Path,
    dataset_dir: str | Path,
    planner: str,
    planner_params: dict[str, Any] | None = None,
    protocol: str = "official",
    eval_seed: int = 0,
    episodes: int | None = None,
    pair_source: str = "all",
    device: str = "cpu",
    threads: int | None = None,
) -> list[dict[str, Any]]:
    manifest_path = Path(dataset_dir) / MANIFEST_FILE
    return evaluate(
        checkpoint=checkpoint,
        dataset=load_manifest(manifest_path).dataset_path,
        manifest=manifest_path,
        planner=planner,
        planner_params=planner_params,
        protocol=protocol,
        eval_seed=eval_seed,
        episodes=episodes,
        pair_source=pair_source,
        device=device,
        threads=threads,
    )
