"""The training job: one cell (or one shared-encoder cell over several tasks) from a resolved
model, schedule and objective.

What this module imports is a checkpoint's code identity (`intact.provenance`): the models,
objectives and training loop, not the presets (a preset's values reach a job as values)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from intact.cells import Objective
from intact.contract import MANIFEST_FILE
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.distributed import TaskRanks
from intact.models.world import ModelConfig
from intact.train import MetricsCallback, TaskData, TrainConfig, TrainResult, train, train_multitask


def task_data(ddir: Path, model: ModelConfig, label: str, split: str = "all") -> TaskData:
    """One dataset directory's training episodes as `TaskData`: every episode (`split`
    "all") or the manifest's train split ("train"), checked against the model's frame size
    (`label` names the preset in the message)."""
    manifest = load_manifest(ddir / MANIFEST_FILE)
    ds = EpisodeDataset(manifest.dataset_path)
    if int(ds.attrs.get("resolution", model.image_size)) != model.image_size:
        raise ValueError(
            f"{ddir}: dataset resolution {ds.attrs.get('resolution')} does not match preset "
            f"{label!r} image_size {model.image_size}"
        )
    return TaskData(
        name=manifest.task,
        pixels=ds["pixels"],
        actions=ds["action"],
        ep_len=ds.ep_len,
        ep_offset=ds.ep_offset,
        train_episodes=(
            np.arange(ds.ep_len.size, dtype=np.int64)
            if split == "all"
            else np.asarray(manifest.split["train"], dtype=np.int64)
        ),
        provenance={
            "task": manifest.task,
            "dataset_sha256": manifest.dataset_sha256,
            "dataset_content_sha256": manifest.content_sha256,
        },
    )


def run(
    *,
    out_dir: str | Path,
    model: ModelConfig,
    train_cfg: TrainConfig,
    objective: Objective,
    preset: str,
    seed: int = 0,
    dataset_dir: str | Path | None = None,
    dataset_dirs: dict[str, str | Path] | None = None,
    on_metrics: MetricsCallback | None = None,
    device: str = "cpu",
    threads: int | None = None,
    ranks: TaskRanks | None = None,
) -> TrainResult:
    """Trains on `dataset_dir`, or one shared-encoder model over the datasets of
    `dataset_dirs` (task -> directory), on every episode or the train split
    (`train_cfg.split`). `preset` is the name the checkpoint records (and so part of its
    bytes). `ranks`: one rank of a task-per-rank group
    (multitask only)."""
    if (dataset_dir is None) == (dataset_dirs is None):
        raise ValueError("give exactly one of dataset_dir and dataset_dirs")
    if ranks is not None and dataset_dirs is None:
        raise ValueError("task-per-rank training needs a multitask cell (dataset_dirs)")
    common = {
        "model_cfg": model,
        "train_cfg": train_cfg,
        "objective": objective,
        "seed": seed,
        "out_dir": out_dir,
        "on_metrics": on_metrics,
        "device": device,
        "threads": threads,
    }
    if dataset_dirs is not None:
        datas = []
        for task, ddir in sorted(dataset_dirs.items()):
            data = task_data(Path(ddir), model, preset, train_cfg.split)
            if data.name != task:
                raise ValueError(f"{ddir}: holds task {data.name!r}, given as {task!r}")
            datas.append(data)
        return train_multitask(tasks=datas, provenance={"preset": preset}, ranks=ranks, **common)
    data = task_data(Path(dataset_dir), model, preset, train_cfg.split)  # type: ignore[arg-type]
    # each task keeps its own action dimension (the preset describes the architecture)
    return train(
        pixels=data.pixels,
        actions=data.actions,
        ep_len=data.ep_len,
        ep_offset=data.ep_offset,
        train_episodes=data.train_episodes,
        provenance={"preset": preset, **data.provenance},
        **common,
    )
