"""Probe a laptop-preset change on one task: train one cell with model / training overrides
on the dataset's train split, then score every epoch's checkpoint on the validation pairs
(official protocol, 3 x 50 episodes).

A preset is chosen on validation episodes and reported on others: the probe's cell never
sees the validation or test episodes, and its scores are never those of the pairs a matrix
reports. `--pairs all` scores the official pairs of every episode instead (the pairs the
headline matrices report, on a cell trained on every episode: for reproducing an old
figure, never for a choice), and says so on every line. Each probe trains in its own
process with one thread, two probes side by side on the two cores (as the demo's cells
run), so the time per cell is the demo's.

    python -m benchmarks.preset_probe --dataset runs/laptop/datasets/<id> --out /tmp/p16 \
        --model patch=16 --train epochs=7 --seed 42
"""

from __future__ import annotations

import argparse
import time
from dataclasses import fields, replace
from typing import Any

import torch

from intact.cells import Objective, resolve_objective
from intact.evaluation import summarize
from intact.jobs import evaluate_job, train_job
from intact.models.config import ModelConfig
from intact.presets import get_preset
from intact.train_config import TrainConfig

# The planners of the laptop matrices, as `matrices/laptop-4task.yaml` sets them.
PROBE_PLANNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "direct": ("direct", {}),
    "pure_cem": ("pure_cem", {"samples": 300, "iterations": 30, "elites": 30}),
    "random": ("random", {}),
}


def _overrides(items: list[str], cls: type) -> dict[str, Any]:
    """KEY=VALUE pairs typed by the dataclass's field types (int, float, str)."""
    types = {f.name: f.type for f in fields(cls)}
    out: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        if key not in types:
            raise SystemExit(f"unknown {cls.__name__} field {key!r}; allowed: {sorted(types)}")
        kind = str(types[key])
        out[key] = int(value) if "int" in kind else float(value) if "float" in kind else value
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True, help="a dataset directory (manifest.json)")
    ap.add_argument("--out", required=True, help="where the cell's checkpoints go")
    ap.add_argument("--preset", default="laptop")
    ap.add_argument("--objective", default="goal_intact")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--model", nargs="*", default=[], help="ModelConfig KEY=VALUE")
    ap.add_argument("--options", nargs="*", default=[], help="objective option KEY=VALUE")
    ap.add_argument("--train", nargs="*", default=[], help="TrainConfig KEY=VALUE")
    ap.add_argument("--from-epoch", type=int, default=1, help="first epoch to evaluate")
    ap.add_argument(
        "--epochs", default="", help="the epochs to evaluate, e.g. 6,9 (instead of --from-epoch)"
    )
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument(
        "--pairs",
        default="validation",
        choices=["validation", "all"],
        help="validation (default): train on the train split, score the validation pairs; "
        "all: train on every episode, score the official pairs a matrix reports",
    )
    ap.add_argument(
        "--planners",
        nargs="*",
        default=["direct"],
        choices=sorted(PROBE_PLANNERS),
        help="planners evaluated on every probed checkpoint (pure_cem is the matrices' 300x30: "
        "probe a LeWM cell with --objective lewm --planners pure_cem)",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    base = get_preset(args.preset)
    split = "train" if args.pairs == "validation" else "all"
    preset = replace(
        base,
        model=replace(base.model, **_overrides(args.model, ModelConfig)),
        train=replace(base.train, **_overrides(args.train, TrainConfig), split=split),
    )
    said = (
        "validation pairs (train split)"
        if args.pairs == "validation"
        else "ALL pairs, the ones a matrix reports: not for a choice"
    )
    print(f"scored on {said}", flush=True)
    t0 = time.perf_counter()
    res = train_job(
        out_dir=args.out,
        dataset_dir=args.dataset,
        preset=preset,
        objective=resolve_objective(
            args.objective, None, base.objective_defaults, _overrides(args.options, Objective)
        ),
        seed=args.seed,
        threads=1,
    )
    print(f"train {time.perf_counter() - t0:.1f} s, {res.steps} steps", flush=True)
    wanted = {int(e) for e in args.epochs.split(",") if e}
    chosen = [
        c for c in res.checkpoints if (c.epoch in wanted if wanted else c.epoch >= args.from_epoch)
    ]
    for ck in chosen:
        for name in args.planners:
            planner, params = PROBE_PLANNERS[name]
            t1 = time.perf_counter()
            rates = [
                100
                * summarize(
                    evaluate_job(
                        checkpoint=ck.path,
                        dataset_dir=args.dataset,
                        planner=planner,
                        planner_params=params,
                        eval_seed=es,
                        episodes=args.episodes,
                        pair_source=args.pairs,
                        threads=1,
                    )
                )["success"]
                for es in (0, 1, 42)
            ]
            per = ", ".join(f"{r:.1f}" for r in rates)
            print(
                f"epoch {ck.epoch}: {name} {sum(rates) / 3:.2f}% on {args.pairs} pairs "
                f"(eval seeds 0, 1, 42: {per}; {time.perf_counter() - t1:.0f} s)",
                flush=True,
            )


if __name__ == "__main__":
    main()
