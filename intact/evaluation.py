"""Closed-loop evaluation of one checkpoint with one planner, protocol and evaluation seed.

All episodes of the call run in lockstep so each planner call is batched over the episodes
still running; an episode stops at its first success (the official "first hit" rule) or
when its step budget is spent. One record per episode carries the fields of the record
contract (`intact.contract.RECORD_FIELDS`) that the orchestrator and `results` rely on.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intact import axes
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import Manifest, load_manifest, pair_set_name, sha256_file
from intact.heap import keep_freed_memory
from intact.models.world import ModelConfig, WorldModel
from intact.planners import (
    CLASS_KEY,
    PlanningContext,
    PlanTrace,
    episode_generator,
    make_planner,
    resolve_setting,
)
from intact.protocols import EVALUATOR_VERSIONS
from intact.provenance import code_version
from intact.tasks import TASKS
from intact.train import load_checkpoint

PAIR_SOURCES: tuple[str, ...] = tuple(axes.axis("pair_source").allowed or ())


@dataclass(frozen=True)
class EvalSettings:
    """What one evaluation job varies, as one value: the planner setting, the protocol, the
    evaluation seed, how many of its pairs, which pairs and the planning history.

    `planner` and `planner_params` are a planner setting (see `intact.planners`): the
    records' `planner` is the setting's name and `planner_class` the class it names.
    `pair_source` "validation" takes the pairs drawn inside the validation episodes only
    (what selection scores), "test" those inside the test episodes only (the paper's
    episode-disjoint evaluation, what a confirmation reports), "all" those of every episode
    (the official protocol); the first two need a checkpoint trained on the train split
    (`TrainConfig.split`), which holds neither. `history` is how many
    real past latents (the current one included) planning conditions on, 1 to the model's
    history; None takes the model's (3 for every preset: the Forward Predictor is trained on
    3-latent contexts). The official LeWM evaluation uses 1. Every record carries it.
    `first_episode` and `episodes` cut one shard out of the seed's pair list: its
    episodes keep their indices there (and so their sampling streams and records), so the
    shards of an evaluation give the records of the whole one.

    A new evaluation axis is its declaration in `intact.axes` (with its config key) and a
    field here of the same name: `from_config` reads every axis of the evaluate kind."""

    planner: str
    planner_params: dict[str, Any] | None = None
    protocol: str = "official"
    eval_seed: int = 0
    episodes: int | None = None
    pair_source: str = "all"
    history: int | None = None
    first_episode: int = 0

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> EvalSettings:
        """The settings a job's canonical config stands for (an omitted axis key is the
        axis's default). A named setting goes as its name plus its class under the entry's
        `planner` key, so the records carry the setting's name."""
        planner, params = config["planner"], config.get("planner_params")
        if "setting" in config:
            planner, params = config["setting"], {CLASS_KEY: config["planner"], **(params or {})}
        return cls(
            planner=planner,
            planner_params=params,
            episodes=config["episodes"],
            first_episode=int(config.get("first_episode", 0)),
            **axes.from_config(config, "evaluate"),
        )

    def check(self) -> None:
        """Refuses a protocol or pair source that no evaluator knows."""
        if self.protocol not in EVALUATOR_VERSIONS:
            raise ValueError(
                f"unknown protocol {self.protocol!r}; allowed: {sorted(EVALUATOR_VERSIONS)}"
            )
        if self.pair_source not in PAIR_SOURCES:
            raise ValueError(
                f"unknown pair source {self.pair_source!r}; allowed: {list(PAIR_SOURCES)}"
            )


def evaluate(
    settings: EvalSettings,
    *,
    checkpoint: str | Path,
    dataset: str | Path,
    manifest: str | Path,
    device: str = "cpu",
    threads: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Runs the manifest's pairs of `settings.protocol` for `settings.eval_seed` and returns
    one record each (see `EvalSettings` for what each setting means).

    Every episode's planner trace must match the planner's declared budget per solve times
    its planner calls; a mismatch raises InferenceIdentityError before any record exists."""
    if threads:
        torch.set_num_threads(threads)
    keep_freed_memory()
    settings.check()
    ckpt_path, manifest_path = Path(checkpoint), Path(manifest)
    man = load_manifest(manifest_path)
    pairs, budget = _pairs(settings, man, manifest_path)
    model, meta, hist = _load_model(ckpt_path, device, man.task, settings.history)
    split = train_split(meta)
    if settings.pair_source != "all" and split != "train":
        raise ValueError(
            f"{ckpt_path}: pair_source {settings.pair_source!r} takes episodes held out from "
            f"training, and this checkpoint trained on split {split!r} (every episode); "
            "evaluate a cell trained on the train split (train.split: train), or pair_source all"
        )
    plan_obj = make_planner(settings.planner, **(settings.planner_params or {}))
    planner_class, _ = resolve_setting(settings.planner, settings.planner_params)
    env_cls = TASKS[man.task]
    hold = int(getattr(env_cls, "HOLDS", {}).get(settings.protocol, 1))
    run = _start_episodes(
        model, env_cls, settings, pairs, EpisodeDataset(dataset)["state"], hold, plan_obj.seed,
        device,
    )  # fmt: skip
    _lockstep(run, model, plan_obj, hist, budget, hold, device, progress)
    for t in run.traces:
        plan_obj.check_trace(t)
    common = {
        "task": man.task,
        "objective": meta["objective"]["name"],
        # the cell's weights and intent kind: an overridden cell keeps its name
        "objective_config": json.dumps(meta["objective"], sort_keys=True),
        "train_seed": int(meta["seed"]),
        "epoch": int(meta["epoch"]),
        "planner": settings.planner,
        "planner_class": planner_class,
        "planner_params": json.dumps(plan_obj.params(), sort_keys=True),
        "protocol": settings.protocol,
        "evaluator_version": EVALUATOR_VERSIONS[settings.protocol],
        "pair_source": settings.pair_source,
        "history": hist,
        "hold": hold,
        "eval_seed": int(settings.eval_seed),
        "budget": budget,
        "checkpoint_sha256": sha256_file(ckpt_path),
        "dataset_sha256": man.dataset_sha256,
        "manifest_sha256": sha256_file(manifest_path),
        "code_version": code_version(),
        "preset": meta.get("preset", ""),
        "architecture": architecture(model.cfg),
        "train_split": split,
        "device": device,
        "torch_version": torch.__version__,
        "train_code_version": meta.get("code_version", ""),
    }
    return _records(common, pairs, run, settings.first_episode)


def architecture(cfg: ModelConfig) -> str:
    """The network a record was measured with, as one short canonical text, so that the
    results room can refuse to pool scores of different architectures (a preset's name
    does not say it: a matrix may override the model per task, as the four-task laptop
    matrix trains PushT on 8 px patches).

    Segments joined by "/", each a letter and the sizes of one part:
    `p{patch}/i{image_size}/e{enc_width}x{enc_depth}h{enc_heads}/z{latent_dim}m{proj_hidden}/
    f{pred_depth}h{pred_heads}d{pred_dim_head}m{pred_mlp}/a{actor_width}x{actor_layers}/
    b{action_block}x{action_dim}/h{history}`: patch and image size; the encoder's width, depth
    and heads; the latent width and the projectors' hidden width; the Forward Predictor's
    depth, heads, head width and MLP width (its width is the latent's); the actor's width
    and layers; the action block (steps x action dimensions); the model's history. The
    laptop preset is `p16/i32/e48x3h4/z64m256/f2h4d16m256/a256x3/b5x2/h3`.

    Left out: what the objective decides (whether there is an actor, its sharing, condition
    and interaction: `objective_config` says them, and objectives are compared on purpose),
    and dropout, which changes training, not the network that plans."""
    return "/".join(
        (
            f"p{cfg.patch}",
            f"i{cfg.image_size}",
            f"e{cfg.enc_width}x{cfg.enc_depth}h{cfg.enc_heads}",
            f"z{cfg.latent_dim}m{cfg.proj_hidden}",
            f"f{cfg.pred_depth}h{cfg.pred_heads}d{cfg.pred_dim_head}m{cfg.pred_mlp}",
            f"a{cfg.actor_width}x{cfg.actor_layers}",
            f"b{cfg.action_block}x{cfg.action_dim}",
            f"h{cfg.history}",
        )
    )


def _pairs(
    settings: EvalSettings, man: Manifest, manifest_path: Path
) -> tuple[list[tuple[int, int]], int]:
    """The (start, goal) rows the job runs (its shard of the seed's pairs, in manifest
    order) and their step budget."""
    source = settings.pair_source
    try:
        pairs = [
            (int(s), int(g))
            for s, g in man.pairs(settings.protocol, int(settings.eval_seed), source)
        ]
    except KeyError as exc:
        raise ValueError(str(exc.args[0])) from None
    first, episodes = settings.first_episode, settings.episodes
    last = len(pairs) if episodes is None else first + episodes
    if last > len(pairs) or first < 0 or (first and first >= last):
        asked = f"episodes {first} to {last - 1}" if first else f"{last} episodes"
        raise ValueError(f"{manifest_path}: asked {asked}, manifest has {len(pairs)}")
    return pairs[first:last], man.eval_pairs[pair_set_name(settings.protocol, source)].budget


def train_split(meta: dict[str, Any]) -> str:
    """The episodes a checkpoint trained on: "train" (the manifest's train split) or "all"."""
    return str(meta.get("train", {}).get("split", "all"))


def _load_model(
    ckpt_path: Path, device: str, task: str, history: int | None
) -> tuple[WorldModel, dict[str, Any], int]:
    """The checkpoint's model (the task's head), its metadata and the planning history."""
    model, meta = load_checkpoint(ckpt_path, device, task=task)
    hist = model.cfg.history if history is None else history
    if isinstance(hist, bool) or not isinstance(hist, int) or not 1 <= hist <= model.cfg.history:
        raise ValueError(
            f"history must be an integer in [1, {model.cfg.history}] (the model's history), "
            f"got {history!r}"
        )
    return model, meta, hist


@dataclass
class _Episodes:
    """The episodes of one call, advanced in lockstep: their envs, planning inputs and
    running outcomes (index i is the i-th pair)."""

    envs: list[Any]
    obs: list[np.ndarray]
    low: torch.Tensor
    high: torch.Tensor
    gens: list[torch.Generator]
    z_goal: torch.Tensor
    z_hist: list[list[torch.Tensor]]
    a_hist: list[list[torch.Tensor]]
    a_prev: list[torch.Tensor]
    traces: list[PlanTrace]
    steps: np.ndarray
    streak: np.ndarray
    success: np.ndarray
    distance: np.ndarray
    active: np.ndarray
    pending: dict[int, list[torch.Tensor]] = field(default_factory=dict)


def _start_episodes(
    model: WorldModel,
    env_cls: Any,
    settings: EvalSettings,
    pairs: list[tuple[int, int]],
    states: Any,
    hold: int,
    planner_seed: int,
    device: str,
) -> _Episodes:
    """One env per pair reset to its start (goal given), the goals encoded, and the
    outcomes at the start."""
    n = len(pairs)
    envs = [env_cls(resolution=model.cfg.image_size, protocol=settings.protocol) for _ in range(n)]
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
    first = settings.first_episode
    gens = [
        episode_generator(int(settings.eval_seed), first + i, planner_seed, device)
        for i in range(n)
    ]
    with torch.no_grad():
        z_goal = model.encode(torch.from_numpy(goal_px).to(device))
    zero_block = model.zero_action_block(1)[0]
    # First hit at any step, the start included: the official protocol keeps pairs that are
    # solved before acting (a known defect the corrected protocols remove). A protocol with
    # a hold asks for that many consecutive successful steps: the env counts them
    # (`info["hold"]`, `intact.tasks.base.TaskEnv`), the evaluator reads its count.
    streak = np.array([int(i["hold"]) for i in start_info], dtype=np.int64)
    success = streak >= hold
    return _Episodes(
        envs=envs,
        obs=obs,
        low=low,
        high=high,
        gens=gens,
        z_goal=z_goal,
        z_hist=[[] for _ in range(n)],
        a_hist=[[] for _ in range(n)],
        a_prev=[zero_block for _ in range(n)],
        traces=[PlanTrace() for _ in range(n)],
        steps=np.zeros(n, dtype=np.int64),
        streak=streak,
        success=success,
        distance=np.array([float(i["distance"]) for i in start_info]),
        active=~success,
    )


def _encode_current(
    run: _Episodes, model: WorldModel, ids: list[int], hist: int, device: str
) -> None:
    """Appends the current frame's latent of episodes `ids` to their histories."""
    with torch.no_grad():
        z = model.encode(torch.from_numpy(np.stack([run.obs[i] for i in ids])).to(device))
    for j, i in enumerate(ids):
        run.z_hist[i] = (run.z_hist[i] + [z[j]])[-hist:]


def _lockstep(
    run: _Episodes,
    model: WorldModel,
    plan_obj: Any,
    hist: int,
    budget: int,
    hold: int,
    device: str,
    progress: Callable[[int, int], None] | None,
) -> None:
    """Plans for the active episodes that have no block left, then executes one block of
    every active episode, until each has succeeded or spent its budget."""
    n = len(run.envs)
    if run.active.any():
        _encode_current(run, model, list(range(n)), hist, device)
    while run.active.any():
        ids = [i for i in np.flatnonzero(run.active) if not run.pending.get(i)]
        if ids:
            _plan_batch(run, model, plan_obj, ids, device)
        active = [int(i) for i in np.flatnonzero(run.active)]
        for i in active:
            _execute_block(run, model, i, hist, budget, hold)
        still = [i for i in active if run.active[i]]
        if still:
            _encode_current(run, model, still, hist, device)
        if progress:
            progress(int((~run.active).sum()), n)


def _plan_batch(
    run: _Episodes, model: WorldModel, plan_obj: Any, ids: list[int], device: str
) -> None:
    """One planner call batched over episodes `ids`; each keeps its first blocks to run."""
    ctx = PlanningContext(
        model=model,
        z_hist=torch.stack([torch.stack(run.z_hist[i]) for i in ids]),
        a_hist=_stack_actions(
            [run.a_hist[i] for i in ids], len(run.z_hist[ids[0]]) - 1, model.cfg.block_dim, device
        ),
        a_prev=torch.stack([run.a_prev[i] for i in ids]),
        z_goal=run.z_goal[ids],
        generators=[run.gens[i] for i in ids],
        action_low=run.low,
        action_high=run.high,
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
        run.traces[i].add(share)
        run.pending[i] = list(plan[j, : plan_obj.execute_blocks])


def _execute_block(
    run: _Episodes, model: WorldModel, i: int, hist: int, budget: int, hold: int
) -> None:
    """Steps episode i through its next planned block, stopping at its first success or at
    the end of its budget."""
    block = run.pending[i].pop(0)
    raw = model.denormalize_block(block).clamp(run.low, run.high)
    for u in raw.cpu().numpy():
        o, _, _, _, info = run.envs[i].step(u)
        run.obs[i] = o["pixels"]
        run.steps[i] += 1
        run.distance[i] = info["distance"]
        run.streak[i] = int(info["hold"])
        if run.streak[i] >= hold:
            run.success[i] = True
            break
        if run.steps[i] >= budget:
            break
    executed = model.normalize_block(raw)
    run.a_prev[i] = executed
    run.a_hist[i] = (run.a_hist[i] + [executed])[-(hist - 1) :] if hist > 1 else []
    if run.success[i] or run.steps[i] >= budget:
        run.active[i] = False


def _records(
    common: dict[str, Any], pairs: list[tuple[int, int]], run: _Episodes, first: int
) -> list[dict[str, Any]]:
    """One record per episode: the job's common fields and the episode's outcome, indexed
    in the seed's pair list (a shard's first is `first`)."""
    records = []
    for i, (s, g) in enumerate(pairs):
        t = run.traces[i]
        records.append(
            {
                **common,
                "episode": first + i,
                "start_id": int(s),
                "goal_id": int(g),
                "success": bool(run.success[i]),
                "steps": int(run.steps[i]),
                "final_distance": float(run.distance[i]),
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
