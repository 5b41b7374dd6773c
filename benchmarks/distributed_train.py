"""Task-per-rank training of a four-task multitask cell on these cores (issue 17): seconds per
step and per epoch with 1 worker (all threads) and with N workers (gloo on loopback, the
threads split between them), the share of a step spent in communication, and the achieved
GFLOP/s of a step against this machine's fp32 matmul peak (a large `torch.mm` with the
same threads).

It runs the real loop (`intact.train.train_multitask`, with `intact.distributed.TaskRanks`
for the group) on synthetic frames at the preset's resolution and the four tasks' action
dimensions (`benchmarks.train_step`). Communication is the time inside the shared-gradient
all-reduce and the logged-terms gather of rank 0 (waiting for the other rank included: it
is what a step loses to the group). A step's FLOPs are counted by torch's FlopCounterMode on
one forward and backward of every task's batch.

    python -m benchmarks.distributed_train --preset laptop-multitask --batch 64 --steps 8
    python -m benchmarks.distributed_train --preset paper-multitask --batch 2 --steps 2
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.train_step import ACTION_DIMS, _task, matmul_peak, step_flops
from intact.cells import resolve_objective
from intact.presets import get_preset


def _config(preset_name: str, batch: int, steps: int) -> tuple[Any, Any, Any, list]:
    preset = get_preset(preset_name)
    cfg = replace(
        preset.train, batch_size=batch, epochs=1, max_steps_per_epoch=steps + 1,
        log_every=1, diagnostics=False,
    )  # fmt: skip
    datas = [
        _task(t, ACTION_DIMS[t], preset.model.image_size, batch * (steps + 1), cfg.frames, 5)
        for t in ACTION_DIMS
    ]
    objective = resolve_objective("goal_intact", None, preset.objective_defaults)
    return preset, cfg, objective, datas


def _run(rank: int, world: int, port: int, args: dict[str, Any], out: str) -> None:
    """One rank (or the single process): times every step and its communication."""
    import intact.train as T
    from intact.distributed import TaskRanks

    preset, cfg, objective, datas = _config(args["preset"], args["batch"], args["steps"])
    ranks = None
    comm = [0.0]
    if world > 1:
        import torch.distributed as dist

        os.environ["MASTER_ADDR"], os.environ["MASTER_PORT"] = "127.0.0.1", str(port)
        dist.init_process_group("gloo", rank=rank, world_size=world)
        ranks = TaskRanks(rank, world)
        for name, owner in (("sum_grads", TaskRanks), ("_merged", T)):
            original = getattr(owner, name)

            def timed(*a: Any, _f: Any = original, **kw: Any) -> Any:
                t0 = time.perf_counter()
                try:
                    return _f(*a, **kw)
                finally:
                    comm[0] += time.perf_counter() - t0

            setattr(owner, name, timed)
    stamps: list[tuple[float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        T.train_multitask(
            tasks=datas, model_cfg=preset.model, train_cfg=cfg, objective=objective, seed=0,
            out_dir=tmp, threads=args["threads"], ranks=ranks,
            on_metrics=lambda *_: stamps.append((time.perf_counter(), comm[0])),
        )  # fmt: skip
    if rank == 0:
        t = np.array(stamps)
        steps, comms = np.diff(t[:, 0]), np.diff(t[:, 1])  # the warm-up step starts the first
        Path(out).write_text(json.dumps({"s_per_step": float(np.median(steps)),
                                         "comm_s": float(np.median(comms))}))  # fmt: skip
    if world > 1:
        torch.distributed.destroy_process_group()


def measure(preset: str, batch: int, steps: int, workers: int, threads: int) -> dict[str, float]:
    """Median seconds per step (and of communication) of the group; `threads` per worker."""
    args = {"preset": preset, "batch": batch, "steps": steps, "threads": threads}
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp, "result.json"))
        if workers == 1:
            _run(0, 1, 0, args, out)
        else:
            import torch.multiprocessing as mp

            from orchestrator.executors.train_group import free_port

            mp.spawn(_run, args=(workers, free_port(), args, out), nprocs=workers, join=True)
        return json.loads(Path(out).read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="laptop-multitask")
    ap.add_argument("--batch", type=int, default=None, help="per task (default: the preset's)")
    ap.add_argument("--steps", type=int, default=8, help="timed steps after one warm-up")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--cores", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    preset = get_preset(args.preset)
    batch = args.batch or preset.train.batch_size
    flops = step_flops(args.preset, batch)
    workers = [int(x) for x in args.workers.split(",")]
    peaks = {t: matmul_peak(t) for t in sorted({max(1, args.cores // w) for w in workers})}
    print(
        f"preset {preset.name}: 4 tasks, batch {batch} per task, image {preset.model.image_size};"
        f" {flops / 1e9:.2f} GFLOP per step (forward + backward); fp32 matmul peak (2048^3 "
        "torch.mm): " + ", ".join(f"{v:.1f} GFLOP/s on {t} thread(s)" for t, v in peaks.items())
    )
    epoch_steps = preset.train.max_steps_per_epoch
    head = f"{'workers':>7} {'threads/worker':>14} {'s/step':>8} {'comm share':>10} "
    head += f"{'GFLOP/s':>8} {'of peak':>7}"
    if epoch_steps:
        head += f" {'s/epoch':>8}"
    print(head)
    for w in workers:
        threads = max(1, args.cores // w)
        r = measure(args.preset, batch, args.steps, w, threads)
        rate = flops / r["s_per_step"] / 1e9
        peak = w * peaks[threads]  # the peak of the same threads, summed over the workers
        line = (
            f"{w:>7} {threads:>14} {r['s_per_step']:>8.3f} {r['comm_s'] / r['s_per_step']:>10.1%}"
        )
        line += f" {rate:>8.1f} {rate / peak:>7.1%}"
        if epoch_steps:
            line += f" {r['s_per_step'] * epoch_steps:>8.0f}"
        print(line, flush=True)
    if epoch_steps:
        print(f"(an epoch: the preset's {epoch_steps} steps at the measured s/step)")


if __name__ == "__main__":
    main()
