"""The science spine end to end on TwoRoom: data, training of the cells, and evaluation
with Direct / pure CEM / random, returning the per-episode records (the `intact tworoom`
command renders them with `results.table`, the one implementation of the reporting
contract).

This is the in-process path the orchestrator will later fan out on Ray; it is also the
`intact tworoom` command and the acceptance benchmark of the laptop preset.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intact.data.manifest import write_text_atomic
from intact.jobs import dataset_job, evaluate_job, train_job

Log = Callable[[str], None]

DEFAULT_RUNS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("goal_intact", "direct", {}),
    ("lewm", "pure_cem", {"samples": 300, "iterations": 30, "elites": 30}),
    ("goal_intact", "random", {}),
)


@dataclass
class SpineResult:
    timings: dict[str, float] = field(default_factory=dict)
    records: list[dict[str, Any]] = field(default_factory=list)


def run_spine(
    out_dir: str | Path,
    *,
    preset: str = "laptop",
    train_seeds: tuple[int, ...] = (0, 42),
    eval_seeds: tuple[int, ...] = (0, 1, 42),
    episodes: int = 50,
    data_seed: int = 0,
    runs: tuple[tuple[str, str, dict[str, Any]], ...] = DEFAULT_RUNS,
    log: Log | None = None,
) -> SpineResult:
    out = Path(out_dir)
    say = log or (lambda _msg: None)
    res = SpineResult()

    t0 = time.perf_counter()
    data = dataset_job(out / "data", preset=preset, seed=data_seed)
    res.timings["data_s"] = time.perf_counter() - t0
    say(f"data: {data.dataset_path} ({res.timings['data_s']:.1f} s)")

    checkpoints: dict[tuple[str, int], Path] = {}
    for objective in sorted({r[0] for r in runs}):
        for seed in train_seeds:
            t0 = time.perf_counter()
            tr = train_job(
                dataset_dir=out / "data",
                out_dir=out / "train" / f"{objective}-s{seed}",
                preset=preset,
                objective=objective,
                seed=seed,
            )
            dt = time.perf_counter() - t0
            res.timings[f"train_{objective}_s{seed}_s"] = dt
            checkpoints[(objective, seed)] = tr.checkpoints[-1].path
            losses = ", ".join(f"{k} {v:.3g}" for k, v in tr.final_metrics.items() if k != "lr")
            say(f"train {objective} seed {seed}: {tr.steps} steps, {dt:.1f} s ({losses})")

    for objective, planner, params in runs:
        for seed in train_seeds:
            t0 = time.perf_counter()
            for es in eval_seeds:
                res.records += evaluate_job(
                    checkpoint=checkpoints[(objective, seed)],
                    dataset_dir=out / "data",
                    planner=planner,
                    planner_params=params,
                    eval_seed=es,
                    episodes=episodes,
                )
            dt = time.perf_counter() - t0
            res.timings[f"eval_{objective}_{planner}_s{seed}_s"] = dt
            say(
                f"eval {objective} seed {seed} {planner}: {len(eval_seeds)} x {episodes} "
                f"episodes in {dt:.1f} s"
            )
    write_text_atomic(
        out / "spine_records.jsonl", "".join(json.dumps(r) + "\n" for r in res.records)
    )
    write_text_atomic(
        out / "spine_summary.json",
        json.dumps({"timings": res.timings}, indent=2),
    )
    return res
