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

from intact.contract import MANIFEST_FILE
from intact.data.collect import GeneratedDataset, generate_dataset
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.evaluation import evaluate
from intact.objectives import Objective, resolve_objective
from intact.presets import Preset, get_preset
from intact.tasks import source_factory
from intact.train import MetricsCallback, TaskData, TrainResult, train, train_multitask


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
        split_fractions=d.split,
        workers=workers,
        progress=progress,
    )


def _task_data(ddir: Path, preset: Preset) -> tuple[TaskData, str]:
    """One dataset directory's train split as `TaskData`, checked against the preset."""
    manifest = load_manifest(ddir / MANIFEST_FILE)
    ds = EpisodeDataset(manifest.dataset_path)
    if int(ds.attrs.get("resolution", preset.model.image_size)) != preset.model.image_size:
        raise ValueError(
            f"{ddir}: dataset resolution {ds.attrs.get('resolution')} does not match preset "
            f"{preset.name!r} image_size {preset.model.image_size}"
        )
    data = TaskData(
        name=manifest.task,
        pixels=ds["pixels"],
        actions=ds["action"],
        ep_len=ds.ep_len,
        ep_offset=ds.ep_offset,
        train_episodes=np.asarray(manifest.split["train"], dtype=np.int64),
        provenance={
            "task": manifest.task,
            "dataset_sha256": manifest.dataset_sha256,
            "dataset_content_sha256": manifest.content_sha256,
        },
    )
    return data, manifest.task


def train_job(
    *,
    out_dir: str | Path,
    dataset_dir: str | Path | None = None,
    dataset_dirs: dict[str, str | Path] | None = None,
    preset: str | Preset = "laptop",
    objective: str | Objective = "goal_intact",
    seed: int = 0,
    train_overrides: dict[str, Any] | None = None,
    on_metrics: MetricsCallback | None = None,
    device: str = "cpu",
    threads: int | None = None,
) -> TrainResult:
    """Trains one cell on the manifest's train split of the dataset in `dataset_dir`, or one
    shared-encoder cell over the datasets of `dataset_dirs` (task -> directory).

    A name given as `objective` gets the preset's objective defaults (multitask: SIGReg
    0.03); an `Objective` is used as it is."""
    if (dataset_dir is None) == (dataset_dirs is None):
        raise ValueError("give exactly one of dataset_dir and dataset_dirs")
    p = get_preset(preset) if isinstance(preset, str) else preset
    obj = (
        resolve_objective(objective, None, p.objective_defaults)
        if isinstance(objective, str)
        else objective
    )
    train_cfg = replace(p.train, **(train_overrides or {}))
    common = {
        "model_cfg": p.model,
        "train_cfg": train_cfg,
        "objective": obj,
        "seed": seed,
        "out_dir": out_dir,
        "on_metrics": on_metrics,
        "device": device,
        "threads": threads,
    }
    if dataset_dirs is not None:
        datas = []
        for task, ddir in sorted(dataset_dirs.items()):
            data, found = _task_data(Path(ddir), p)
            if found != task:
                raise ValueError(f"{ddir}: holds task {found!r}, given as {task!r}")
            datas.append(data)
        return train_multitask(tasks=datas, provenance={"preset": p.name}, **common)
    data, _ = _task_data(Path(dataset_dir), p)  # type: ignore[arg-type]
    # each task keeps its own action dimension (the preset describes the architecture)
    return train(
        pixels=data.pixels,
        actions=data.actions,
        ep_len=data.ep_len,
        ep_offset=data.ep_offset,
        train_episodes=data.train_episodes,
        provenance={"preset": p.name, **data.provenance},
        **common,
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
    history: int | None = None,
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
        history=history,
        device=device,
        threads=threads,
    )
