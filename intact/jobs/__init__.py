"""The job kinds as plain functions: dataset -> train -> evaluate.

Each kind's `run` (`intact.jobs.dataset`, `.train`, `.evaluate`) takes resolved values and
input artefacts and returns output artefacts or records; the orchestrator calls those. The
functions here are the library's way in: they take a preset by name (or a `Preset`) and
resolve it first, for tests, benchmarks and notebooks.

This module resolves and delegates and changes no artefact, so it is an interface module
(`intact.provenance.INTERFACE_MODULES`): what a job's id rests on is the kind module it
delegates to."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from intact import numerics
from intact.cells import Objective, resolve_objective
from intact.data.collect import GeneratedDataset
from intact.distributed import TaskRanks
from intact.evaluation import EvalSettings
from intact.jobs import dataset as _dataset
from intact.jobs import evaluate as _evaluate
from intact.jobs import train as _train
from intact.presets import Preset, get_preset
from intact.train import MetricsCallback, TrainResult


def evaluate_job(
    *,
    checkpoint: str | Path,
    dataset_dir: str | Path,
    device: str = "cpu",
    threads: int | None = None,
    **settings: Any,
) -> list[dict[str, Any]]:
    """Evaluates a checkpoint on a dataset folder's pairs; `settings` are the fields of
    `intact.evaluation.EvalSettings` as keywords (planner, protocol, eval_seed, ...), so a
    new evaluation axis reaches this function without it changing."""
    return numerics.evaluated(lambda: _evaluate.run(
        EvalSettings(**settings), checkpoint=checkpoint, dataset_dir=dataset_dir, device=device,
        threads=threads,
    ), device)  # fmt: skip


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
    data = p.data_for(task)
    if episodes:
        data = replace(data, episodes=episodes)
    return _dataset.run(
        out_dir, task=task, data=data, seed=seed, workers=workers, progress=progress
    )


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
    ranks: TaskRanks | None = None,
) -> TrainResult:
    """Trains one cell on `dataset_dir`'s train split, or one shared-encoder cell over the
    datasets of `dataset_dirs` (task -> directory); `ranks`: this process's place in a
    task-per-rank group (`intact.distributed`). A name given as `objective` gets the
    preset's objective defaults (multitask: SIGReg 0.03); an `Objective` is used as it is."""
    p = get_preset(preset) if isinstance(preset, str) else preset
    obj = (
        resolve_objective(objective, None, p.objective_defaults)
        if isinstance(objective, str)
        else objective
    )
    return _train.run(
        out_dir=out_dir,
        model=p.model,
        train_cfg=replace(p.train, **(train_overrides or {})),
        objective=obj,
        preset=p.name,
        seed=seed,
        dataset_dir=dataset_dir,
        dataset_dirs=dataset_dirs,
        on_metrics=on_metrics,
        device=device,
        threads=threads,
        ranks=ranks,
    )


__all__ = ["dataset_job", "evaluate_job", "train_job"]
