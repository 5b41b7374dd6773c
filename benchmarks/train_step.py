"""Seconds per optimiser step of a preset's training, through the real training loop
(`intact.train.train` / `train_multitask`) on synthetic frames at the preset's resolution
and the four tasks' action dimensions.

The paper's multitask preset (ViT-Tiny/14 at 224, batch 256 per task, four tasks) is built
at full size and stepped at the per-task batches given by `--batches`; its full batch of
6,144 frames per task step does not fit a 24 GiB CPU host (activations grow ~0.8 GiB per
two windows per task, measured below), so the figure for 256 is a straight-line fit through
the measured batches, printed as such. On a GPU node, `--batches 256` measures it.

    python -m benchmarks.train_step --preset paper-multitask --batches 2,4,8 --steps 2
    python -m benchmarks.train_step --preset laptop-multitask --batches 32 --steps 10
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from dataclasses import replace

import numpy as np
import torch

from intact.cells import resolve_objective
from intact.presets import get_preset
from intact.train import TaskData, train, train_multitask

ACTION_DIMS = {"cube": 5, "pusht": 2, "reacher": 2, "tworoom": 2}


def _task(name: str, action_dim: int, res: int, windows: int, frames: int, block: int):
    """Enough synthetic episodes of 30-row length for `windows` training windows."""
    length = (frames - 1) * block + 1 + 4  # 5 windows per episode
    episodes = max(1, -(-windows // 5))
    rows = episodes * length
    rng = np.random.default_rng(len(name))
    return TaskData(
        name=name,
        pixels=rng.integers(0, 255, (rows, res, res, 3), dtype=np.uint8),
        actions=rng.normal(size=(rows, action_dim)).astype(np.float32),
        ep_len=np.full(episodes, length, dtype=np.int64),
        ep_offset=np.arange(episodes, dtype=np.int64) * length,
        train_episodes=np.arange(episodes, dtype=np.int64),
    )


def measure(preset_name: str, batch: int, steps: int, threads: int) -> dict[str, float]:
    """Median seconds per step over `steps` steps after one warm-up step."""
    preset = get_preset(preset_name)
    cfg = replace(
        preset.train,
        batch_size=batch,
        epochs=1,
        max_steps_per_epoch=steps + 1,
        log_every=1,
        diagnostics=False,
    )
    tasks = list(ACTION_DIMS) if preset.multitask else ["pusht"]
    datas = [
        _task(t, ACTION_DIMS[t], preset.model.image_size, batch * (steps + 1), cfg.frames, 5)
        for t in tasks
    ]
    objective = resolve_objective("goal_intact", None, preset.objective_defaults)
    stamps: list[float] = []
    with tempfile.TemporaryDirectory() as out:
        common = {
            "model_cfg": preset.model,
            "train_cfg": cfg,
            "objective": objective,
            "seed": 0,
            "out_dir": out,
            "on_metrics": lambda *_: stamps.append(time.perf_counter()),
            "threads": threads,
        }
        t0 = time.perf_counter()
        if preset.multitask:
            train_multitask(tasks=datas, **common)
        else:
            d = datas[0]
            train(
                pixels=d.pixels,
                actions=d.actions,
                ep_len=d.ep_len,
                ep_offset=d.ep_offset,
                train_episodes=d.train_episodes,
                **common,
            )
        wall = time.perf_counter() - t0
    per_step = np.diff(stamps)  # the warm-up step's stamp starts the first interval
    return {
        "batch": batch,
        "tasks": len(tasks),
        "s_per_step": float(np.median(per_step)),
        "first_step_s": float(stamps[0] - t0),
        "wall_s": wall,
        "max_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="paper-multitask")
    ap.add_argument("--batches", default="2,4,8", help="per-task batch sizes to step")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = ap.parse_args()
    preset = get_preset(args.preset)
    print(
        f"preset {preset.name}: image {preset.model.image_size}, batch {preset.train.batch_size}"
        f" per task, {'4 tasks (shared encoder)' if preset.multitask else '1 task'}, "
        f"{args.threads} CPU threads, precision {preset.train.precision}"
    )
    rows = [measure(args.preset, int(b), args.steps, args.threads) for b in args.batches.split(",")]
    print(f"{'batch/task':>10} {'s/step':>8} {'first step s':>12} {'max RSS GiB':>11}")
    for r in rows:
        print(
            f"{r['batch']:>10} {r['s_per_step']:>8.2f} {r['first_step_s']:>12.2f} "
            f"{r['max_rss_gib']:>11.1f}"
        )
    full = preset.train.batch_size
    if len(rows) >= 2 and all(r["batch"] != full for r in rows):
        b = np.array([r["batch"] for r in rows], dtype=float)
        s = np.array([r["s_per_step"] for r in rows])
        slope, icpt = np.polyfit(b, s, 1)
        print(
            f"straight-line fit (not a measurement): {slope:.3f} s per window per task + "
            f"{icpt:.2f} s -> {slope * full + icpt:.0f} s per step at the preset's batch {full}"
        )


if __name__ == "__main__":
    main()
