"""The evaluation job: one checkpoint, one planner setting, protocol and evaluation seed.

What this module imports is an episode record's code identity (`intact.provenance`), with
the task's own env: the planners, the evaluator and the checkpoint loader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from intact.contract import MANIFEST_FILE
from intact.data.manifest import load_manifest
from intact.evaluation import evaluate


def run(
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
    """One record per episode (`intact.contract.RECORD_FIELDS`)."""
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
