"""Closed-loop evaluation of one checkpoint with one planner, protocol and evaluation seed.

All episodes of the call run in lockstep so each planner call is batched over the episodes
still running; an episode stops at its first success (the official "first hit" rule) or
when its step budget is spent. One record per episode carries the fields of the record
contract (`intact.contract.RECORD_FIELDS`) that the orchestrator and `results` rely on.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest, pair_set_name, sha256_file
from intact.planners import (
    PlanningContext,
    PlanTrace,
    episode_generator,
    make_planner,
    resolve_setting,
)
from intact.provenance import code_version
from intact.tasks import TASKS
from intact.train import load_checkpoint

# Bumped whenever a protocol's predicate or pair rule changes, so old records never pool
# silently with new ones.
# The named, versioned evaluators. A protocol fixes the pairs (see intact.data.manifest:
# official = row-uniform with initially solved pairs kept; the CLEAR ones episode-uniform,
# clean pairs only), the task's per-step predicate and how many consecutive successful steps
# count (the task's HOLDS). Bump a version whenever any of that changes.
EVALUATOR_VERSIONS: dict[str, str] = {
    "official": "official/1",
    "moderate": "clear-moderate/1",
    "strict": "clear-strict/1",
}
PAIR_SOURCES: tuple[str, ...] = ("all", "test", "validation")


def validation_pairs(
    pairs: list[tuple[int, int]], ep_offset: np.ndarray, test_episodes: list[int]
) -> list[tuple[int, int]]:
    """The pairs of the "all" set whose start row lies outside the test episodes, in their
    order: what a search selects on (`intact search`), episode-disjoint from the "test" pairs
    a confirmation reports. NOTES' 90/10 split holds no validation episodes, so with it these
    come from the training episodes: held out from the test pairs, not from training."""
    if not pairs:
        return []
    starts = np.asarray([s for s, _ in pairs], dtype=np.int64)
    episode = np.searchsorted(np.asarray(ep_offset), starts, side="right") - 1
    test = {int(e) for e in test_episodes}
    return [p for p, e in zip(pairs, episode.tolist(), strict=True) if e not in test]


def evaluate(
    *,
    checkpoint: str | Path,
    dataset: str | Path,
    manifest: str | Path,
    planner: str,
    planner_params: dict[str, Any] | None = None,
    protocol: str = "official",
    eval_seed: int = 0,
    episodes: int | None = None,
    pair_source: str = "all",
    history: int | None = None,
    device: str = "cpu",
    threads: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Runs the manifest's pairs of `protocol` for `eval_seed` and returns one record each.

    `planner` and `planner_params` are a planner setting (see `intact.planners`): the
    records' `planner` is the setting's name and `planner_class` the class it names.
    `pair_source` "test" takes the pairs drawn from test episodes only (the paper's
    episode-disjoint evaluation) instead of from all episodes; "validation" those of all
    episodes that start outside the test episodes (`validation_pairs`). `history` is how many real
    past latents (the current one included) planning conditions on, 1 to the model's
    history; None takes the model's (3 for every preset: the Forward Predictor is trained on
    3-latent contexts). The official LeWM evaluation uses 1. Every record carries it.

    Every episode's planner trace must match the planner's declared budget per solve times
    its planner calls; a mismatch raises InferenceIdentityError before any record exists."""
    if threads:
        torch.set_num_threads(threads)
    if protocol not in EVALUATOR_VERSIONS:
        raise ValueError(f"unknown protocol {protocol!r}; allowed: {sorted(EVALUATOR_VERSIONS)}")
    if pair_source not in PAIR_SOURCES:
        raise ValueError(f"unknown pair source {pair_source!r}; allowed: {list(PAIR_SOURCES)}")
    ckpt_path, manifest_path = Path(checkpoint), Path(manifest)
    man = load_manifest(manifest_path)
    stored = "all" if pair_source == "validation" else pair_source
    try:
        pairs = [(int(s), int(g)) for s, g in man.pairs(protocol, int(eval_seed), stored)]
    except KeyError as exc:
        raise ValueError(str(exc.args[0])) from None
    if pair_source == "validation":
        pairs = validation_pairs(pairs, EpisodeDataset(dataset).ep_offset, man.split["test"])
    if episodes is not None:
        if episodes > len(pairs):
            raise ValueError(
                f"{manifest_path}: asked {episodes} episodes, manifest has {len(pairs)}"
            )
        pairs = pairs[:episodes]
    budget = man.eval_pairs[pair_set_name(protocol, stored)].budget

    task = man.task
    model, meta = load_checkpoint(ckpt_path, device, task=task)
    hist = model.cfg.history if history is None else history
    if isinstance(hist, bool) or not isinstance(hist, int) or not 1 <= hist <= model.cfg.history:
        raise ValueError(
            f"history must be an integer in [1, {model.cfg.history}] (the model's history), "
            f"got {history!r}"
        )
    plan_obj = make_planner(planner, **(planner_params or {}))
    planner_class, _ = resolve_setting(planner, planner_params)
    env_cls = TASKS[task]
    hold = int(getattr(env_cls, "HOLDS", {}).get(protocol, 1))
    states = EpisodeDataset(dataset)["state"]

    n = len(pairs)
    envs = [env_cls(resolution=model.cfg.image_size, protocol=protocol) for _ in range(n)]
    obs, start_info = [], []
    for env, (s, g) in zip(envs, pairs, strict=True):
        o, info = env.reset(options={"state": states[s], "goal_state": states[g]})
        obs.append(o["pixels"])
        start_info.append(info)
    goal_px = np.stack(
        [env.render_state(states[g]) for env, (_, g) in zip(envs, pairs, strict=True)]
    )
    low = torch.as_tensor(envs[0].action_space.low, dtype=torch.float32, device=device)
    high = torch.as_tensor(envs[0].action_space.high, dtype=torch.float32, device=device)
    # One sampling stream per episode, keyed by (eval seed, episode index in the pair list,
    # planner seed) and kept across its planning calls: what an episode draws does not
    # depend on the other episodes of the job (their number or which share a batch).
    gens = [episode_generator(int(eval_seed), i, plan_obj.seed, device) for i in range(n)]

    cfg = model.cfg
    with torch.no_grad():
        z_goal = model.encode(torch.from_numpy(goal_px).to(device))
    z_hist: list[list[torch.Tensor]] = [[] for _ in range(n)]
    a_hist: list[list[torch.Tensor]] = [[] for _ in range(n)]
    zero_block = model.zero_action_block(1)[0]
    a_prev = [zero_block for _ in range(n)]
    traces = [PlanTrace() for _ in range(n)]
    steps = np.zeros(n, dtype=np.int64)
    # First hit at any step, the start included: the official protocol keeps pairs that are
    # solved before acting (a known defect the corrected protocols remove). A protocol with
    # a hold asks for that many consecutive successful steps: the env counts them
    # (`info["hold"]`, `intact.tasks.base.TaskEnv`), the evaluator reads its count.
    streak = np.array([int(i["hold"]) for i in start_info], dtype=np.int64)
    success = streak >= hold
    distance = np.array([float(i["distance"]) for i in start_info])
    active = ~success
    pending: dict[int, list[torch.Tensor]] = {}

    def encode_current(ids: list[int]) -> None:
        with torch.no_grad():
            z = model.encode(torch.from_numpy(np.stack([obs[i] for i in ids])).to(device))
        for j, i in enumerate(ids):
            z_hist[i] = (z_hist[i] + [z[j]])[-hist:]

    if active.any():
        encode_current(list(range(n)))
    while active.any():
        ids = [i for i in np.flatnonzero(active) if not pending.get(i)]
        if ids:
            ctx = PlanningContext(
                model=model,
                z_hist=torch.stack([torch.stack(z_hist[i]) for i in ids]),
                a_hist=_stack_actions(
                    [a_hist[i] for i in ids], len(z_hist[ids[0]]) - 1, cfg.block_dim, device
                ),
                a_prev=torch.stack([a_prev[i] for i in ids]),
                z_goal=z_goal[ids],
                generators=[gens[i] for i in ids],
                action_low=low,
                action_high=high,
            )
            plan = plan_obj.plan(ctx)
            # the counters are per episode already (K candidates each); the time is shared
            share = PlanTrace(
                planner_calls=ctx.trace.planner_calls,
                candidates=ctx.trace.candidates,
                cost_calls=ctx.trace.cost_calls,
                sampled=ctx.trace.sampled,
                ms=ctx.trace.ms / len(ids),
            )
            for j, i in enumerate(ids):
                traces[i].add(share)
                pending[i] = list(plan[j, : plan_obj.execute_blocks])
        # Execute one block for every active episode.
        run = [int(i) for i in np.flatnonzero(active)]
        for i in run:
            block = pending[i].pop(0)
            raw = model.denormalize_block(block).clamp(low, high)
            for u in raw.cpu().numpy():
                o, _, _, _, info = envs[i].step(u)
                obs[i] = o["pixels"]
                steps[i] += 1
                distance[i] = info["distance"]
                streak[i] = int(info["hold"])
                if streak[i] >= hold:
                    success[i] = True
                    break
                if steps[i] >= budget:
                    break
            executed = model.normalize_block(raw)
            a_prev[i] = executed
            a_hist[i] = (a_hist[i] + [executed])[-(hist - 1) :] if hist > 1 else []
            if success[i] or steps[i] >= budget:
                active[i] = False
        still = [i for i in run if active[i]]
        if still:
            encode_current(still)
        if progress:
            progress(int((~active).sum()), n)

    for t in traces:
        plan_obj.check_trace(t)
    ckpt_sha = sha256_file(ckpt_path)
    man_sha = sha256_file(manifest_path)
    common = {
        "task": task,
        "objective": meta["objective"]["name"],
        # the cell's weights and intent kind: an overridden cell keeps its name
        "objective_config": json.dumps(meta["objective"], sort_keys=True),
        "train_seed": int(meta["seed"]),
        "epoch": int(meta["epoch"]),
        "planner": planner,
        "planner_class": planner_class,
        "planner_params": json.dumps(plan_obj.params(), sort_keys=True),
        "protocol": protocol,
        "evaluator_version": EVALUATOR_VERSIONS[protocol],
        "pair_source": pair_source,
        "history": hist,
        "hold": hold,
        "eval_seed": int(eval_seed),
        "budget": budget,
        "checkpoint_sha256": ckpt_sha,
        "dataset_sha256": man.dataset_sha256,
        "manifest_sha256": man_sha,
        "code_version": code_version(),
        "preset": meta.get("preset", ""),
        "device": device,
        "torch_version": torch.__version__,
        "train_code_version": meta.get("code_version", ""),
    }
    records = []
    for i, (s, g) in enumerate(pairs):
        t = traces[i]
        records.append(
            {
                **common,
                "episode": i,
                "start_id": int(s),
                "goal_id": int(g),
                "success": bool(success[i]),
                "steps": int(steps[i]),
                "final_distance": float(distance[i]),
                "planning_ms": float(t.ms),
                "planner_calls": int(t.planner_calls),
                "candidates": int(t.candidates),
                "cost_calls": int(t.cost_calls),
                "sampled": int(t.sampled),
            }
        )
    return records


def _stack_actions(rows: list[list[torch.Tensor]], n: int, block: int, device: str) -> torch.Tensor:
    """Histories of one call all have the same length (they advance in lockstep)."""
    if n <= 0:
        return torch.zeros(len(rows), 0, block, device=device)
    return torch.stack([torch.stack(r[-n:]) for r in rows])


def summarize(records: list[dict[str, Any]]) -> dict[str, float]:
    """Success rate and mean budget figures of a list of records (for logs and notes)."""
    if not records:
        return {"episodes": 0}
    return {
        "episodes": len(records),
        "success": float(np.mean([r["success"] for r in records])),
        "planning_ms": float(np.mean([r["planning_ms"] for r in records])),
        "candidates": float(np.mean([r["candidates"] for r in records])),
        "cost_calls": float(np.mean([r["cost_calls"] for r in records])),
        "sampled": float(np.mean([r.get("sampled", 0) for r in records])),
    }
