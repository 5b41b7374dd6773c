"""The dataset manifest: split, evaluation pairs and fingerprints, as one JSON file.

Why a manifest: training and evaluation must agree on which episodes are held out and on the
exact start/goal rows of the official protocol, and every result must name the data it came
from. The manifest records them once, with sorted keys so that the same inputs give the same
bytes, next to the dataset file it describes.

Two fingerprints: `dataset_sha256` (the file's bytes; changes with HDF5 library versions) and
`content_sha256` (the column arrays only, in canonical order; the same data written by another
library version keeps it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from intact.data.hdf5 import EpisodeDataset, atomic_target, canonical_names

# 2: pairs per protocol and per source (all episodes / test episodes); 3: a validation split
# and pairs drawn inside it
MANIFEST_VERSION = 3
PairFilter = Callable[[int, int], bool]


def pair_set_name(protocol: str, source: str = "all") -> str:
    """Key of a pair set in `eval_pairs`: the protocol, suffixed by its source unless all."""
    return protocol if source == "all" else f"{protocol}/{source}"


SPLITS: tuple[str, ...] = ("train", "val", "test")
# The default episode-disjoint split (train, validation, test): 80/10/10, as the paper's
# fixed PushT manifest (14,948 / 1,868 / 1,869 episodes), in which normalisation,
# optimisation and checkpoint selection exclude the test episodes. A cell trains on the
# train split or on every episode (`TrainConfig.split`); selection scores pairs drawn inside
# the validation episodes, confirmation those inside the test episodes. The manifest
# records the fractions, the split seed and the episode ids of each split.
SPLIT_FRACTIONS: tuple[float, float, float] = (0.8, 0.1, 0.1)
# A pair source's episodes: every episode, or one split's (the manifest's split names).
SOURCE_SPLIT: dict[str, str | None] = {"all": None, "validation": "val", "test": "test"}


# --- Hashing ---------------------------------------------------------------------------------
def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 hex digest of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class ContentHasher:
    """Incremental `content_sha256`, for columns too large to hold in memory at once.

    Call `column(name, dtype, shape)` for each column in canonical order, then `update` with
    its data in row order; `hexdigest` checks the order."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()
        self._names: list[str] = []

    def column(self, name: str, dtype: Any, shape: tuple[int, ...]) -> None:
        dt = np.dtype(dtype).newbyteorder("<")
        self._names.append(name)
        self._h.update(f"{name}\0{dt.str}\0{tuple(int(d) for d in shape)}\0".encode())

    def update(self, part: np.ndarray) -> None:
        arr = np.asarray(part)
        self._h.update(np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<")).tobytes())

    def hexdigest(self) -> str:
        if self._names != canonical_names(self._names):
            raise ValueError(f"columns hashed out of canonical order: {self._names}")
        return self._h.hexdigest()


def content_sha256(columns: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over column arrays in canonical order (name, dtype, shape, then the bytes).

    Arrays are hashed little-endian and C-contiguous so the digest depends on values only."""
    hasher = ContentHasher()
    for name in canonical_names(columns):
        arr = np.asarray(columns[name])
        hasher.column(name, arr.dtype, arr.shape)
        hasher.update(arr)
    return hasher.hexdigest()


def content_sha256_of_file(path: str | os.PathLike[str]) -> str:
    """`content_sha256` of every dataset in an episode file (loads each column once)."""
    ds = EpisodeDataset(path)
    return content_sha256({name: ds[name] for name in ds.columns})


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 text under a temporary name, then move it onto `path`."""
    with atomic_target(path) as tmp:
        tmp.write_bytes(text.encode("utf-8"))


def write_sha256sums(path: str | os.PathLike[str], files: Sequence[str | os.PathLike[str]]) -> str:
    """Write a `sha256sum -c` compatible list ("<hex>  <name>") of files beside `path`."""
    lines = sorted(f"{sha256_file(p)}  {Path(p).name}\n" for p in files)
    text = "".join(lines)
    write_text_atomic(path, text)
    return text


# --- Split -----------------------------------------------------------------------------------
def split_episodes(
    num_episodes: int, fractions: Sequence[float], seed: int | Sequence[int]
) -> dict[str, list[int]]:
    """Episode-disjoint train/val/test split by a seeded permutation of episode ids.

    train and val get floor(fraction * E) episodes each, test the rest, so every episode is
    in exactly one split (18,685 PushT episodes at 80/10/10 give the paper's 14,948 / 1,868
    / 1,869). Ids are sorted inside each split."""
    if len(fractions) != len(SPLITS):
        raise ValueError(f"split_fractions needs {len(SPLITS)} values {SPLITS}, got {fractions}")
    if any(f < 0 for f in fractions) or not np.isclose(sum(fractions), 1.0):
        raise ValueError(f"split_fractions must be non-negative and sum to 1, got {fractions}")
    perm = np.random.default_rng(seed).permutation(num_episodes)
    n_train = math.floor(fractions[0] * num_episodes + 1e-9)
    n_val = math.floor(fractions[1] * num_episodes + 1e-9)
    parts = (perm[:n_train], perm[n_train : n_train + n_val], perm[n_train + n_val :])
    return {name: sorted(int(e) for e in part) for name, part in zip(SPLITS, parts, strict=True)}


# --- Evaluation pairs ------------------------------------------------------------------------
def eligible_start_rows(
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    goal_offset: int,
    episodes: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Rows whose episode still has a row `goal_offset` steps later, in row order."""
    ep_len = np.asarray(ep_len, dtype=np.int64)
    ep_offset = np.asarray(ep_offset, dtype=np.int64)
    eps = np.arange(ep_len.size) if episodes is None else np.unique(np.asarray(episodes))
    chunks = [
        ep_offset[e] + np.arange(max(0, int(ep_len[e]) - goal_offset), dtype=np.int64) for e in eps
    ]
    return np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.int64)


def draw_pairs(
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    *,
    seed: int,
    n: int,
    goal_offset: int,
    episodes: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """Official-protocol pairs: (n, 2) int64 of [start_row, start_row + goal_offset].

    Start rows are drawn i.i.d. uniformly (with replacement, like the historical sampler) by
    Generator(seed) among the eligible rows of `episodes` (all episodes when None), so the
    goal is the same episode `goal_offset` steps later."""
    rows = eligible_start_rows(ep_len, ep_offset, goal_offset, episodes)
    if rows.size == 0:
        raise ValueError(f"no episode has more than {goal_offset} rows; cannot draw pairs")
    start = rows[np.random.default_rng(seed).integers(0, rows.size, size=n)]
    return np.stack([start, start + goal_offset], axis=1).astype(np.int64)


def draw_clean_pairs(
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    *,
    seed: int,
    n: int,
    goal_offset: int,
    ok: PairFilter,
    episodes: Sequence[int] | np.ndarray | None = None,
    max_tries_per_pair: int = 1000,
) -> np.ndarray:
    """Corrected-protocol (CLEAR) pairs: (n, 2) int64 of [start_row, goal_row].

    Episodes are drawn uniformly (not rows, which favours long episodes), then a start step
    uniformly within the episode; the goal is `goal_offset` steps later or the episode's
    final valid row when that comes first; a pair is kept only if `ok(start, goal)` (for
    example: not solved at the start). Deterministic in `seed`."""
    eps = np.arange(ep_len.size) if episodes is None else np.asarray(episodes, dtype=np.int64)
    eps = eps[np.asarray(ep_len)[eps] >= 2]
    if eps.size == 0:
        raise ValueError("no episode has two rows; cannot draw pairs")
    rng = np.random.default_rng(seed)
    out: list[tuple[int, int]] = []
    for _ in range(n * max_tries_per_pair):
        e = int(eps[rng.integers(0, eps.size)])
        length, first = int(ep_len[e]), int(ep_offset[e])
        start = first + int(rng.integers(0, length - 1))
        goal = min(start + goal_offset, first + length - 1)
        if ok(start, goal):
            out.append((start, goal))
            if len(out) == n:
                return np.asarray(out, dtype=np.int64)
    raise ValueError(
        f"only {len(out)} of {n} acceptable pairs after {n * max_tries_per_pair} draws "
        f"(seed {seed}); the pair filter rejects almost every pair of this dataset"
    )


# --- Manifest --------------------------------------------------------------------------------
def build_manifest(
    *,
    task: str,
    dataset_file: str,
    dataset_sha256: str,
    content_sha256: str,
    generator_config: Mapping[str, Any],
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    split_fractions: Sequence[float],
    split_seed: Sequence[int],
    eval_seeds: Sequence[int],
    pairs_per_seed: int,
    goal_offset: int,
    budget: int,
    pair_filters: Mapping[str, PairFilter] | None = None,
) -> dict[str, Any]:
    """The manifest as a JSON-ready dict (see the module docstring).

    `pair_filters` maps each corrected protocol (e.g. "moderate", "strict") to the task's
    test of an acceptable (start_row, goal_row) pair; every protocol gets its pairs from all
    episodes and, episode-disjoint, from the validation episodes only (what selection
    scores) and from the test episodes only (what a confirmation reports)."""
    ep_len = np.asarray(ep_len, dtype=np.int64)
    split = split_episodes(int(ep_len.size), split_fractions, list(split_seed))
    sources = {src: None if part is None else split[part] for src, part in SOURCE_SPLIT.items()}
    eval_pairs: dict[str, Any] = {}
    filters: dict[str, PairFilter | None] = {"official": None, **(pair_filters or {})}
    for source, episodes in sources.items():
        for protocol, ok in filters.items():
            entry: dict[str, Any] = {
                "goal_offset": int(goal_offset),
                "budget": int(budget),
                "source": source,
                "sampling": "rows" if ok is None else "episodes",
            }
            try:
                entry["seeds"] = {
                    str(s): (
                        draw_pairs(
                            ep_len,
                            ep_offset,
                            seed=int(s),
                            n=pairs_per_seed,
                            goal_offset=goal_offset,
                            episodes=episodes,
                        )
                        if ok is None
                        else draw_clean_pairs(
                            ep_len,
                            ep_offset,
                            seed=int(s),
                            n=pairs_per_seed,
                            goal_offset=goal_offset,
                            ok=ok,
                            episodes=episodes,
                        )
                    ).tolist()
                    for s in eval_seeds
                }
            except ValueError as exc:
                if source == "all" and ok is None:
                    raise  # without official pairs the dataset cannot be evaluated at all
                # e.g. a tiny dataset whose test split has no long episode: say why, in place
                entry["seeds"] = {}
                entry["unavailable"] = str(exc)
            eval_pairs[pair_set_name(protocol, source)] = entry
    return {
        "manifest_version": MANIFEST_VERSION,
        "task": task,
        "dataset": {
            "file": dataset_file,
            "sha256": dataset_sha256,
            "content_sha256": content_sha256,
            "num_episodes": int(ep_len.size),
            "num_rows": int(ep_len.sum()),
        },
        "generator_config": dict(generator_config),
        "split": {"fractions": [float(f) for f in split_fractions], "seed": list(split_seed)}
        | split,
        "eval_pairs": eval_pairs,
    }


def manifest_text(manifest: Mapping[str, Any]) -> str:
    """Canonical JSON text: sorted keys, 1-space indent, trailing newline."""
    return json.dumps(manifest, sort_keys=True, indent=1) + "\n"


@dataclass(frozen=True)
class EvalPairs:
    """One protocol's pairs: seeds map an evaluation seed to an (n, 2) array of rows."""

    goal_offset: int
    budget: int
    source: str
    seeds: dict[int, np.ndarray]
    unavailable: str = ""  # why this pair set could not be drawn (then seeds is empty)


@dataclass(frozen=True)
class Manifest:
    """A loaded manifest; `raw` keeps the JSON dict for anything not typed here."""

    path: Path
    task: str
    dataset_file: str
    dataset_sha256: str
    content_sha256: str
    generator_config: dict[str, Any]
    split: dict[str, list[int]]
    eval_pairs: dict[str, EvalPairs]
    raw: dict[str, Any]

    @property
    def dataset_path(self) -> Path:
        """The dataset file, resolved next to the manifest."""
        return self.path.parent / self.dataset_file

    def pairs(self, protocol: str = "official", seed: int = 0, source: str = "all") -> np.ndarray:
        """(n, 2) start/goal rows of `protocol` for evaluation seed `seed`, drawn from all
        episodes or (source "validation" / "test") from that split only."""
        name = pair_set_name(protocol, source)
        if name not in self.eval_pairs:
            raise KeyError(
                f"{self.path}: no eval pairs for protocol {protocol!r} from {source!r} episodes; "
                f"has {sorted(self.eval_pairs)}"
            )
        if self.eval_pairs[name].unavailable:
            raise KeyError(
                f"{self.path}: {name} pairs unavailable: {self.eval_pairs[name].unavailable}"
            )
        seeds = self.eval_pairs[name].seeds
        if seed not in seeds:
            raise KeyError(f"{self.path}: no {name} pairs for seed {seed}; has {list(seeds)}")
        return seeds[seed]

    def verify(self) -> None:
        """Raise ValueError unless the dataset file next to the manifest has the recorded hash."""
        actual = sha256_file(self.dataset_path)
        if actual != self.dataset_sha256:
            raise ValueError(
                f"{self.dataset_path}: sha256 {actual} differs from the manifest's "
                f"{self.dataset_sha256}"
            )


def load_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read a manifest written by `build_manifest` (missing keys raise a KeyError naming them)."""
    path = Path(path)
    raw = json.loads(path.read_text(encoding="utf-8"))
    try:
        ds = raw["dataset"]
        eval_pairs = {
            name: EvalPairs(
                goal_offset=int(p["goal_offset"]),
                budget=int(p["budget"]),
                source=str(p["source"]),
                unavailable=str(p.get("unavailable", "")),
                seeds={
                    int(s): np.asarray(rows, dtype=np.int64).reshape(-1, 2)
                    for s, rows in p["seeds"].items()
                },
            )
            for name, p in raw["eval_pairs"].items()
        }
        return Manifest(
            path=path,
            task=raw["task"],
            dataset_file=ds["file"],
            dataset_sha256=ds["sha256"],
            content_sha256=ds["content_sha256"],
            generator_config=raw["generator_config"],
            split={name: [int(e) for e in raw["split"][name]] for name in SPLITS},
            eval_pairs=eval_pairs,
            raw=raw,
        )
    except KeyError as err:
        raise KeyError(f"{path}: manifest lacks key {err.args[0]!r}") from err
