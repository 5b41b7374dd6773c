"""The store: where a matrix's artifacts and records live, and the only judge of what is done.

Layout under the root:
    datasets/<dataset-id>/        HDF5 + manifest.json + SHA256SUMS (read locally by training)
    checkpoints/<train-id>/       epoch_N.pt + epoch_N.pt.sha256
    records/<eval-id>.parquet     one file per evaluation job, many episode rows, + .sha256
    records/parts/                what `intact store compact` folded them into: partitions
                                  task=<t>/objective=<o>/part-<sha>.parquet (+ .sha256) and
                                  manifest.json, the list of committed parts and their ids
    ledger/<job-id>.json          failures (with traceback) and attempt counts
    damaged/...                   artefacts that failed their hash, moved aside

A store on object storage (`s3://bucket/prefix`, see `orchestrator.store.objstore`) has no shared
disk: datasets and checkpoints are published there by `orchestrator.store.staging` (files under
`<dir>/attempts/<uuid>/`, visible once `<dir>/COMMIT.json` names them), as
`datasets/<id>/` and `checkpoints/<train-id>/epoch_<N>/` (the checkpoint, its sidecar, its
training state and the metrics so far), and read by workers through a node-local cache
(`orchestrator.executors.remote`). There a dataset or a checkpoint is done when its commit
exists and names its files; a checkpoint's hash is the committed one.

Completion is decided by what the store holds, never by a controller's memory: an
evaluation is done when its Parquet file exists under its id and hashes to its sidecar, and
that file only appears by an atomic rename of a complete temporary file (the sidecar written
before it), so a crash leaves either nothing or the whole result; or when its id is listed
in the parts manifest under a part that hashes to the manifest's digest (the manifest, too,
only changes by one atomic rename). An id found in both counts once. A checkpoint counts only
when it hashes to its sidecar. A damaged file is never counted: a writable store moves it
under `damaged/`, so the next run recomputes it. Records go through a pyarrow filesystem, so
the root may later be a URI.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import json
import os
import socket
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from intact.contract import (
    CHECKPOINTS_DIR,
    DATASETS_DIR,
    LEDGER_DIR,
    MANIFEST_FILE,
    RECORDS_DIR,
    ROWS_DIR,
    SHA256_SUFFIX,
    STORE_DIRS,
    SUMS_FILE,
    checkpoint_name,
)
from intact.data.manifest import sha256_file, write_text_atomic
from orchestrator.store.objstore import (
    Destination,
    Published,
    StoreURIError,
    display,
    epoch_dir,
    lock_path,
    open_filesystem,
)
from orchestrator.store.records import (
    PARTS_DIR,
    PARTS_MANIFEST,
    SCHEMA_VERSION,
    conform,
    records_table,
)
from orchestrator.store.staging import ATTEMPTS_DIR, COMMIT_FILE, read_commit


@dataclass(frozen=True)
class Part:
    """One committed part of compacted records: its path under `records/parts/`, the
    digest of its bytes, its rows and size, and the evaluations whose rows it holds."""

    path: str
    sha256: str
    rows: int
    bytes: int
    evals: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "sha256": self.sha256,
            "rows": self.rows,
            "bytes": self.bytes,
            "evals": list(self.evals),
        }


@dataclass(frozen=True)
class Failure:
    job_id: str
    attempts: int
    error: str
    traceback: str


# damaged/<kind>/...: artefacts that failed their hash, moved aside for inspection (the
# orchestrator's own folder: no job writes or reads it)
DAMAGED_DIR = "damaged"
LOCK_FILE = ".lock"  # held by the driver of a run
VERIFIED_FILE = ".verified"  # records/.verified: the hashes already checked (see done_evals)
RACY_NS = 2_000_000_000  # files modified this recently are not trusted to the index


_Run = TypeVar("_Run", bound=Callable[..., Any])


def _path(part: Part) -> str:
    return part.path


def holding_lock(run: _Run) -> _Run:
    """Makes an executor's `run(loaded, store, ...)` hold the store's lock while it runs:
    one driver per store; a second one is refused with a `StoreError` naming the first."""

    @functools.wraps(run)
    def locked(
        loaded: Any, store: Store, *args: Any, lock_wait_s: float = 0.0, **kwargs: Any
    ) -> Any:
        with store.lock(wait_s=lock_wait_s):
            return run(loaded, store, *args, **kwargs)

    return locked  # type: ignore[return-value]


class StoreError(ValueError):
    """A store root that cannot be used (a file, under a file, not writable): user input."""


class Store:
    """`create=False` opens a store for reading (plan, status, results): nothing is written,
    and a store that does not exist yet reads as empty."""

    def __init__(self, root: str | os.PathLike[str], *, create: bool = True) -> None:
        self.writable = create
        # damaged artefacts met so far: path -> why (moved aside when the store is writable)
        self.damaged: dict[str, str] = {}
        self._verified: dict[str, tuple[int, int, str]] = {}  # path -> (size, mtime, sha)
        self._committed: dict[str, str] = {}  # remote checkpoint folder -> attempt checked
        text = str(root)
        if "://" not in text:
            text = str(Path(text).resolve())
        try:
            self.fs, self.base = open_filesystem(text)
        except StoreURIError as exc:
            raise StoreError(f"store {exc}") from None
        self.root = text
        self.local = isinstance(self.fs, pafs.LocalFileSystem)
        self._check_root()
        if not self.local:
            self._check_remote()
        elif create:
            for sub in STORE_DIRS:
                try:
                    self.fs.create_dir(self._p(sub), recursive=True)
                except OSError as exc:
                    raise StoreError(f"store {self.root}: cannot create {sub}/: {exc}") from None
            if isinstance(self.fs, pafs.LocalFileSystem) and not os.access(self.base, os.W_OK):
                raise StoreError(f"store {self.root}: not writable")

    def _check_root(self) -> None:
        """The root, and every folder above it, must be a directory or not exist yet."""
        if not isinstance(self.fs, pafs.LocalFileSystem):
            return
        for path in (Path(self.base), *Path(self.base).parents):
            if path.exists():
                if not path.is_dir():
                    what = "is a file" if path == Path(self.base) else f"lies under the file {path}"
                    raise StoreError(f"store {self.root}: {what}; give a directory")
                return

    def _check_remote(self) -> None:
        """A store on object storage must answer and its bucket must exist: one line naming
        the problem now, rather than a traceback from the first job that writes."""
        bucket = self.base.split("/", 1)[0]
        try:
            info = self.fs.get_file_info(bucket)
        except OSError as exc:
            why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StoreError(f"store {display(self.root)}: cannot reach it: {why}") from None
        if info.type == pafs.FileType.NotFound:
            raise StoreError(
                f"store {display(self.root)}: the bucket {bucket!r} does not exist; create it "
                "first (intact never creates buckets)"
            )

    def _p(self, *parts: str) -> str:
        return "/".join([self.base.rstrip("/"), *parts])

    # -- local artifact folders (training and evaluation read files) ------------------------
    def local_dir(self, kind: str, job_id: str) -> Path:
        """A job's artifact folder, created (for the jobs that write it)."""
        path = self.artifact_dir(kind, job_id)
        path.mkdir(parents=True, exist_ok=True)
        return path

    def artifact_dir(self, kind: str, job_id: str) -> Path:
        """A job's artifact folder, not created (for readers)."""
        if not isinstance(self.fs, pafs.LocalFileSystem):
            raise NotImplementedError(f"{self.root}: artifacts need a local store for now")
        return Path(self._p(kind, job_id))

    def artefact_path(self, kind: str, job_id: str) -> str:
        """A job's artefact folder as a path of the store's filesystem (any kind of store)."""
        return self._p(kind, job_id)

    def out_dir(self, kind: str, job_id: str) -> str | Destination:
        """Where a job writes its artefacts: its folder (created) on a local store, a
        `Destination` to publish to on a remote one (`orchestrator.executors.remote` does)."""
        if self.local:
            return str(self.local_dir(kind, job_id))
        return Destination(self.root, f"{kind}/{job_id}")

    def dataset_done(self, dataset_id: str) -> bool:
        if not self.local:
            return self.dataset_input(dataset_id) is not None
        d = Path(self._p(DATASETS_DIR, dataset_id))
        return (d / MANIFEST_FILE).exists() and (d / SUMS_FILE).exists()

    def dataset_input(self, dataset_id: str) -> Path | Published | None:
        """What a job reading a dataset is handed: its folder on a local store (whether
        it is complete or not, as `dataset_done` says), its commit on a remote one (None
        until it is published with a manifest and its sums)."""
        if self.local:
            return Path(self._p(DATASETS_DIR, dataset_id))
        rel = f"{DATASETS_DIR}/{dataset_id}"
        commit = read_commit(self.fs, self._p(rel))
        if commit is None or not {MANIFEST_FILE, SUMS_FILE} <= set(commit.files):
            return None
        return Published(self.root, rel, commit)

    def checkpoint(self, train_id: str, epoch: int) -> tuple[Path | Published, str] | None:
        """(path, sha256) of a finished epoch checkpoint whose bytes hash to its sidecar, or
        None. A checkpoint that does not (truncated, edited, a sidecar edited or empty) is
        damaged: never counted, moved aside when the store is writable, so its training
        job runs again (and resumes from the last state that still checks out). On a remote
        store: (its `Published` reference, the committed sha256), see `_remote_checkpoint`."""
        if not self.local:
            return self._remote_checkpoint(train_id, epoch)
        path = Path(self._p(CHECKPOINTS_DIR, train_id, checkpoint_name(epoch)))
        side = path.with_name(path.name + SHA256_SUFFIX)
        if not (path.exists() and side.exists()):
            return None
        digest = self._verify(path, side)
        return (path, digest) if digest else None

    def _remote_checkpoint(self, train_id: str, epoch: int) -> tuple[Published, str] | None:
        """A committed epoch whose checkpoint object exists at its committed size (one
        listing per new commit; its bytes are hashed by the cache of whoever reads it). A
        commit that lacks its checkpoint, or names an object that is gone or of another
        size, is damaged: moved aside when writable, so training publishes the epoch again
        (resuming from the last epoch still committed)."""
        rel = f"{CHECKPOINTS_DIR}/{train_id}/{epoch_dir(epoch)}"
        remote = self._p(rel)
        commit = read_commit(self.fs, remote)
        if commit is None:
            return None
        name = checkpoint_name(epoch)
        entry = commit.files.get(name)
        if entry is None:
            self._damage_remote(remote, f"{rel}/{COMMIT_FILE} names no {name}")
            return None
        if self._committed.get(remote) != commit.attempt:
            obj = f"{remote}/{ATTEMPTS_DIR}/{commit.attempt}/{name}"
            info = self.fs.get_file_info(obj)
            if info.type != pafs.FileType.File or info.size != entry.size:
                self._damage_remote(remote, f"{rel}: the committed {name} is missing or cut")
                return None
            self._committed[remote] = commit.attempt
        return Published(self.root, rel, commit, name), entry.sha256

    def _damage_remote(self, remote_dir: str, why: str) -> None:
        """A remote artefact that fails its checks: noted, and in a writable store its
        commit object is moved under `damaged/` (the attempt's files stay where they are,
        for inspection), so the artefact no longer exists and its job runs again."""
        key = f"{remote_dir}/{COMMIT_FILE}"
        self.damaged[key] = why
        self._committed.pop(remote_dir, None)
        if not self.writable:
            return
        stamp = time.strftime("%Y%m%dT%H%M%S") + f"-{uuid.uuid4().hex[:6]}"
        rel = remote_dir[len(self.base.rstrip("/")) + 1 :]
        with contextlib.suppress(FileNotFoundError):
            self.fs.move(key, self._p(DAMAGED_DIR, rel, f"{COMMIT_FILE}.{stamp}"))

    def _verify(self, path: Path, side: Path) -> str | None:
        """The file's SHA-256 if it matches its sidecar (cached by size and mtime)."""
        try:
            st = path.stat()
            cached = self._verified.get(str(path))
            if cached and cached[:2] == (st.st_size, st.st_mtime_ns):
                return cached[2]
            words = side.read_text(encoding="utf-8", errors="replace").split()
            recorded = words[0].lower() if words else ""
            if len(recorded) != 64 or any(c not in "0123456789abcdef" for c in recorded):
                self._damage([path, side], f"{side.name} holds no SHA-256")
                return None
            actual = sha256_file(path)
        except FileNotFoundError:
            return None  # moved or replaced meanwhile: absent, not damaged
        if actual != recorded:
            self._damage([path, side], f"{path.name} does not hash to its {side.name}")
            return None
        self._verified[str(path)] = (st.st_size, st.st_mtime_ns, actual)
        return actual

    def _damage(self, paths: list[Path], why: str) -> None:
        """Notes a damaged artefact and, in a writable store, moves its files under
        `damaged/` (kept for inspection, out of every listing) so the job runs again."""
        key = str(paths[0])
        self.damaged[key] = why
        if not self.writable:
            return
        stamp = time.strftime("%Y%m%dT%H%M%S") + f"-{uuid.uuid4().hex[:6]}"
        for p in paths:
            if not p.exists():
                continue
            rel = p.relative_to(self.base)
            dest = Path(self._p(DAMAGED_DIR, *rel.parts[:-1], f"{rel.name}.{stamp}"))
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(p, dest)
        self._verified.pop(key, None)

    # -- evaluation records ------------------------------------------------------------------
    def records_path(self, eval_id: str) -> str:
        return self._p(RECORDS_DIR, f"{eval_id}.parquet")

    def done_evals(self) -> set[str]:
        """The ids of every completed evaluation: a records file that hashes to its sidecar.
        A damaged one (truncated, edited) is never counted; in a writable store it is moved
        aside, so the evaluation runs again. A file written before sidecars existed counts
        when it reads in full (its sidecar is written then, in a writable store).

        Hashes already checked are remembered in `records/.verified` by the size and mtime
        of the file and of its sidecar (as git's index does): a file whose listing still
        matches is not hashed again, so a resume of 100k evaluations reads no records."""
        sel = pafs.FileSelector(self._p(RECORDS_DIR), allow_not_found=True)
        infos = {
            info.path.rsplit("/", 1)[-1]: info
            for info in self.fs.get_file_info(sel)
            if info.type == pafs.FileType.File
        }
        local = isinstance(self.fs, pafs.LocalFileSystem)
        known = self._read_verified() if local else {}
        verified: dict[str, tuple[int, int, int, int, str]] = {}
        done = set()
        for name, info in infos.items():
            if not name.endswith(".parquet") or name.startswith("."):
                continue
            eval_id = name[: -len(".parquet")]
            if local:
                side_info = infos.get(name + SHA256_SUFFIX)
                if side_info is not None:
                    key = (info.size, info.mtime_ns, side_info.size, side_info.mtime_ns)
                    entry = known.get(name)
                    if entry is not None and entry[:4] == key:
                        verified[name] = entry
                        done.add(eval_id)
                        continue
                path = Path(self.records_path(eval_id))
                side = path.with_name(name + SHA256_SUFFIX)
                if side_info is None and not self._adopt(path, side):
                    continue
                digest = self._verify(path, side)
                if not digest:
                    continue
                if side_info is not None:
                    verified[name] = (*key, digest)
            done.add(eval_id)
        if local:
            done |= self._done_parts(known, verified)
        if local and self.writable and verified != known:
            self._write_verified(verified)
        return done

    # -- compacted parts ------------------------------------------------------------------
    def parts_dir(self) -> Path:
        return Path(self._p(RECORDS_DIR, PARTS_DIR))

    def parts(self) -> list[Part]:
        """The committed parts, as the manifest lists them (none before a compaction). A
        manifest that does not parse is an error, not an empty list: reading it as empty
        would recompute every compacted evaluation."""
        path = self.parts_dir() / PARTS_MANIFEST
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            return [
                Part(
                    str(p["path"]),
                    str(p["sha256"]),
                    int(p["rows"]),
                    int(p["bytes"]),
                    tuple(str(e) for e in p["evals"]),
                )
                for p in doc["parts"]
            ]
        except FileNotFoundError:
            return []
        except (ValueError, KeyError, TypeError) as exc:
            raise StoreError(
                f"store {self.root}: {path} is not a parts manifest ({type(exc).__name__}: "
                f"{exc}); restore it from a backup, or move it away to recompute its evaluations"
            ) from None

    def write_parts(self, parts: list[Part]) -> None:
        """Replaces the manifest by one atomic rename: the commit point of a compaction (or
        of a gc that rewrote parts). Parts not listed here do not exist for any reader."""
        doc = {"schema": SCHEMA_VERSION, "parts": [p.to_json() for p in sorted(parts, key=_path)]}
        write_text_atomic(self.parts_dir() / PARTS_MANIFEST, json.dumps(doc, indent=1) + "\n")

    def verified_parts(
        self,
        known: dict[str, tuple[int, int, int, int, str]] | None = None,
        verified: dict[str, tuple[int, int, int, int, str]] | None = None,
    ) -> list[Part]:
        """The committed parts whose bytes hash to the manifest's digest. A damaged one is
        never counted (its evaluations run again) and, in a writable store, moved under
        `damaged/`; a missing one (moved aside earlier) is simply absent. Checked digests
        go in `verified` under `parts/<path>` (the index `done_evals` keeps)."""
        known = self._read_verified() if known is None else known
        good = []
        for part in self.parts():
            path = self.parts_dir() / part.path
            name = f"{PARTS_DIR}/{part.path}"
            try:
                st = path.stat()
            except FileNotFoundError:
                continue
            key = (st.st_size, st.st_mtime_ns, 0, 0)
            entry = known.get(name)
            trusted = entry is not None and entry[:4] == key and entry[4] == part.sha256
            if not trusted and sha256_file(path) != part.sha256:
                side = path.with_name(path.name + SHA256_SUFFIX)
                self._damage([path, side], f"{path.name} does not hash to the manifest")
                continue
            if verified is not None:
                verified[name] = (*key, part.sha256)
            good.append(part)
        return good

    def per_job_files(self) -> dict[str, Path]:
        """eval id -> its per-job records file under `records/` (local stores)."""
        folder = Path(self._p(RECORDS_DIR))
        if not folder.is_dir():
            return {}
        return {
            p.name[: -len(".parquet")]: p
            for p in folder.glob("*.parquet")
            if not p.name.startswith(".") and p.is_file()
        }

    def clean_folded(self, parts: list[Part] | None = None) -> int:
        """Deletes the per-job files (and sidecars) whose evaluation a committed, verified
        part holds: what a compaction stopped between its commit and its deletions leaves.
        Safe at any time (their rows are in the part); returns how many records files."""
        if not isinstance(self.fs, pafs.LocalFileSystem) or not self.writable:
            return 0
        good = self.verified_parts() if parts is None else parts
        held = {e for p in good for e in p.evals}
        files = self.per_job_files()
        doomed = sorted(held & set(files))
        for eval_id in doomed:
            path = files[eval_id]
            path.with_name(path.name + SHA256_SUFFIX).unlink(missing_ok=True)
            path.unlink(missing_ok=True)
        return len(doomed)

    def _done_parts(
        self,
        known: dict[str, tuple[int, int, int, int, str]],
        verified: dict[str, tuple[int, int, int, int, str]],
    ) -> set[str]:
        """The ids of the verified parts, less any that a failed part also lists (an
        evaluation whose rows span two parts is done only while both check out)."""
        good = self.verified_parts(known, verified)
        lost = {e for part in self.parts() if part not in good for e in part.evals}
        return {e for part in good for e in part.evals} - lost

    def _verified_path(self) -> Path:
        return Path(self._p(RECORDS_DIR, VERIFIED_FILE))

    def _read_verified(self) -> dict[str, tuple[int, int, int, int, str]]:
        """name -> (size, mtime_ns, sidecar size, sidecar mtime_ns, sha256); an unreadable
        or torn index is simply empty (everything is hashed again)."""
        out: dict[str, tuple[int, int, int, int, str]] = {}
        try:
            lines = self._verified_path().read_text(encoding="utf-8").splitlines()
        except (FileNotFoundError, UnicodeDecodeError):
            return out
        for line in lines:
            parts = line.split("\t")
            if len(parts) != 6:
                continue
            try:
                out[parts[0]] = (
                    int(parts[1]),
                    int(parts[2]),
                    int(parts[3]),
                    int(parts[4]),
                    parts[5],
                )
            except ValueError:
                continue
        return out

    def _write_verified(self, verified: dict[str, tuple[int, int, int, int, str]]) -> None:
        """Writes the index, leaving out files modified in the last seconds: an edit within
        the same clock tick as their listing would keep size and mtime, so they are hashed
        again next time ("racy" entries, as git treats them)."""
        recent = time.time_ns() - RACY_NS
        text = "".join(
            f"{name}\t{a}\t{b}\t{c}\t{d}\t{sha}\n"
            for name, (a, b, c, d, sha) in sorted(verified.items())
            if b < recent and d < recent
        )
        with contextlib.suppress(OSError):  # an optimisation: without it, hash again
            write_text_atomic(self._verified_path(), text)

    def _adopt(self, path: Path, side: Path) -> bool:
        """A records file without a sidecar (written by an older version): counted if it
        reads in full; its sidecar is written so later checks are by hash."""
        try:
            pq.read_table(path)
        except FileNotFoundError:
            return False
        except Exception as exc:  # noqa: BLE001 - any unreadable file is damaged
            self._damage([path], f"{path.name} cannot be read: {type(exc).__name__}")
            return False
        digest = sha256_file(path)
        if not self.writable:
            st = path.stat()
            self._verified[str(path)] = (st.st_size, st.st_mtime_ns, digest)
            return True
        write_text_atomic(side, digest + "\n")
        return True

    def write_records(
        self, eval_id: str, records: list[dict[str, Any]], meta: dict[str, Any]
    ) -> str:
        """Write all rows of one evaluation atomically, in the declared schema
        (`orchestrator.store.records`); the job id, and the `matrix` and `matrix_hash` of `meta`
        when given, travel in every row and in the file's metadata. Writing the same id
        twice keeps exactly one file."""
        if not records:
            raise ValueError(f"evaluation {eval_id}: no records to write")
        table = records_table(records, {"job_id": eval_id, **meta})
        final = self.records_path(eval_id)
        tmp = self._p(RECORDS_DIR, f".{eval_id}.{uuid.uuid4().hex}.tmp")
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        data = buf.getvalue().to_pybytes()
        try:
            with self.fs.open_output_stream(tmp) as out:
                out.write(data)
            if isinstance(self.fs, pafs.LocalFileSystem):
                # the sidecar first, the records file last: its rename is the commit
                side = Path(final + SHA256_SUFFIX)
                write_text_atomic(side, hashlib.sha256(data).hexdigest() + "\n")
            self.fs.move(tmp, final)
        except BaseException:
            if self.fs.get_file_info(tmp).type != pafs.FileType.NotFound:
                self.fs.delete_file(tmp)
            raise
        return final

    # -- rows of registered checkpoint kinds (intact.kinds) ---------------------------------
    def rows_path(self, kind: str, job_id: str) -> str:
        return self._p(ROWS_DIR, kind, f"{job_id}.parquet")

    def write_rows(
        self,
        kind: str,
        job_id: str,
        rows: list[dict[str, Any]],
        meta: dict[str, Any],
        axes: dict[str, Any] | None = None,
    ) -> str:
        """All rows of one job of a registered kind, atomically: the sidecar with the file's
        SHA-256 first, the file's rename last (its commit). Every row carries the identity
        columns of evaluation records (`job_id`, `matrix`, `matrix_hash`, the checkpoint's
        SHA-256, its cell's `task`, `objective`, `train_seed` and `epoch` from `axes` unless
        the kind wrote them) and `meta` as JSON (`job_meta`)."""
        if not rows:
            raise ValueError(f"{kind} {job_id}: no rows to write")
        a = axes or {}
        ident = {
            "task": a.get("task"),
            "objective": a.get("objective"),
            "train_seed": a.get("seed"),
            "epoch": a.get("epoch"),
            "checkpoint_sha256": meta.get("checkpoint_sha256"),
            "matrix": meta.get("matrix"),
            "matrix_hash": meta.get("matrix_hash"),
        }
        text = json.dumps(meta, sort_keys=True)
        table = pa.Table.from_pylist(
            [{**ident, **r, "job_id": job_id, "job_meta": text} for r in rows]
        )
        buf = pa.BufferOutputStream()
        pq.write_table(table, buf)
        data = buf.getvalue().to_pybytes()
        final = self.rows_path(kind, job_id)
        folder = final.rsplit("/", 1)[0]
        self.fs.create_dir(folder, recursive=True)
        tmp = f"{folder}/.{job_id}.{uuid.uuid4().hex}.tmp"
        try:
            with self.fs.open_output_stream(tmp + SHA256_SUFFIX) as out:
                out.write((hashlib.sha256(data).hexdigest() + "\n").encode())
            self.fs.move(tmp + SHA256_SUFFIX, final + SHA256_SUFFIX)
            with self.fs.open_output_stream(tmp) as out:
                out.write(data)
            self.fs.move(tmp, final)
        except BaseException:
            for leftover in (tmp, tmp + SHA256_SUFFIX):
                if self.fs.get_file_info(leftover).type != pafs.FileType.NotFound:
                    self.fs.delete_file(leftover)
            raise
        return final

    def done_rows(self, kind: str) -> set[str]:
        """The ids of the completed jobs of `kind`: a rows file whose bytes hash to its
        sidecar. A damaged one is never counted; in a writable store it is moved aside with
        its sidecar (deleted on object storage), so its job runs again."""
        sel = pafs.FileSelector(self._p(ROWS_DIR, kind), allow_not_found=True)
        names = {
            info.base_name for info in self.fs.get_file_info(sel)
            if info.type == pafs.FileType.File
        }  # fmt: skip
        done = set()
        for name in sorted(n for n in names if n.endswith(".parquet") and n[0] != "."):
            job_id = name[: -len(".parquet")]
            path = self.rows_path(kind, job_id)
            try:
                with self.fs.open_input_stream(path + SHA256_SUFFIX) as f:
                    want = f.read().decode().strip()
                with self.fs.open_input_stream(path) as f:
                    got = hashlib.sha256(f.read()).hexdigest()
            except (OSError, UnicodeDecodeError):
                want, got = "", "unreadable"
            if got == want:
                done.add(job_id)
                continue
            why = f"{kind} rows do not match their SHA-256"
            if self.local:
                self._damage([Path(path), Path(path + SHA256_SUFFIX)], why)
                continue
            self.damaged[path] = why
            if self.writable:  # no rename on object storage: the damaged copy goes
                for leftover in (path, path + SHA256_SUFFIX):
                    with contextlib.suppress(OSError):
                        self.fs.delete_file(leftover)
        return done

    def read_rows(self, kind: str, job_ids: set[str] | None = None) -> pa.Table:
        """The rows of `job_ids` (default: every done job) of `kind`, each file once."""
        ids = self.done_rows(kind) if job_ids is None else set(job_ids)
        tables = [pq.read_table(self.rows_path(kind, i), filesystem=self.fs) for i in sorted(ids)]
        return pa.concat_tables(tables, promote_options="permissive") if tables else pa.table({})

    def record_files(self, eval_ids: set[str] | None = None) -> tuple[list[str], bool]:
        """The files holding the records of `eval_ids` (default: every done evaluation):
        the parts that hold any of them and the per-job files of the others, each id in
        exactly one file. The flag says whether a part also holds other evaluations, so a
        reader must keep only the rows of `eval_ids`."""
        ids = self.done_evals() if eval_ids is None else set(eval_ids)
        files: list[str] = []
        folded: set[str] = set()
        mixed = False
        for part in self.verified_parts():
            held = ids.intersection(part.evals)
            if held:
                files.append(str(self.parts_dir() / part.path))
                folded |= held
                mixed = mixed or len(held) < len(part.evals)
        files += [self.records_path(i) for i in sorted(ids - folded)]
        return files, mixed

    def read_records(self, eval_ids: set[str] | None = None) -> pa.Table:
        """The rows of `eval_ids` (default: every done evaluation), each exactly once, in
        the declared schema (a file written before it is upgraded as it is read)."""
        ids = self.done_evals() if eval_ids is None else set(eval_ids)
        files, mixed = self.record_files(ids)
        tables = [conform(pq.read_table(f, filesystem=self.fs)) for f in files]
        if not tables:
            return pa.table({})
        table = pa.concat_tables(tables, promote_options="permissive")
        if mixed:
            table = table.filter(pc.is_in(table["job_id"], pa.array(sorted(ids), pa.string())))
        return table

    # -- the ledger ---------------------------------------------------------------------------
    def _ledger(self, job_id: str) -> Path:
        return Path(self._p(LEDGER_DIR, f"{job_id}.json"))

    def _write_ledger(self, job_id: str, text: str) -> None:
        """Atomically: a rename on a local disk, one PUT (whole or absent) on object storage."""
        if self.local:
            write_text_atomic(self._ledger(job_id), text)
            return
        with self.fs.open_output_stream(self._p(LEDGER_DIR, f"{job_id}.json")) as out:
            out.write(text.encode("utf-8"))

    def _read_ledger(self, job_id: str) -> str:
        """The entry's text; FileNotFoundError when there is none."""
        if self.local:
            return self._ledger(job_id).read_text()
        try:
            with self.fs.open_input_stream(self._p(LEDGER_DIR, f"{job_id}.json")) as f:
                return f.read().decode("utf-8", "replace")
        except FileNotFoundError:
            raise
        except OSError as exc:  # pyarrow's S3 reports a missing key as a plain OSError
            if self.fs.get_file_info(self._p(LEDGER_DIR, f"{job_id}.json")).type == (
                pafs.FileType.NotFound
            ):
                raise FileNotFoundError(job_id) from None
            raise exc

    def record_failure(self, job_id: str, error: str, traceback: str) -> Failure:
        """Counts attempts across restarts; the latest error and traceback are kept. A
        ledger that cannot be written (a full disk) is said on stderr, never raised: the
        failure it would record must not take the driver down with it."""
        prev = self.failure(job_id)
        f = Failure(job_id, (prev.attempts if prev else 0) + 1, error, traceback)
        try:
            self._write_ledger(
                job_id, json.dumps({**f.__dict__, "time": time.time()}, sort_keys=True)
            )
        except OSError as exc:
            print(
                f"store {self.root}: cannot record the failure of {job_id}: {exc}", file=sys.stderr
            )
        return f

    def failure(self, job_id: str) -> Failure | None:
        path = self._ledger(job_id)
        try:
            d = json.loads(self._read_ledger(job_id))
            return Failure(d["job_id"], int(d["attempts"]), d["error"], d["traceback"])
        except FileNotFoundError:
            return None
        except (ValueError, KeyError, TypeError):  # a torn or edited ledger entry
            if self.local:
                self._damage([path], f"{path.name} is not a ledger entry")
            else:
                self.damaged[str(path)] = f"{path.name} is not a ledger entry"
            return None

    @contextmanager
    def lock(self, wait_s: float = 0.0) -> Iterator[None]:
        """Holds the store for one driver: a second `intact run` on the same store is
        refused while the first runs (an advisory `flock`, released by the kernel when the
        holder dies, so a killed driver leaves no stale lock), after waiting up to `wait_s`
        for it (a stopped job's driver can take a while to exit). A store on object storage
        has no disk to lock on: its lock is a local file keyed by the store's URI
        (`objstore.lock_path`), so it keeps out a second driver on the same machine only;
        run one driver per remote store."""
        path = Path(self._p(LOCK_FILE)) if self.local else lock_path(self.root)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + wait_s
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() < deadline:
                        time.sleep(0.5)
                        continue
                    holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
                    waited = f" (waited {wait_s:g} s)" if wait_s else ""
                    raise StoreError(
                        f"store {self.root} is in use by another run ({holder or 'unknown'})"
                        f"{waited}; wait for it to finish, or give this run another store"
                    ) from None
            os.ftruncate(fd, 0)
            info = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%c')}"
            os.pwrite(fd, info.encode(), 0)
            yield
        finally:
            os.close(fd)  # closing the descriptor releases the lock

    def set_aside(self) -> list[Path]:
        """The files earlier runs moved under `damaged/`."""
        if not self.local:
            sel = pafs.FileSelector(self._p(DAMAGED_DIR), recursive=True, allow_not_found=True)
            files = self.fs.get_file_info(sel)
            return sorted(Path(i.path) for i in files if i.type == pafs.FileType.File)
        folder = Path(self._p(DAMAGED_DIR))
        return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []

    def clean_temporaries(self, older_than_s: float = 3600.0) -> int:
        """Removes the temporary files of writes that never finished (a killed process, a
        full disk) once they are older than any write in flight; returns how many."""
        if not self.local:
            return 0  # object stores: no temporaries of renames (a PUT is whole or absent)
        now = time.time()
        removed = 0
        for sub in (RECORDS_DIR, LEDGER_DIR):
            folder = Path(self._p(sub))
            if not folder.is_dir():
                continue
            for p in folder.glob(".*.tmp*"):  # `.<name>.<uuid>.tmp`, `.<name>.tmp-<pid>`
                try:
                    if now - p.stat().st_mtime > older_than_s:
                        p.unlink()
                        removed += 1
                except FileNotFoundError:
                    continue
        return removed

    def clear_failure(self, job_id: str) -> None:
        if self.local:
            self._ledger(job_id).unlink(missing_ok=True)
            return
        with contextlib.suppress(FileNotFoundError):
            self.fs.delete_file(self._p(LEDGER_DIR, f"{job_id}.json"))
