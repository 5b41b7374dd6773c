"""Generate the TwoRoom expert dataset, its manifest and a SHA256SUMS file.

Why it is built this way:

* Reproducible per episode. Episode e draws its start, target and action noise from its own
  Generator seeded with (seed, EPISODE_STREAM, e), so a dataset of 20 episodes is the prefix
  of one with 400 under the same seed, and changing the episode count changes nothing else.
  The split uses the stream (seed, SPLIT_STREAM).
* Two passes. The rollouts (cheap, states only) come first, so the number of rows is known;
  frames are then rendered in batches and streamed into the HDF5 file, so memory stays bounded
  at any dataset size.
* The file records only the settings that change its rows (`data_config`); evaluation
  settings live in the manifest, so drawing other pairs does not change the dataset's hash.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intact.data.hdf5 import LAYOUT, DatasetWriter, canonical_names, pixel_chunk_rows
from intact.data.manifest import (
    ContentHasher,
    build_manifest,
    manifest_text,
    sha256_file,
    write_sha256sums,
    write_text_atomic,
)
from intact.experts.tworoom import DEFAULT_NOISE_STD, TwoRoomExpert, rollout, sample_task
from intact.tasks import tworoom as T

TASK = "tworoom"
DATASET_FILE = "tworoom.h5"
MANIFEST_FILE = "manifest.json"
SUMS_FILE = "SHA256SUMS"
GENERATOR_VERSION = 1
EPISODE_STREAM = 0
SPLIT_STREAM = 1


@dataclass(frozen=True)
class GeneratedDataset:
    """Where the generator wrote its outputs, with their fingerprints."""

    dataset_path: Path
    manifest_path: Path
    sums_path: Path
    dataset_sha256: str
    manifest_sha256: str
    content_sha256: str


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The Generator of one episode (start, target and noise)."""
    return np.random.default_rng([seed, EPISODE_STREAM, episode])


# The evaluation seeds of the paper's protocol; every dataset's manifest draws pairs for each.
OFFICIAL_EVAL_SEEDS: tuple[int, ...] = (0, 1, 42)


def generate_tworoom(
    out_dir: str | os.PathLike[str],
    *,
    episodes: int,
    resolution: int,
    seed: int,
    noise_std: float = DEFAULT_NOISE_STD,
    max_steps: int = 100,
    split_fractions: Sequence[float] = (0.9, 0.05, 0.05),
    eval_seeds: Sequence[int] = OFFICIAL_EVAL_SEEDS,
    pairs_per_seed: int = 100,
    goal_offset: int = 25,
    budget: int = 50,
    progress: Callable[[int, int], None] | None = None,
) -> GeneratedDataset:
    """Roll out the noisy expert for `episodes` episodes and write the dataset files.

    Each episode has at most `max_steps` actions, so at most max_steps + 1 rows; its last row
    holds the final state and a NaN action. `progress(done, total)` is called after every
    episode. Outputs: <out_dir>/tworoom.h5, manifest.json and SHA256SUMS, each written
    atomically."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    expert = TwoRoomExpert(noise_std=float(noise_std))
    data_config: dict[str, Any] = {
        "generator": "intact.data.generate.generate_tworoom",
        "generator_version": GENERATOR_VERSION,
        "task": TASK,
        "episodes": int(episodes),
        "resolution": int(resolution),
        "seed": int(seed),
        "noise_std": float(noise_std),
        "gain": float(expert.gain),
        "max_steps": int(max_steps),
    }

    # Pass 1: rollouts.
    states, actions, goals, lengths = [], [], [], []
    for ep in range(episodes):
        rng = episode_rng(seed, ep)
        start, target = sample_task(rng)
        roll = rollout(start, target, rng, expert, max_steps)
        n = roll.states.shape[0]
        states.append(roll.states.astype(np.float32))
        actions.append(np.concatenate([roll.actions, np.full((1, 2), np.nan, np.float32)]))
        goals.append(np.broadcast_to(roll.target.astype(np.float32), (n, 2)))
        lengths.append(n)
        if progress is not None:
            progress(ep + 1, episodes)
    ep_len = np.asarray(lengths, dtype=np.int64)
    ep_offset = np.concatenate([[0], np.cumsum(ep_len)[:-1]]).astype(np.int64)
    state = np.concatenate(states)
    columns: dict[str, np.ndarray] = {
        "action": np.concatenate(actions).astype(np.float32),
        "state": state,
        "proprio": state.copy(),
        "goal": np.concatenate(goals).astype(np.float32),
        "episode_idx": np.repeat(np.arange(episodes, dtype=np.int64), ep_len),
        "step_idx": np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]),
        "ep_len": ep_len,
        "ep_offset": ep_offset,
    }

    # Pass 2: frames, rendered in batches straight into the file and hashed as they go.
    num_rows = int(ep_len.sum())
    frame_shape = (resolution, resolution, 3)
    batch = pixel_chunk_rows(frame_shape) * 8
    hasher = ContentHasher()
    hasher.column("pixels", np.uint8, (num_rows, *frame_shape))
    dataset_path = out / DATASET_FILE
    attrs: dict[str, Any] = {
        "task": TASK,
        "resolution": int(resolution),
        "layout": LAYOUT,
        "generator_config": json.dumps(data_config, sort_keys=True),
    }
    with DatasetWriter(dataset_path, attrs) as writer:
        pix = writer.create("pixels", (num_rows, *frame_shape), np.uint8)
        for lo in range(0, num_rows, batch):
            hi = min(num_rows, lo + batch)
            frames = T.render_states(state[lo:hi], resolution)
            pix[lo:hi] = frames
            hasher.update(frames)
        for name in canonical_names(columns):
            writer.write(name, columns[name])
            hasher.column(name, columns[name].dtype, columns[name].shape)
            hasher.update(columns[name])
        digest = hasher.hexdigest()
        writer.set_attr("content_sha256", digest)

    manifest = build_manifest(
        task=TASK,
        dataset_file=DATASET_FILE,
        dataset_sha256=sha256_file(dataset_path),
        content_sha256=digest,
        generator_config=data_config
        | {
            "split_fractions": [float(f) for f in split_fractions],
            "eval_seeds": [int(s) for s in eval_seeds],
            "pairs_per_seed": int(pairs_per_seed),
            "goal_offset": int(goal_offset),
            "budget": int(budget),
        },
        ep_len=ep_len,
        ep_offset=ep_offset,
        split_fractions=split_fractions,
        split_seed=(int(seed), SPLIT_STREAM),
        eval_seeds=eval_seeds,
        pairs_per_seed=pairs_per_seed,
        goal_offset=goal_offset,
        budget=budget,
        pair_filters={
            protocol: (lambda s, g, p=protocol: T.pair_ok(state[s], state[g], p))
            for protocol in T.PROTOCOLS
            if protocol != "official"
        },
    )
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
    )
