"""The episode dataset file: the public LeWM HDF5 layout, a writer and a reader.

Layout (why: it is the layout of the public LeWM / stable-worldmodel datasets, so the same
reader serves our generated data and a user's copy of the official files). One HDF5 dataset
per column at the file root; row columns are environment steps concatenated over episodes,
episode columns have one entry per episode:

    pixels      (N, R, R, 3) uint8    frame at that row
    action      (N, A) float32        action taken at that row; NaN on each episode's last row
    state       (N, S) float32        task state (TwoRoom: agent xy)
    proprio     (N, S) float32        the public name for the agent state (same values here)
    goal        (N, S) float32        the episode's expert target
    episode_idx (N,) int64, step_idx (N,) int64
    ep_len      (E,) int64, ep_offset (E,) int64   rows of episode e: ep_offset[e] + [0, ep_len[e])

Root attributes: task, resolution, layout, generator_config (JSON), content_sha256.

The writer is byte-deterministic: datasets are created with track_times=False (otherwise
HDF5 stamps creation times into object headers), fixed chunking and gzip settings, and the
file is written under a temporary name and moved into place with os.replace.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import h5py
import numpy as np

LAYOUT = "lewm-hdf5"
ROW_COLUMNS: tuple[str, ...] = (
    "pixels",
    "action",
    "state",
    "proprio",
    "goal",
    "episode_idx",
    "step_idx",
)
EPISODE_COLUMNS: tuple[str, ...] = ("ep_len", "ep_offset")
CANONICAL_ORDER: tuple[str, ...] = ROW_COLUMNS + EPISODE_COLUMNS

# Pixel chunks of about 1 MiB: large enough for fast gzip, small enough for partial reads.
_PIXEL_CHUNK_BYTES = 1 << 20
GZIP_LEVEL = 4


class MissingColumnError(KeyError):
    """A dataset the caller needs is absent from the file; the message names both."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


def canonical_names(names: Iterable[str]) -> list[str]:
    """Column names in canonical order: the layout's columns first, any others sorted."""
    present = set(names)
    known = [n for n in CANONICAL_ORDER if n in present]
    return known + sorted(present - set(CANONICAL_ORDER))


@contextmanager
def atomic_target(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success move it onto `path` atomically.

    Why: a reader (or a crashed run) never sees a half-written file under the final name."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        if tmp.exists():
            tmp.unlink()


def pixel_chunk_rows(frame_shape: tuple[int, ...]) -> int:
    """Rows per HDF5 chunk of the pixel column."""
    frame_bytes = int(np.prod(frame_shape))
    return max(1, _PIXEL_CHUNK_BYTES // max(1, frame_bytes))


class DatasetWriter:
    """Writes one file in the layout; row columns may be filled in slices (pixels are large).

    Use as a context manager: `with DatasetWriter(path, attrs) as w: w.create(...)`; the file
    appears under `path` only when the block exits without an exception."""

    def __init__(self, path: str | os.PathLike[str], attrs: Mapping[str, Any]) -> None:
        self.path = Path(path)
        self._attrs = dict(attrs)
        self._ctx: Any = None
        self._file: h5py.File | None = None

    def __enter__(self) -> DatasetWriter:
        self._ctx = atomic_target(self.path)
        tmp = self._ctx.__enter__()
        self._file = h5py.File(tmp, "w", libver="earliest", track_order=False)
        for key in sorted(self._attrs):
            self._file.attrs[key] = self._attrs[key]
        return self

    def __exit__(self, *exc: Any) -> None:
        assert self._file is not None
        self._file.close()
        self._file = None
        self._ctx.__exit__(*exc)

    def create(self, name: str, shape: tuple[int, ...], dtype: Any) -> h5py.Dataset:
        """Create an empty column; pixel-like (4-D uint8) columns are chunked and gzipped."""
        assert self._file is not None, "use DatasetWriter as a context manager"
        dtype = np.dtype(dtype)
        kwargs: dict[str, Any] = {"track_times": False}
        if len(shape) == 4 and dtype == np.uint8 and shape[0] > 0:
            rows = min(shape[0], pixel_chunk_rows(shape[1:]))
            kwargs.update(
                chunks=(rows, *shape[1:]), compression="gzip", compression_opts=GZIP_LEVEL
            )
        return self._file.create_dataset(name, shape=shape, dtype=dtype, **kwargs)

    def set_attr(self, key: str, value: Any) -> None:
        """Set a root attribute (e.g. a digest known only after the columns are written)."""
        assert self._file is not None, "use DatasetWriter as a context manager"
        self._file.attrs[key] = value

    def write(self, name: str, array: np.ndarray) -> None:
        """Create a column and store a whole array in it."""
        arr = np.ascontiguousarray(array)
        ds = self.create(name, arr.shape, arr.dtype)
        if arr.size:
            ds[...] = arr


def write_dataset(
    path: str | os.PathLike[str], columns: Mapping[str, np.ndarray], attrs: Mapping[str, Any]
) -> None:
    """Write all columns at once (small files, tests); see `DatasetWriter` for streaming."""
    with DatasetWriter(path, attrs) as w:
        for name in canonical_names(columns):
            w.write(name, np.asarray(columns[name]))


def _plain(value: Any) -> Any:
    """HDF5 attribute values as plain Python (bytes -> str, numpy scalars -> Python)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class EpisodeDataset:
    """Reader for any file in the layout: only `ep_len` and the columns you read are required.

    Columns are read on demand (`ds["pixels"]` loads that column into memory); the handle is
    not kept open between reads, so the object is cheap, picklable and safe across forks."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"episode dataset not found: {self.path}")
        with h5py.File(self.path, "r") as f:
            self._info = {
                name: (tuple(obj.shape), obj.dtype)
                for name, obj in f.items()
                if isinstance(obj, h5py.Dataset)
            }
            self.attrs: dict[str, Any] = {k: _plain(v) for k, v in f.attrs.items()}
            self._require("ep_len")
            ep_len = np.asarray(f["ep_len"][()], dtype=np.int64).reshape(-1)
            if "ep_offset" in self._info:
                ep_offset = np.asarray(f["ep_offset"][()], dtype=np.int64).reshape(-1)
            else:  # episodes are stored back to back
                ep_offset = np.concatenate([[0], np.cumsum(ep_len)[:-1]]).astype(np.int64)
        if ep_offset.shape != ep_len.shape:
            raise ValueError(
                f"{self.path}: ep_offset has {ep_offset.size} entries but ep_len has {ep_len.size}"
            )
        if np.any(ep_len < 0) or np.any(ep_offset < 0):
            raise ValueError(f"{self.path}: negative ep_len or ep_offset")
        self.ep_len = ep_len
        self.ep_offset = ep_offset
        self.num_rows = int(np.max(ep_offset + ep_len)) if ep_len.size else 0

    def _require(self, name: str) -> None:
        if name not in self._info:
            raise MissingColumnError(
                f"{self.path}: required dataset {name!r} is missing "
                f"(the file has: {', '.join(sorted(self._info)) or 'nothing'})"
            )

    @property
    def num_episodes(self) -> int:
        return int(self.ep_len.size)

    @property
    def columns(self) -> tuple[str, ...]:
        """Names of all datasets at the file root, sorted."""
        return tuple(sorted(self._info))

    def __contains__(self, name: object) -> bool:
        return name in self._info

    def shape(self, name: str) -> tuple[int, ...]:
        self._require(name)
        return self._info[name][0]

    def dtype(self, name: str) -> np.dtype:
        self._require(name)
        return self._info[name][1]

    def __getitem__(self, name: str) -> np.ndarray:
        """The whole column `name` as an in-memory array."""
        self._require(name)
        with h5py.File(self.path, "r") as f:
            return np.asarray(f[name][()])

    def read(self, name: str, rows: slice | np.ndarray | list[int]) -> np.ndarray:
        """Rows of one column without loading the rest (any order, repeats allowed)."""
        self._require(name)
        with h5py.File(self.path, "r") as f:
            ds = f[name]
            if isinstance(rows, slice):
                return np.asarray(ds[rows])
            idx = np.asarray(rows, dtype=np.int64).reshape(-1)
            if idx.size == 0:
                return np.zeros((0, *ds.shape[1:]), dtype=ds.dtype)
            # h5py wants increasing unique indices; read those and scatter back.
            uniq, inverse = np.unique(idx, return_inverse=True)
            return np.asarray(ds[uniq])[inverse]

    def episode_rows(self, ep: int) -> slice:
        """The row slice of episode `ep`."""
        if not -self.num_episodes <= ep < self.num_episodes:
            raise IndexError(f"episode {ep} out of range for {self.num_episodes} episodes")
        start = int(self.ep_offset[ep])
        return slice(start, start + int(self.ep_len[ep]))

    @property
    def generator_config(self) -> dict[str, Any] | None:
        """The generator config recorded in the file, if any (files we wrote have one)."""
        raw = self.attrs.get("generator_config")
        return None if raw is None else json.loads(raw)

    def __repr__(self) -> str:
        return (
            f"EpisodeDataset({str(self.path)!r}, episodes={self.num_episodes}, "
            f"rows={self.num_rows}, columns={list(self.columns)})"
        )
