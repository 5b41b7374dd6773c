"""The evaluation job: one checkpoint, one planner setting, protocol and evaluation seed.

What this module imports is an episode record's code identity (`intact.provenance`), with
the task's own env: the planners, the evaluator and the checkpoint loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from intact.contract import MANIFEST_FILE
from intact.data.manifest import load_manifest
from intact.evaluation import EvalSettings, evaluate


def run(
    settings: EvalSettings,
    *,
    checkpoint: str | Path,
    dataset_dir: str | Path,
    device: str = "cpu",
    threads: int | None = None,
) -> list[dict[str, Any]]:
    """One record per episode (`intact.contract.RECORD_FIELDS`) of the dataset folder's
    manifest pairs."""
    manifest_path = Path(dataset_dir) / MANIFEST_FILE
    return evaluate(
        settings,
        checkpoint=checkpoint,
        dataset=load_manifest(manifest_path).dataset_path,
        manifest=manifest_path,
        device=device,
        threads=threads,
    )
