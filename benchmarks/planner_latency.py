"""Planner-side latency per solve for every planner, side by side, and pure-CEM scaling.

    python -m benchmarks.planner_latency [--checkpoint PATH --dataset-dir DIR]
        [--pairs 20] [--threads N] [--scaling] [--preset laptop|paper]

`--preset laptop` (the default) times every planner setting of the paper's planner matrix
(matrices/planner-matrix.yaml) plus actor-initialised CEM 300x30 and one-shot on one
goal-INTACT checkpoint and the same start/goal pairs: each pair's solve of every planner
runs back to back, so all planners see the same machine conditions. A solve is one
planner call for one episode (batch 1) from the pair's real history (up to `history`
encoded frames and the executed blocks between them). Without `--checkpoint` a laptop
checkpoint is built once under `--work-dir` (a small TwoRoom dataset, a short training
run: about 15 s on 2 cores); it learns little, but a planner's cost
does not depend on how good the weights are. Prints median and p90 milliseconds, the
candidates, cost calls and sampled sequences per solve (from the traces), each
median's ratio to Direct, and the GFLOP of a solve with its rate against the fp32 matmul
peak of the same threads; `--scaling` adds pure CEM's time over a K x I grid.

`--preset paper` times Direct and pure CEM 300x30 on a randomly initialised paper-size
model (ViT-Tiny/14 at 224, 6-layer predictor) from random latents: CPU figures.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmarks.train_step import matmul_peak
from intact.models.world import WorldModel
from intact.planners import Planner, PlanningContext, make_planner
from intact.presets import get_preset

ROOT = Path(__file__).resolve().parent.parent
MATRIX = ROOT / "matrices" / "planner-matrix.yaml"
# Planners of issue 6 that the paper's matrix does not run.
EXTRA: dict[str, dict[str, Any]] = {
    "actor_cem_k300_i30": {"planner": "actor_cem"},
    "one_shot_k128": {"planner": "one_shot"},
}


@dataclass
class Row:
    name: str
    ms: list[float]
    candidates: int
    cost_calls: int
    sampled: int
    flops: list[float] = field(default_factory=list)  # each pair's solve: its matmuls


def settings(matrix: Path) -> dict[str, dict[str, Any]]:
    from orchestrator.matrix.load import load_matrix

    return {**dict(load_matrix(matrix).spec.eval.planners), **EXTRA}


def build_checkpoint(work: Path, episodes: int, steps: int) -> tuple[Path, Path]:
    """A quickly trained laptop goal-INTACT TwoRoom checkpoint and its dataset, reused when
    `work` already holds them."""
    from intact.contract import MANIFEST_FILE
    from intact.jobs import dataset_job, train_job

    data_dir, train_dir = work / "data", work / "train"
    if not (data_dir / MANIFEST_FILE).exists():
        t0 = time.perf_counter()
        dataset_job(data_dir, task="tworoom", preset="laptop", episodes=episodes)
        print(f"built dataset ({episodes} episodes) in {time.perf_counter() - t0:.0f} s")
    ckpt = train_dir / "epoch_1.pt"
    if not ckpt.exists():
        t0 = time.perf_counter()
        train_job(
            dataset_dir=data_dir,
            out_dir=train_dir,
            preset="laptop",
            objective="goal_intact",
            seed=0,
            train_overrides={"epochs": 1, "max_steps_per_epoch": steps},
        )
        print(f"trained checkpoint ({steps} steps) in {time.perf_counter() - t0:.0f} s")
    return ckpt, data_dir


def pair_contexts(model: WorldModel, dataset_dir: Path, n: int) -> list[PlanningContext]:
    """One batch-1 context per official evaluation-seed-0 pair: the start frame with up to
    `history - 1` earlier frames of its episode, one block apart, and the dataset's actions
    between them; the goal frame."""
    from intact.contract import MANIFEST_FILE
    from intact.data.hdf5 import EpisodeDataset
    from intact.data.manifest import load_manifest

    man = load_manifest(dataset_dir / MANIFEST_FILE)
    ds = EpisodeDataset(man.dataset_path)
    pixels, actions, episode = ds["pixels"], ds["action"], ds["episode_idx"]
    cfg = model.cfg
    blk = cfg.action_block
    out = []
    for s, g in man.pairs("official", 0)[:n]:
        s, g = int(s), int(g)
        rows = [s]
        while (
            len(rows) < cfg.history and rows[0] - blk >= 0 and episode[rows[0] - blk] == episode[s]
        ):
            rows.insert(0, rows[0] - blk)
        frames = torch.from_numpy(np.stack([pixels[r] for r in rows] + [pixels[g]]))
        z = model.encode(frames)
        acts = [torch.from_numpy(np.asarray(actions[r : r + blk])) for r in rows[:-1]]
        a_hist = (
            model.normalize_block(torch.stack(acts)).unsqueeze(0)
            if acts
            else torch.zeros(1, 0, cfg.block_dim)
        )
        a_prev = a_hist[:, -1] if acts else model.zero_action_block(1)
        out.append(_ctx(model, z[:-1].unsqueeze(0), a_hist, a_prev, z[-1:], len(out)))
    return out


def random_contexts(model: WorldModel, n: int) -> list[PlanningContext]:
    """Random latents with a full history: for random weights, where no pair means more."""
    cfg = model.cfg
    out = []
    for i in range(n):
        g = torch.Generator().manual_seed(i)
        d, blk, h = cfg.latent_dim, cfg.block_dim, cfg.history
        out.append(
            _ctx(
                model,
                torch.randn(1, h, d, generator=g),
                torch.randn(1, h - 1, blk, generator=g),
                torch.randn(1, blk, generator=g),
                torch.randn(1, d, generator=g),
                i,
            )
        )
    return out


def _ctx(
    model: WorldModel,
    z: torch.Tensor,
    a: torch.Tensor,
    prev: torch.Tensor,
    goal: torch.Tensor,
    seed: int,
) -> PlanningContext:
    return PlanningContext(
        model=model,
        z_hist=z,
        a_hist=a,
        a_prev=prev,
        z_goal=goal,
        generators=[torch.Generator().manual_seed(seed)],
        action_low=-torch.ones(model.cfg.action_dim),
        action_high=torch.ones(model.cfg.action_dim),
    )


def _fresh(ctx: PlanningContext) -> PlanningContext:
    """The same pair with a new trace and a reseeded generator, so every planner solves it
    from the same state."""
    return _ctx(
        ctx.model,
        ctx.z_hist,
        ctx.a_hist,
        ctx.a_prev,
        ctx.z_goal,
        int(ctx.generators[0].initial_seed()),
    )


def solve_ms(planner: Planner, ctx: PlanningContext) -> tuple[float, PlanningContext]:
    c = _fresh(ctx)
    t0 = time.perf_counter()
    planner.plan(c)
    return (time.perf_counter() - t0) * 1000.0, c


def solve_flops(planner: Planner, ctx: PlanningContext) -> float:
    """The FLOPs of one solve (its matmuls), counted outside the timed solves."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        planner.plan(_fresh(ctx))
    return float(counter.get_total_flops())


def side_by_side(
    planners: dict[str, Planner], contexts: list[PlanningContext], warm_up: bool = True
) -> list[Row]:
    """Every planner once per pair, in turn; one warm-up solve each first (unless the caller
    warmed the kernels up itself). A solve's matmuls depend on the lengths of its history
    (a pair near an episode's start has fewer frames) and on the candidates and cost calls
    its trace counts, so one untimed solve of each such kind counts its FLOPs."""
    if warm_up:
        for p in planners.values():
            solve_ms(p, contexts[0])
    rows = {n: Row(n, [], 0, 0, 0) for n in planners}
    counted: dict[tuple[Any, ...], float] = {}
    for ctx in contexts:
        for name, p in planners.items():
            ms, c = solve_ms(p, ctx)
            r = rows[name]
            r.ms.append(ms)
            r.candidates, r.cost_calls, r.sampled = (
                c.trace.candidates,
                c.trace.cost_calls,
                c.trace.sampled,
            )
            kind = (name, ctx.z_hist.shape, ctx.a_hist.shape, r.candidates, r.cost_calls)
            if kind not in counted:
                counted[kind] = solve_flops(p, ctx)
            r.flops.append(counted[kind])
    return list(rows.values())


def p90(xs: list[float]) -> float:
    return float(np.percentile(xs, 90))


def print_table(rows: list[Row], label: str, peak: float) -> None:
    """One row per planner: the median GFLOP of a solve, and the median over pairs of each
    solve's GFLOP/s, against the fp32 matmul peak of the same threads measured in this run
    (`peak`, GFLOP/s)."""
    base = statistics.median(next(r for r in rows if r.name == "direct").ms)
    print(f"\n{label}")
    print(f"fp32 matmul peak (2048^3 torch.mm): {peak:.1f} GFLOP/s on {torch.get_num_threads()}"
          " thread(s)")  # fmt: skip
    head = (
        f"{'planner':<20} {'median ms':>10} {'p90 ms':>10} {'x Direct':>9} "
        f"{'candidates':>10} {'cost calls':>10} {'sampled':>8} {'n':>4} "
        f"{'GFLOP':>8} {'GFLOP/s':>8} {'of peak':>7}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        med = statistics.median(r.ms)
        rate = statistics.median(f / ms / 1e6 for f, ms in zip(r.flops, r.ms, strict=True))
        print(
            f"{r.name:<20} {med:>10.2f} {p90(r.ms):>10.2f} {med / base:>9.1f} "
            f"{r.candidates:>10} {r.cost_calls:>10} {r.sampled:>8} {len(r.ms):>4} "
            f"{statistics.median(r.flops) / 1e9:>8.3f} {rate:>8.1f} {rate / peak:>7.1%}"
        )


def scaling(
    model: WorldModel,
    contexts: list[PlanningContext],
    repeats: int,
    ks: tuple[int, ...] = (32, 128, 300),
    its: tuple[int, ...] = (1, 3, 10, 30),
) -> None:
    """Pure CEM's median ms per solve over samples K x iterations I (elites K/10)."""
    print("\npure CEM scaling: median ms per solve (ms per 1,000 candidates)")
    corner = "K \\ I"
    print(f"{corner:<8}" + "".join(f"{i:>18}" for i in its))
    for k in ks:
        cells = []
        for i in its:
            p = make_planner("pure_cem", samples=k, iterations=i, elites=max(1, k // 10))
            solve_ms(p, contexts[0])
            ms = statistics.median(
                solve_ms(p, contexts[j % len(contexts)])[0] for j in range(repeats)
            )
            cells.append(f"{ms:>9.1f} ({1000 * ms / (k * i):>5.1f})")
        print(f"{k:<8}" + "".join(f"{c:>18}" for c in cells))


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} CPUs"


def _time_planners(args: argparse.Namespace, ckpt: Path | None, data_dir: Path | None) -> None:
    if args.preset == "paper" or ckpt is None or data_dir is None:
        torch.manual_seed(0)
        model = WorldModel(get_preset("paper").model).eval()
        contexts = random_contexts(model, args.paper_repeats)
        planners = {
            "direct": make_planner("direct"),
            "pure_cem_k300_i30": make_planner("pure_cem"),
        }
        # a solve of CEM 300x30 takes minutes here: warm up with one iteration of it
        solve_ms(planners["direct"], contexts[0])
        solve_ms(make_planner("pure_cem", iterations=1), contexts[0])
        rows = side_by_side(planners, contexts, warm_up=False)
        label = "CPU, paper preset, random weights, random latents (full history)"
        print_table(rows, label, matmul_peak(torch.get_num_threads()))
    else:
        from intact.train import load_checkpoint

        model, meta = load_checkpoint(ckpt)
        contexts = pair_contexts(model, data_dir, args.pairs)
        planners = {n: make_planner(n, **e) for n, e in settings(args.matrix).items()}
        rows = side_by_side(planners, contexts)
        label = (
            f"CPU, {meta.get('preset', '?')} preset, {meta['objective']['name']}, "
            f"{len(contexts)} official pairs of {data_dir}"
        )
        print_table(rows, label, matmul_peak(torch.get_num_threads()))
        if args.scaling:
            ks = tuple(int(k) for k in args.scaling_samples.split(","))
            its = tuple(int(i) for i in args.scaling_iterations.split(","))
            scaling(model, contexts, args.scaling_repeats, ks, its)


def main() -> None:
    """Builds (trains) the laptop checkpoint when none is given, then times every planner
    under inference mode, as an evaluation plans."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", choices=("laptop", "paper"), default="laptop")
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--dataset-dir", type=Path, default=None, help="the checkpoint's dataset")
    ap.add_argument("--work-dir", type=Path, default=ROOT / "runs" / "bench-planner-latency")
    ap.add_argument("--build-episodes", type=int, default=300)
    ap.add_argument("--build-steps", type=int, default=300)
    ap.add_argument("--matrix", type=Path, default=MATRIX)
    ap.add_argument("--pairs", type=int, default=20)
    ap.add_argument("--paper-repeats", type=int, default=3)
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--scaling-repeats", type=int, default=5)
    ap.add_argument("--scaling-samples", default="32,128,300", help="the grid's K values")
    ap.add_argument("--scaling-iterations", default="1,3,10,30", help="the grid's I values")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch 1 per solve")
    print(f"before: {load()}")
    t0 = time.perf_counter()
    ckpt = data_dir = None
    if args.preset == "laptop":
        if args.checkpoint is None:
            ckpt, data_dir = build_checkpoint(args.work_dir, args.build_episodes, args.build_steps)
        elif args.dataset_dir is None:
            raise SystemExit("--checkpoint needs --dataset-dir (its start/goal pairs)")
        else:
            ckpt, data_dir = args.checkpoint, args.dataset_dir
    with torch.inference_mode():
        _time_planners(args, ckpt, data_dir)
    print(f"\nafter: {load()}; {time.perf_counter() - t0:.0f} s in all")


if __name__ == "__main__":
    main()
