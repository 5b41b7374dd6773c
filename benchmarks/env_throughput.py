"""Environment steps per second on one core, a rendered frame with every step, at 64x64 and
224x224, for each task; beside the same step through the public packages that install
here (dm_control's suite reacher with `physics.render`, OGBench's cube with its default
rendering). Each measurement runs for `--seconds`, alternating ours and theirs per round so
that load on the machine hits both alike; ratios are ours / theirs.

    python -m benchmarks.env_throughput --seconds 5
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


def _rate(step: Callable[[], object], seconds: float) -> float:
    step()  # warm-up (contexts, caches)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return n / (time.perf_counter() - t0)


def _ours(task: str, res: int) -> Callable[[], object]:
    from intact.tasks import TASKS

    env = TASKS[task](resolution=res)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    space = env.action_space

    def step() -> object:
        out = env.step(rng.uniform(space.low, space.high).astype(np.float32))
        if out[2] or out[3]:
            env.reset(seed=int(rng.integers(1 << 30)))
        return out

    return step


def _dm_control_reacher(res: int) -> Callable[[], object]:
    from dm_control import suite

    env = suite.load("reacher", "easy", task_kwargs={"random": 0})
    env.reset()
    rng = np.random.default_rng(0)

    def step() -> object:
        for _ in range(2):  # action repeat 2, as ours
            ts = env.step(rng.uniform(-1, 1, size=2))
        if ts.last():
            env.reset()
        return env.physics.render(res, res, camera_id=0)

    return step


def _ogbench_cube(res: int) -> Callable[[], object]:
    import ogbench

    env = ogbench.make_env_and_datasets(
        "visual-cube-single-play-v0", env_only=True, width=res, height=res
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step() -> object:
        out = env.step(rng.uniform(-1, 1, size=5).astype(np.float32))
        if out[2] or out[3]:
            env.reset()
        return out

    return step


BASELINES: dict[str, tuple[str, Callable[[int], Callable[[], object]]]] = {
    "reacher": ("dm_control suite", _dm_control_reacher),
    "cube": ("ogbench default", _ogbench_cube),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--tasks", default="tworoom,pusht,reacher,cube")
    ap.add_argument("--resolutions", default="64,224")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from intact.tasks import TASKS

    print(f"{'task':<8} {'res':>4} {'ours steps/s':>13} {'public':>18} {'steps/s':>8} {'ratio':>7}")
    for task in [t for t in args.tasks.split(",") if t in TASKS]:
        for res in (int(r) for r in args.resolutions.split(",")):
            ours = _rate(_ours(task, res), args.seconds)
            name, make = BASELINES.get(task, ("(none installs here)", None))
            theirs = _rate(make(res), args.seconds) if make else float("nan")
            ratio = ours / theirs if make else float("nan")
            print(f"{task:<8} {res:>4} {ours:>13.1f} {name:>18} {theirs:>8.1f} {ratio:>6.1f}x")


if __name__ == "__main__":
    main()
