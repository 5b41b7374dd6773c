"""Seconds per optimiser step of a preset's training, through the real training loop
(`intact.train.train` / `train_multitask`) on synthetic frames at the preset's resolution
and the four tasks' action dimensions, and the step's achieved GFLOP/s against this
machine's fp32 matmul peak at the same threads (a step's FLOPs counted by torch's
FlopCounterMode on one forward and backward of its batches; the peak is a 2048^3 `torch.mm`).

The paper's multitask preset (ViT-Tiny/14 at 224, batch 256 per task, four tasks) is built
at full size and stepped at the per-task batches given by `--batches`; its full batch of
6,144 frames per task step does not fit a 24 GiB CPU host (activations grow ~0.8 GiB per
two windows per task, measured below), so the figure for 256 is a straight-line fit through
the measured batches, printed as such. On a GPU node, `--batches 256` measures it.

    python -m benchmarks.train_step --preset paper-multitask --batches 2,4,8 --steps 2
    python -m benchmarks.train_step --preset laptop-multitask --batches 32 --steps 10
    python -m benchmarks.train_step --preset laptop --batches 64 --steps 30 --threads 1
    python -m benchmarks.train_step --preset laptop --batches 64 --steps 10 --threads 1 --profile

`--profile` runs the loop once more under torch's profiler and prints where the steps' CPU
time goes, by class of operator (each operator's own time, `OP_CLASSES`). `--against-plain
ROUNDS` and `--against-system-heap ROUNDS` time the step against the plain formulas it
replaced and against glibc's own heap thresholds, taking turns.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch

from intact.cells import resolve_objective
from intact.heap import HEAP_VARIABLE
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


def measure(
    preset_name: str, batch: int, steps: int, threads: int, precision: str | None = None
) -> dict[str, float]:
    """Median seconds per step over `steps` steps after one warm-up step (in `precision`,
    default the preset's)."""
    preset = get_preset(preset_name)
    cfg = replace(
        preset.train,
        precision=precision or preset.train.precision,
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
    faults: list[int] = []

    def stamp(*_: object) -> None:
        stamps.append(time.perf_counter())
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt)

    with tempfile.TemporaryDirectory() as out:
        common = {
            "model_cfg": preset.model,
            "train_cfg": cfg,
            "objective": objective,
            "seed": 0,
            "out_dir": out,
            "on_metrics": stamp,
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
        # the kernel's page faults a step (minor: pages mapped and zeroed for the heap)
        "faults_per_step": (faults[-1] - faults[0]) / max(1, len(faults) - 1),
        "wall_s": wall,
        "max_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
    }


def step_flops(preset_name: str, batch: int) -> float:
    """FLOPs of one optimiser step's forward and backward: every task's batch of `batch`
    windows (one task, PushT's actions, for a single-task preset), as `measure` steps it."""
    from torch.utils.flop_counter import FlopCounterMode

    from intact.data.windows import build_windows, gather_window
    from intact.models.multitask import MultiTaskWorldModel, task_configs
    from intact.models.world import WorldModel
    from intact.objectives import compute_losses

    preset = get_preset(preset_name)
    frames = preset.train.frames
    block = preset.model.action_block
    objective = resolve_objective("goal_intact", None, preset.objective_defaults)
    tasks = list(ACTION_DIMS) if preset.multitask else ["pusht"]
    if preset.multitask:
        model = MultiTaskWorldModel(task_configs(preset.model, ACTION_DIMS))
        heads = {t: model.head(t) for t in tasks}
    else:
        heads = {"pusht": WorldModel(replace(preset.model, action_dim=ACTION_DIMS["pusht"]))}
    gen = torch.Generator().manual_seed(0)
    with FlopCounterMode(display=False) as counter:
        for t in tasks:
            d = _task(t, ACTION_DIMS[t], preset.model.image_size, batch, frames, block)
            head = heads[t]
            index = build_windows(d.ep_len, d.ep_offset, d.train_episodes, frames, block)
            px, acts, prev = gather_window(
                d.pixels, d.actions, index, np.arange(batch), frames, block
            )
            z = head.encode(torch.from_numpy(px))
            a = head.normalize_block(torch.from_numpy(acts))
            a_prev = head.normalize_block(torch.from_numpy(prev))
            losses = compute_losses(
                head, objective, z.float(), a, a_prev, gen, preset.train.sigreg_projections
            )
            losses.total.backward()
    return float(counter.get_total_flops())


def matmul_peak(threads: int, n: int = 2048, reps: int = 5) -> float:
    """fp32 GFLOP/s of an n x n matmul with `threads` threads (best of `reps`)."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best = min(_timed(lambda: torch.mm(a, b)) for _ in range(reps))
    return 2 * n**3 / best / 1e9


def _timed(f: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def _aten(names: str) -> tuple[str, ...]:
    return tuple(f"aten::{n}" for n in names.split())


# Operator classes of a step's profile, by aten operator name (a name's `_`-suffixed
# variants included, such as `_foreach_mul_`); whatever matches none is the last row.
OP_CLASSES: dict[str, tuple[str, ...]] = {
    "matmul (mm, addmm, bmm)": _aten("mm addmm bmm baddbmm"),
    "convolution (patch embedding)": _aten(
        "mkldnn_convolution convolution_backward _slow_conv2d_forward _slow_conv2d_backward"
    ),
    "optimizer (AdamW)": _aten("_foreach"),
    "normalisation": _aten(
        "native_layer_norm native_layer_norm_backward native_batch_norm native_batch_norm_backward"
    ),
    "softmax, gelu, silu": _aten(
        "_softmax _softmax_backward_data gelu gelu_backward silu silu_backward"
    ),
    "elementwise (add, mul, div, sin, cos, ...)": _aten(
        "add mul div sub pow exp neg sqrt rsqrt cos sin where masked_fill clamp abs log addcmul"
        " addcdiv lerp"
    ),
    "copies and layout (copy_, cat, fill_, index)": _aten(
        "copy_ cat clone contiguous index index_select gather fill_ zero_ zeros empty stack"
    ),
    "reductions (sum, mean, norm)": _aten("sum mean linalg_vector_norm var std max min"),
}
OTHER = "everything else (autograd, views, Python)"


def op_class(name: str) -> str:
    for label, names in OP_CLASSES.items():
        if any(name == n or name.startswith(n + "_") for n in names):
            return label
    return OTHER


def profile_classes(
    preset_name: str, batch: int, steps: int, threads: int, precision: str | None = None
) -> dict[str, float]:
    """Self CPU seconds by operator class over `measure`'s loop (its warm-up step included)."""
    from torch.profiler import profile

    with profile() as prof:
        measure(preset_name, batch, steps, threads, precision)
    out = dict.fromkeys([*OP_CLASSES, OTHER], 0.0)
    for e in prof.key_averages():
        out[op_class(e.key)] += e.self_cpu_time_total / 1e6
    return out


def against_plain(preset: str, batch: int, args: argparse.Namespace, precision: str) -> None:
    """The step with the training code's formulas and with the plain ones
    (`benchmarks.plain_formulas`: the same bytes, and the encoder's same function), taking
    turns round by round, so that a change in the machine's speed moves both."""
    from benchmarks.plain_formulas import plain_formulas

    quick: list[float] = []
    plain: list[float] = []
    print(f"\nagainst the plain formulas, batch {batch}, {args.steps} steps a round:")
    print(f"{'round':>5} {'quick s/step':>12} {'plain s/step':>12} {'plain/quick':>11}")
    for k in range(args.against_plain):
        q = measure(preset, batch, args.steps, args.threads, precision)["s_per_step"]
        with plain_formulas():
            p = measure(preset, batch, args.steps, args.threads, precision)["s_per_step"]
        quick.append(q)
        plain.append(p)
        print(f"{k + 1:>5} {q:>12.4f} {p:>12.4f} {p / q:>11.3f}")
    mq, mp = float(np.median(quick)), float(np.median(plain))
    ratios = [p / q for p, q in zip(plain, quick, strict=True)]
    print(
        f"median {mq:>11.4f} {mp:>12.4f} {mp / mq:>11.3f}  "
        f"(median of the rounds' ratios {float(np.median(ratios)):.3f})"
    )


def against_system_heap(preset: str, batch: int, args: argparse.Namespace) -> None:
    """The step with the heap kept (`intact.heap`, as jobs run) and with glibc's own
    thresholds (`INTACT_HEAP=system`), each round one fresh process of each, taking turns
    in order: the allocator's settings last for a process's life."""
    cmd = [sys.executable, "-m", "benchmarks.train_step", "--preset", preset, "--batches",
           str(batch), "--steps", str(args.steps), "--threads", str(args.threads),
           "--step-only"]  # fmt: skip
    if args.precision:
        cmd += ["--precision", args.precision]
    runs: dict[str, list[dict[str, float]]] = {"keep": [], "system": []}
    print(f"\nagainst glibc's own heap thresholds, batch {batch}, {args.steps} steps a round:")
    print(f"{'round':>5} {'kept s/step':>11} {'faults':>7} {'system s/step':>13} {'faults':>7} "
          f"{'system/kept':>11}")  # fmt: skip
    for k in range(args.against_system_heap):
        order = ("keep", "system") if k % 2 == 0 else ("system", "keep")
        for heap in order:
            env = {**os.environ, HEAP_VARIABLE: heap}
            out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
            runs[heap].append(json.loads(out.stdout.strip().splitlines()[-1]))
        kept, system = runs["keep"][-1], runs["system"][-1]
        print(f"{k + 1:>5} {kept['s_per_step']:>11.4f} {kept['faults_per_step']:>7.0f} "
              f"{system['s_per_step']:>13.4f} {system['faults_per_step']:>7.0f} "
              f"{system['s_per_step'] / kept['s_per_step']:>11.3f}")  # fmt: skip
    ratios = [s["s_per_step"] / k["s_per_step"] for k, s in zip(*runs.values(), strict=True)]
    print(f"median of the rounds' ratios {float(np.median(ratios)):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="paper-multitask")
    ap.add_argument("--batches", default="2,4,8", help="per-task batch sizes to step")
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--profile", action="store_true", help="where a step's time goes")
    ap.add_argument(
        "--precision",
        choices=("fp32", "bf16"),
        default=None,
        help="autocast precision (default the preset's: bf16 for the paper presets, which a "
        "CPU without bf16 instructions computes far below its fp32 peak)",
    )
    ap.add_argument(
        "--against-plain",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="time the first batch's step against the plain formulas it replaced "
        "(benchmarks.plain_formulas), taking turns for ROUNDS rounds in this process",
    )
    ap.add_argument(
        "--against-system-heap",
        type=int,
        default=0,
        metavar="ROUNDS",
        help="time the first batch's step with the heap kept (as jobs run, intact.heap) "
        "against glibc's own thresholds, one process of each a round",
    )
    ap.add_argument("--step-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    preset = get_preset(args.preset)
    precision = args.precision or preset.train.precision
    if args.step_only:  # one line of JSON for against_system_heap's rounds
        batch = int(args.batches.split(",")[0])
        print(json.dumps(measure(args.preset, batch, args.steps, args.threads, precision)))
        return
    print(
        f"preset {preset.name}: image {preset.model.image_size}, batch {preset.train.batch_size}"
        f" per task, {'4 tasks (shared encoder)' if preset.multitask else '1 task'}, "
        f"{args.threads} CPU threads, precision {precision}"
    )
    rows = [
        measure(args.preset, int(b), args.steps, args.threads, precision)
        for b in args.batches.split(",")
    ]
    peak = matmul_peak(args.threads)
    print(f"fp32 matmul peak (2048^3 torch.mm): {peak:.1f} GFLOP/s on {args.threads} thread(s)")
    print(
        f"{'batch/task':>10} {'s/step':>8} {'first step s':>12} {'max RSS GiB':>11} "
        f"{'GFLOP/step':>10} {'GFLOP/s':>8} {'of peak':>7}"
    )
    for r in rows:
        flops = step_flops(args.preset, r["batch"])
        rate = flops / r["s_per_step"] / 1e9
        print(
            f"{r['batch']:>10} {r['s_per_step']:>8.3f} {r['first_step_s']:>12.2f} "
            f"{r['max_rss_gib']:>11.1f} {flops / 1e9:>10.2f} {rate:>8.1f} {rate / peak:>7.1%}"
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
    if args.against_system_heap:
        against_system_heap(args.preset, int(args.batches.split(",")[0]), args)
    if args.against_plain:
        against_plain(args.preset, int(args.batches.split(",")[0]), args, precision)
    if args.profile:
        batch = int(args.batches.split(",")[0])
        spent = profile_classes(args.preset, batch, args.steps, args.threads, precision)
        total = sum(spent.values())
        print(f"\nwhere the CPU goes, batch {batch}, {args.steps + 1} steps (operators' own time):")
        print(f"{'share':>6} {'CPU s':>7}  operator class")
        for label, sec in sorted(spent.items(), key=lambda kv: -kv[1]):
            print(f"{sec / total:>6.1%} {sec:>7.2f}  {label}")


if __name__ == "__main__":
    main()
