"""Direct against pure CEM 300x30 on the same checkpoint: median milliseconds per replan
(one episode, batch 1) and their ratio. The paper reports ~300x (1.48 s vs 4.8 ms on a GPU).

    python -m benchmarks.planner_latency [--checkpoint PATH] [--repeats N] [--presets laptop,paper]

With --checkpoint the trained model is timed; each preset named in --presets is also timed
at its architecture with random weights (a planner's cost does not depend on the values).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from intact.models.world import WorldModel
from intact.planners import PlanningContext, make_planner
from intact.presets import get_preset
from intact.train import load_checkpoint


def _ctx(model: WorldModel, seed: int) -> PlanningContext:
    g = torch.Generator().manual_seed(seed)
    d, blk, n = model.cfg.latent_dim, model.cfg.block_dim, model.cfg.history
    return PlanningContext(
        model=model,
        z_hist=torch.randn(1, n, d, generator=g),
        a_hist=torch.randn(1, n - 1, blk, generator=g),
        a_prev=torch.randn(1, blk, generator=g),
        z_goal=torch.randn(1, d, generator=g),
        generator=torch.Generator().manual_seed(seed),
        action_low=-torch.ones(model.cfg.action_dim),
        action_high=torch.ones(model.cfg.action_dim),
    )


def _timed(planner, ctx: PlanningContext) -> float:
    t0 = time.perf_counter()
    planner.plan(ctx)
    return (time.perf_counter() - t0) * 1000


def compare(label: str, model: WorldModel, repeats: int, cem_repeats: int) -> None:
    """Interleaves the two planners (one CEM solve after every repeats/cem_repeats Direct
    solves) so both see the same machine conditions; reports both medians."""
    model.eval()
    direct = make_planner("direct")
    cem = make_planner("pure_cem", samples=300, iterations=30)
    _timed(direct, _ctx(model, 0)), _timed(cem, _ctx(model, 0))  # warm-up
    every = max(1, repeats // cem_repeats)
    d_ms, c_ms = [], []
    for i in range(repeats):
        d_ms.append(_timed(direct, _ctx(model, i + 1)))
        if i % every == 0 and len(c_ms) < cem_repeats:
            c_ms.append(_timed(cem, _ctx(model, i + 1)))
    md, mc = statistics.median(d_ms), statistics.median(c_ms)
    print(
        f"{label:<34} direct {md:8.2f} ms   pure_cem 300x30 {mc:10.1f} ms   "
        f"ratio {mc / md:7.0f}x   (n={len(d_ms)}/{len(c_ms)})"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--presets", default="laptop,paper")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--cem-repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch 1 per replan")
    if args.checkpoint:
        model, meta = load_checkpoint(args.checkpoint)
        compare(
            f"checkpoint ({meta.get('preset', '?')}, {meta['objective']['name']})",
            model,
            args.repeats,
            args.cem_repeats,
        )
    for name in filter(None, args.presets.split(",")):
        torch.manual_seed(0)
        compare(
            f"preset {name} (random weights)",
            WorldModel(get_preset(name).model),
            args.repeats,
            max(2, args.cem_repeats // (5 if name == "paper" else 1)),
        )


if __name__ == "__main__":
    with torch.inference_mode():
        main()
