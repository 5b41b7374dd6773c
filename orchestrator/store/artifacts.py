"""A store's artefacts one at a time: whether a dataset or an epoch checkpoint is done and
what a job reading it is handed, and the atomic writes of an evaluation's records and of a
registered kind's rows.

A checkpoint counts only when it hashes to its sidecar; on object storage a dataset or a
checkpoint is done when its commit exists and names its files, and a checkpoint's hash is
the committed one. Records and rows appear only by an atomic rename of a complete file (its
sidecar written first), so a crash leaves either nothing or the whole result. Records go
through a pyarrow filesystem, so the root may be a URI."""

from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from intact.contract import (
    CHECKPOINTS_DIR,
    DATASETS_DIR,
    MANIFEST_FILE,
    RECORDS_DIR,
    ROWS_DIR,
    SHA256_SUFFIX,
    SUMS_FILE,
    checkpoint_name,
)
from intact.data.manifest import write_text_atomic
from orchestrator.store.objstore import Published, epoch_dir
from orchestrator.store.records import records_table
from orchestrator.store.staging import ATTEMPTS_DIR, COMMIT_FILE, read_commit
from orchestrator.store.verify import Verify


class Artifacts(Verify):
    """Datasets, checkpoints, records files and rows files: each found, checked and
    written by its job's id."""

    # -- datasets and checkpoints -----------------------------------------------------------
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

    # -- evaluation records -----------------------------------------------------------------
    def records_path(self, eval_id: str) -> str:
        return self._p(RECORDS_DIR, f"{eval_id}.parquet")

    def write_records(
        self, eval_id: str, records: list[dict[str, Any]], meta: dict[str, Any]
    ) -> str:
        """Write all rows of one evaluation atomically, in the declared schema
        (`orchestrator.store.records`); the job id, and the `matrix` and `matrix_hash` of `meta`
        when given, travel in every row and in the file's metadata. Writing the same id
        twice keeps exactly one file."""
        self.check_lease()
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
            if self.local:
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
        self.check_lease()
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
