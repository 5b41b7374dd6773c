"""Per task and protocol: the share of evaluation pairs solved before acting, and the random
policy's success, beside the paper's table `clear_floor`.

The random planner ignores the model, so any checkpoint of the dataset's resolution serves
the evaluator (it only encodes frames); one is trained here in seconds with the `smoke`
preset. Datasets come from a store (`--store`, e.g. the laptop-4task matrix's) or are
generated with the laptop preset's data settings (`--generate DIR`).

    python -m benchmarks.protocol_floors --store runs/laptop-4task --episodes 100
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch  # noqa: F401 - before any MuJoCo GL context

# The paper's table clear_floor: initially solved, historical random, moderate random (%).
PAPER = {
    "pusht": (0.22, 4.00, 4.00),
    "cube": (38.38, 49.00, 15.67),
    "reacher": (0.57, 13.00, 4.33),
    "tworoom": (8.82, 26.00, 6.67),
}
PROTOCOLS = ("official", "moderate", "strict")


def _datasets(store: Path) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for man in sorted((store / "datasets").glob("*/manifest.json")):
        task = json.loads(man.read_text())["task"]
        found.setdefault(task, man.parent)
    return found


def _probe_checkpoint(dataset_dir: Path, out: Path) -> Path:
    from intact.jobs import train_job
    from intact.presets import get_preset

    smoke = get_preset("smoke")
    res = train_job(
        dataset_dir=dataset_dir,
        out_dir=out,
        preset=replace(smoke, train=replace(smoke.train, epochs=1, max_steps_per_epoch=2)),
        objective="lewm",
        seed=0,
    )
    return res.checkpoints[-1].path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--store", type=Path, help="a run store holding the tasks' datasets")
    ap.add_argument("--generate", type=Path, help="generate laptop-preset datasets here instead")
    ap.add_argument("--tasks", default="pusht,cube,reacher,tworoom")
    ap.add_argument("--episodes", type=int, default=100, help="pairs per evaluation seed")
    ap.add_argument("--seeds", default="0,1,42")
    args = ap.parse_args()

    from intact.data.hdf5 import EpisodeDataset
    from intact.data.manifest import load_manifest
    from intact.jobs import dataset_job, evaluate_job
    from intact.tasks import TASKS

    tasks = [t for t in args.tasks.split(",") if t]
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.store:
        dirs = _datasets(args.store)
    elif args.generate:
        dirs = {}
        for t in tasks:
            dataset_job(args.generate / t, task=t, preset="laptop", seed=0, workers=2)
            dirs[t] = args.generate / t
    else:
        ap.error("give --store or --generate")
    missing = [t for t in tasks if t not in dirs]
    if missing:
        ap.error(f"no dataset for {missing} in {args.store}")

    rows = []
    for task in tasks:
        t0 = time.perf_counter()
        ddir = dirs[task]
        man = load_manifest(ddir / "manifest.json")
        states = EpisodeDataset(man.dataset_path)["state"]
        module = __import__(f"intact.tasks.{task}", fromlist=["success"])
        pairs = np.concatenate([man.pairs("official", s)[: args.episodes] for s in seeds])
        # the official (row-uniform) pairs already solved before acting, under each predicate
        solved = {
            p: 100.0 * float(np.mean([module.success(states[a], states[b], p) for a, b in pairs]))
            for p in getattr(TASKS[task], "PROTOCOLS", ("official",))
        }
        ckpt = _probe_checkpoint(ddir, ddir.parent / f".probe-{task}")
        rates = {}
        for protocol in PROTOCOLS:
            if protocol not in getattr(TASKS[task], "PROTOCOLS", ("official",)):
                continue
            recs = [
                r
                for s in seeds
                for r in evaluate_job(
                    checkpoint=ckpt,
                    dataset_dir=ddir,
                    planner="random",
                    protocol=protocol,
                    eval_seed=s,
                    episodes=args.episodes,
                )
            ]
            rates[protocol] = 100.0 * float(np.mean([r["success"] for r in recs]))
        rows.append((task, solved, rates, time.perf_counter() - t0))

    print(
        "task     solved at start (official pairs) under official / moderate / strict predicates"
        " | random success official / moderate / strict | paper: solved, historical random, "
        "moderate random"
    )
    nan = float("nan")
    for task, solved, rates, secs in rows:
        p = PAPER.get(task, (nan,) * 3)
        sol = " / ".join(f"{solved.get(k, nan):.2f}" for k in PROTOCOLS)
        rnd = " / ".join(f"{rates.get(k, nan):.2f}" for k in PROTOCOLS)
        print(
            f"{task:<8} {sol} | {rnd} | {p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}"
            f"   ({secs:.0f} s, {len(seeds)} x {args.episodes} pairs)"
        )


if __name__ == "__main__":
    main()
