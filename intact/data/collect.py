"""Dataset generation for any task: expert rollouts, rendered frames, the HDF5 file, the
manifest with every protocol's pairs, and SHA256SUMS.

A task enters through a `DataSource`: how to roll out one episode from its own Generator,
how to render states, and which (start, goal) pairs each protocol accepts. The rest is
shared, so every task's data has the same layout, fingerprints and guarantees:

* Reproducible per episode. Episode e draws everything from Generator((seed, 0, e)), so the
  bytes do not depend on how many worker processes ran, and a dataset of 20 episodes is the
  prefix of one with 400 under the same seed.
* Two passes. Rollouts (states only) come first, so the number of rows is known; frames are
  then rendered in row batches (in parallel processes when `workers > 1`, collected in order)
  and streamed into the file, so memory stays bounded at any dataset size.
* Worker processes are spawned, not forked: a simulator's rendering context (EGL) must be
  created in the process that uses it, after torch was imported there. A spawned worker
  imports torch and the simulator before its first job, so the pool starts only when the
  first job, timed in this process, says the rest would outlast that (`POOL_MIN_S`).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from intact.contract import MANIFEST_FILE, SUMS_FILE
from intact.data.hdf5 import LAYOUT, DatasetWriter, canonical_names, pixel_chunk_rows
from intact.data.manifest import (
    SPLIT_FRACTIONS,
    ContentHasher,
    PairFilter,
    build_manifest,
    manifest_text,
    sha256_file,
    write_sha256sums,
    write_text_atomic,
)

EPISODE_STREAM = 0
SPLIT_STREAM = 1
# The evaluation seeds of the paper's protocol; every dataset's manifest draws pairs for each.
OFFICIAL_EVAL_SEEDS: tuple[int, ...] = (0, 1, 42)


@dataclass(frozen=True)
class Episode:
    """One rollout: `states` has one more row than `actions`; `goal` is the expert's target
    (any fixed-size vector the task chooses), `columns` optional extra per-row columns."""

    states: np.ndarray
    actions: np.ndarray
    goal: np.ndarray
    success: bool
    columns: dict[str, np.ndarray] = field(default_factory=dict)


class DataSource(Protocol):
    """What the generator needs from a task (see the module docstring)."""

    task: str
    protocols: tuple[str, ...]

    def config(self) -> dict[str, Any]:
        """The settings that change the rows (expert, noise, ...), for the file's config."""
        ...

    def episode(self, rng: np.random.Generator, max_steps: int) -> Episode: ...

    def render(self, states: np.ndarray, resolution: int) -> np.ndarray:
        """(n, S) states -> (n, R, R, 3) uint8 frames, deterministic."""
        ...

    def pair_ok(self, start: np.ndarray, goal: np.ndarray, protocol: str) -> bool: ...


SourceFactory = Callable[[], DataSource]


@dataclass(frozen=True)
class GeneratedDataset:
    """Where the generator wrote its outputs, with their fingerprints."""

    dataset_path: Path
    manifest_path: Path
    sums_path: Path
    dataset_sha256: str
    manifest_sha256: str
    content_sha256: str
    expert_success: float = float("nan")


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The Generator of one episode (start, target and noise)."""
    return np.random.default_rng([seed, EPISODE_STREAM, episode])


# -- work done in worker processes (module-level so that spawn can pickle it) ----------------
_SOURCE: DataSource | None = None


def _init_worker(factory: SourceFactory) -> None:
    global _SOURCE
    import torch  # noqa: F401 - before any simulator's GL context (it crashed the other way)

    _SOURCE = factory()


def _rollouts(job: tuple[int, Sequence[int], int]) -> list[Episode]:
    seed, episodes, max_steps = job
    assert _SOURCE is not None
    return [_SOURCE.episode(episode_rng(seed, e), max_steps) for e in episodes]


def _frames(job: tuple[np.ndarray, int]) -> np.ndarray:
    states, resolution = job
    assert _SOURCE is not None
    return _SOURCE.render(states, resolution)


# The work left (in this process's seconds, extrapolated from the first job of a pass) above
# which worker processes are spawned for it: each imports torch and the simulator first,
# about 2 core-seconds, so a smaller dataset is quicker without them.
POOL_MIN_S = 4.0


class _Pool:
    """`map` in order, in this process or in spawned worker processes (workers > 1 and the
    work left worth their start, `POOL_MIN_S`); the results are the same either way."""

    def __init__(self, factory: SourceFactory, workers: int) -> None:
        self.workers = max(1, int(workers))
        self._factory = factory
        self._pool = None
        _init_worker(factory)
        assert _SOURCE is not None
        self.source: DataSource = _SOURCE

    def imap(self, fn: Callable[[Any], Any], jobs: list[Any]) -> Iterator[Any]:
        if self._pool is not None:
            return self._pool.imap(fn, jobs)
        if self.workers <= 1 or len(jobs) < 2:
            return map(fn, jobs)
        return self._first_then_decide(fn, jobs)

    def _first_then_decide(self, fn: Callable[[Any], Any], jobs: list[Any]) -> Iterator[Any]:
        t = time.perf_counter()
        yield fn(jobs[0])
        rest = jobs[1:]
        if (time.perf_counter() - t) * len(rest) < POOL_MIN_S:
            yield from map(fn, rest)
            return
        ctx = mp.get_context("spawn")
        self._pool = ctx.Pool(self.workers, initializer=_init_worker, initargs=(self._factory,))
        yield from self._pool.imap(fn, rest)

    def __enter__(self) -> _Pool:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool.join()


def generate_dataset(
    factory: SourceFactory,
    out_dir: str | os.PathLike[str],
    *,
    episodes: int,
    resolution: int,
    seed: int,
    max_steps: int = 100,
    split_fractions: Sequence[float] = SPLIT_FRACTIONS,
    eval_seeds: Sequence[int] = OFFICIAL_EVAL_SEEDS,
    pairs_per_seed: int = 100,
    goal_offset: int = 25,
    budget: int = 50,
    workers: int = 1,
    dataset_file: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> GeneratedDataset:
    """Roll out the task's expert for `episodes` episodes and write the dataset files.

    Each episode has at most `max_steps` actions, so at most max_steps + 1 rows; its last row
    holds the final state and a NaN action. `progress(done, total)` counts rolled-out
    episodes. Outputs under out_dir: <task>.h5, manifest.json and SHA256SUMS, each
    written atomically."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _Pool(factory, workers) as pool:
        source = pool.source  # the parent's own (config and pair filters are decided here)
        task = source.task
        data_config = _data_config(source, episodes, resolution, seed, max_steps)
        rolled = _roll_out(pool, episodes, seed, max_steps, progress)
        columns = _columns(task, rolled, episodes)
        expert_success = float(np.mean([ep.success for ep in rolled]))
        dataset_path = out / (dataset_file or f"{task}.h5")
        digest = _write_hdf5(pool, dataset_path, columns, resolution, data_config)
        manifest = build_manifest(
            task=task,
            dataset_file=dataset_path.name,
            dataset_sha256=sha256_file(dataset_path),
            content_sha256=digest,
            generator_config=data_config
            | {
                "split_fractions": [float(f) for f in split_fractions],
                "eval_seeds": [int(s) for s in eval_seeds],
                "pairs_per_seed": int(pairs_per_seed),
                "goal_offset": int(goal_offset),
                "budget": int(budget),
                "expert_success": expert_success,
            },
            ep_len=columns["ep_len"],
            ep_offset=columns["ep_offset"],
            split_fractions=split_fractions,
            split_seed=(int(seed), SPLIT_STREAM),
            eval_seeds=eval_seeds,
            pairs_per_seed=pairs_per_seed,
            goal_offset=goal_offset,
            budget=budget,
            pair_filters=_pair_filters(source, columns["state"]),
        )
        return _write_manifest(out, dataset_path, manifest, digest, expert_success)


def _data_config(
    source: DataSource, episodes: int, resolution: int, seed: int, max_steps: int
) -> dict[str, Any]:
    """The settings that make the rows, recorded in the file (and extended in the manifest)."""
    return {
        "generator": "intact.data.collect.generate_dataset",
        "generator_version": 2,
        "task": source.task,
        "episodes": int(episodes),
        "resolution": int(resolution),
        "seed": int(seed),
        "max_steps": int(max_steps),
        **source.config(),
    }


def _roll_out(
    pool: _Pool,
    episodes: int,
    seed: int,
    max_steps: int,
    progress: Callable[[int, int], None] | None,
) -> list[Episode]:
    """Pass 1: the expert's rollouts (states only), in chunks of episodes, in order."""
    per_job = max(1, min(64, episodes // (4 * pool.workers) or 1))
    jobs = [
        (int(seed), list(range(lo, min(episodes, lo + per_job))), int(max_steps))
        for lo in range(0, episodes, per_job)
    ]
    rolled: list[Episode] = []
    for chunk in pool.imap(_rollouts, jobs):
        rolled.extend(chunk)
        if progress is not None:
            progress(len(rolled), episodes)
    return rolled


def _columns(task: str, rolled: list[Episode], episodes: int) -> dict[str, np.ndarray]:
    """Every per-row and per-episode column of the file but the frames; an episode's last
    row holds its final state and a NaN action."""
    lengths = [ep.states.shape[0] for ep in rolled]
    ep_len = np.asarray(lengths, dtype=np.int64)
    ep_offset = np.concatenate([[0], np.cumsum(ep_len)[:-1]]).astype(np.int64)
    state = np.concatenate([ep.states for ep in rolled]).astype(np.float32)
    action_dim = next((ep.actions.shape[1] for ep in rolled if ep.actions.size), None)
    if action_dim is None:
        raise ValueError(f"{task}: every episode is empty (the start already solved the goal)")
    columns: dict[str, np.ndarray] = {
        "action": np.concatenate(
            [
                np.concatenate([ep.actions, np.full((1, action_dim), np.nan)]).astype(np.float32)
                for ep in rolled
            ]
        ),
        "state": state,
        "proprio": state.copy(),
        "goal": np.concatenate(
            [
                np.broadcast_to(ep.goal.astype(np.float32), (n, ep.goal.size))
                for ep, n in zip(rolled, lengths, strict=True)
            ]
        ),
        "episode_idx": np.repeat(np.arange(episodes, dtype=np.int64), ep_len),
        "step_idx": np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]),
        "ep_len": ep_len,
        "ep_offset": ep_offset,
    }
    for name in rolled[0].columns:
        columns[name] = np.concatenate([ep.columns[name] for ep in rolled])
    return columns


def _write_hdf5(
    pool: _Pool,
    dataset_path: Path,
    columns: dict[str, np.ndarray],
    resolution: int,
    data_config: dict[str, Any],
) -> str:
    """Pass 2: frames rendered in row batches straight into the file, then the columns,
    everything hashed in order; returns the content digest (also a file attribute)."""
    state = columns["state"]
    num_rows = int(columns["ep_len"].sum())
    frame_shape = (resolution, resolution, 3)
    batch = pixel_chunk_rows(frame_shape) * 8
    hasher = ContentHasher()
    hasher.column("pixels", np.uint8, (num_rows, *frame_shape))
    attrs: dict[str, Any] = {
        "task": data_config["task"],
        "resolution": int(resolution),
        "layout": LAYOUT,
        "generator_config": json.dumps(data_config, sort_keys=True),
    }
    with DatasetWriter(dataset_path, attrs) as writer:
        pix = writer.create("pixels", (num_rows, *frame_shape), np.uint8)
        bounds = [(lo, min(num_rows, lo + batch)) for lo in range(0, num_rows, batch)]
        render_jobs = [(state[lo:hi], int(resolution)) for lo, hi in bounds]
        for (lo, hi), frames in zip(bounds, pool.imap(_frames, render_jobs), strict=True):
            pix[lo:hi] = frames
            hasher.update(frames)
        for name in canonical_names(columns):
            writer.write(name, columns[name])
            hasher.column(name, columns[name].dtype, columns[name].shape)
            hasher.update(columns[name])
        digest = hasher.hexdigest()
        writer.set_attr("content_sha256", digest)
    return digest


def _pair_filters(source: DataSource, state: np.ndarray) -> dict[str, PairFilter]:
    """Each corrected protocol's test of a (start row, goal row) pair (the task decides)."""
    return {
        protocol: (lambda s, g, p=protocol: source.pair_ok(state[s].copy(), state[g].copy(), p))
        for protocol in source.protocols
        if protocol != "official"
    }


def _write_manifest(
    out: Path, dataset_path: Path, manifest: dict[str, Any], digest: str, expert_success: float
) -> GeneratedDataset:
    """manifest.json, then SHA256SUMS over the file and the manifest."""
    manifest_path = out / MANIFEST_FILE
    write_text_atomic(manifest_path, manifest_text(manifest))
    sums_path = out / SUMS_FILE
    write_sha256sums(sums_path, [dataset_path, manifest_path])
    return GeneratedDataset(
        dataset_path=dataset_path,
        manifest_path=manifest_path,
        sums_path=sums_path,
        dataset_sha256=manifest["dataset"]["sha256"],
        manifest_sha256=sha256_file(manifest_path),
        content_sha256=digest,
        expert_success=expert_success,
    )
