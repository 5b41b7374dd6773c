"""What each job kind costs, estimated before anything runs (`intact plan` prints it).

The per-unit figures are measured on this project's 2-core CPU machine (one thread per job
unless said otherwise) and scale linearly in the counts a config gives; they order and size
work, they are not a promise. Where a figure was not measured (a GPU, the paper preset's
evaluation) the estimate says so by returning None rather than inventing one.

This module changes no artefact, so it is an interface module: editing it re-runs nothing
(`intact.provenance.INTERFACE_MODULES`)."""

from __future__ import annotations

from dataclasses import dataclass

# Seconds of one CPU core per dataset row (simulate + render at 32 px), from the four-task
# laptop runs: Cube's MuJoCo oracle step + render ~36 ms, Reacher ~2 ms, PushT ~1.2 ms
# (400 episodes of ~125 rows in 60 CPU-s), TwoRoom ~0.1 ms.
ROW_S = {"cube": 0.036, "reacher": 0.002, "pusht": 0.0012, "tworoom": 0.0001}
# Rendering grows with the pixels of a frame; the simulation does not. Share of a row that
# is rendering at 32 px (a guess where not measured: half).
RENDER_SHARE = {"cube": 0.5, "reacher": 0.7, "pusht": 0.5, "tworoom": 0.5}

# Core-seconds of one optimiser step, by preset (laptop: 0.13-0.17 s per step on one thread
# with two cells side by side, epoch-end diagnostics included: checkpoint times of the
# `matrices/laptop-4task.yaml` cells; laptop-multitask: 0.21 s on two threads; smoke: a few
# ms). The paper presets are GPU work: not measured here.
STEP_CORE_S = {"laptop": 0.145, "laptop-multitask": 0.42, "smoke": 0.005}

# Core-seconds of one planner solve for one episode at the laptop preset: pure CEM 300x30
# (9,000 candidate rollouts) took 1.1-1.2 s per solve and episode on one thread in the
# four-task matrix's PushT jobs (the records' planning_ms over planner_calls); Direct ~4 ms
# (README "Planner latency"). Other samplers are scaled by their model calls per solve.
SOLVE_CORE_S_PER_CALL = 1.15 / 9000
SOLVE_CORE_S_DIRECT = 0.004


@dataclass(frozen=True)
class Cost:
    """Core-seconds of one job; None where there is no measurement (GPU work included)."""

    core_s: float | None


def dataset_cost(task: str, episodes: int, max_steps: int, resolution: int) -> Cost:
    """Rows x per-row cost, the rendering share scaled by the frame's pixels."""
    per_row = ROW_S.get(task)
    if per_row is None:
        return Cost(None)
    share = RENDER_SHARE.get(task, 0.5)
    scale = (1 - share) + share * (resolution / 32) ** 2
    return Cost(rows(task, episodes, max_steps) * per_row * scale)


# The mean episode length as a share of `max_steps`, where measured (the laptop datasets of
# `matrices/laptop-4task.yaml`: PushT's expert ends a task in 122.9 of 300 rows on average,
# TwoRoom's at the goal in 43.7 of 100; Cube's and Reacher's episodes run to their cap).
FILL = {"pusht": 0.41, "tworoom": 0.44}


def rows(task: str, episodes: int, max_steps: int) -> float:
    return episodes * max_steps * FILL.get(task, 1.0)


def steps_per_epoch(
    task_rows: list[float],
    episodes: list[int],
    frames: int,
    batch: int,
    cap: int | None,
    fraction: float = 1.0,
) -> int:
    """Optimiser steps of one epoch: the largest task's training windows over the batch
    (`fraction` of the episodes train: every one, or the train split's share), capped by
    `max_steps_per_epoch`."""
    windows = [
        fraction * max(0.0, r - n * (frames - 1)) for r, n in zip(task_rows, episodes, strict=True)
    ]
    steps = max(1, int(max(windows) // batch))
    return min(steps, cap) if cap else steps


def train_cost(preset: str, steps: int) -> Cost:
    """Optimiser steps x per-step cost (a multitask step covers every task)."""
    per_step = STEP_CORE_S.get(preset)
    return Cost(steps * per_step if per_step is not None else None)


def evaluate_cost(
    preset: str, episodes: int, solves_per_episode: int, model_calls_per_solve: int
) -> Cost:
    """Episodes x solves x per-solve cost (a Direct solve, or model calls of a sampler)."""
    if preset not in ("laptop", "smoke"):
        return Cost(None)
    per_solve = (
        SOLVE_CORE_S_DIRECT
        if model_calls_per_solve <= 1
        else model_calls_per_solve * SOLVE_CORE_S_PER_CALL
    )
    return Cost(episodes * solves_per_episode * per_solve)


# Core-seconds of one `analyze` job (one checkpoint x task) at the laptop preset, per family
# at its default sizes (512 geometry frames, 2,000 + 500 probe rows, 64 windows): the process
# CPU time of one job of that family alone on one thread (checkpoint and dataset loading
# included), the largest over the four tasks' goal-INTACT checkpoints of
# `matrices/laptop-4task.yaml` (Reacher's family 2.38 s, its probes 0.71, its actor 0.72, its
# geometry 0.49; the other tasks 0.2-0.6 s each). Other presets: not measured.
ANALYZE_CORE_S: dict[str, dict[str, float]] = {
    "laptop": {"geometry": 0.5, "probes": 0.7, "actor": 0.7, "family": 2.4},
}


def analyze_cost(preset: str, families: list[str], windows: int) -> Cost:
    """The families' measured costs (the actor families scale with the windows)."""
    per = ANALYZE_CORE_S.get(preset)
    if per is None or any(f not in per for f in families):
        return Cost(None)
    scale = {"actor": windows / 64, "family": windows / 64}
    return Cost(sum(per[f] * scale.get(f, 1.0) for f in families))
