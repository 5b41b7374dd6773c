"""The store: where a matrix's artifacts and records live, and the only judge of what is done.

Layout under the root:
    datasets/<dataset-id>/        HDF5 + manifest.json + SHA256SUMS (read locally by training)
    checkpoints/<train-id>/       epoch_N.pt + epoch_N.pt.sha256
    records/<eval-id>.parquet     one file per evaluation job, many episode rows
    ledger/<job-id>.json          failures (with traceback) and attempt counts

Completion is decided by what the store holds, never by a controller's memory: an
evaluation is done when its Parquet file exists under its id, and that file only appears by
an atomic rename of a complete temporary file, so a crash leaves either nothing or the whole
result. Records go through a pyarrow filesystem, so the root may later be a URI.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from intact.contract import (
    CHECKPOINTS_DIR,
    DATASETS_DIR,
    LEDGER_DIR,
    MANIFEST_FILE,
    RECORDS_DIR,
    SHA256_SUFFIX,
    STORE_DIRS,
    SUMS_FILE,
    checkpoint_name,
)


@dataclass(frozen=True)
class Failure:
    job_id: str
    attempts: int
    error: str
    traceback: str


class StoreError(ValueError):
    """A store root that cannot be used (a file, under a file, not writable): user input."""


class Store:
    """`create=False` opens a store for reading (plan, status, results): nothing is written,
    and a store that does not exist yet reads as empty."""

    def __init__(self, root: str | os.PathLike[str], *, create: bool = True) -> None:
        text = str(root)
        if "://" not in text:
            text = str(Path(text).resolve())
        self.fs, self.base = pafs.FileSystem.from_uri(text)
        self.root = text
        self._check_root()
        if create:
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

    def dataset_done(self, dataset_id: str) -> bool:
        d = Path(self._p(DATASETS_DIR, dataset_id))
        return (d / MANIFEST_FILE).exists() and (d / SUMS_FILE).exists()

    def checkpoint(self, train_id: str, epoch: int) -> tuple[Path, str] | None:
        """(path, sha256) of a finished epoch checkpoint, or None."""
        path = Path(self._p(CHECKPOINTS_DIR, train_id, checkpoint_name(epoch)))
        side = path.with_name(path.name + SHA256_SUFFIX)
        if not (path.exists() and side.exists()):
            return None
        return path, side.read_text().split()[0]

    # -- evaluation records ------------------------------------------------------------------
    def records_path(self, eval_id: str) -> str:
        return self._p(RECORDS_DIR, f"{eval_id}.parquet")

    def done_evals(self) -> set[str]:
        """One listing of the records folder: the ids of every completed evaluation."""
        sel = pafs.FileSelector(self._p(RECORDS_DIR), allow_not_found=True)
        return {
            Path(info.path).name[: -len(".parquet")]
            for info in self.fs.get_file_info(sel)
            if info.type == pafs.FileType.File and info.path.endswith(".parquet")
        }

    def write_records(
        self, eval_id: str, records: list[dict[str, Any]], meta: dict[str, Any]
    ) -> str:
        """Write all rows of one evaluation atomically; the job id travels in every row and
        in the file's metadata. Writing the same id twice keeps exactly one file."""
        if not records:
            raise ValueError(f"evaluation {eval_id}: no records to write")
        rows = [{**r, "job_id": eval_id} for r in records]
        table = pa.Table.from_pylist(rows)
        table = table.replace_schema_metadata(
            {"intact.job": json.dumps({"job_id": eval_id, **meta}, sort_keys=True)}
        )
        final = self.records_path(eval_id)
        tmp = self._p(RECORDS_DIR, f".{eval_id}.{uuid.uuid4().hex}.tmp")
        with self.fs.open_output_stream(tmp) as out:
            pq.write_table(table, out)
        self.fs.move(tmp, final)
        return final

    def read_records(self, eval_ids: set[str] | None = None) -> pa.Table:
        ids = sorted(self.done_evals() if eval_ids is None else eval_ids)
        tables = [pq.read_table(self.records_path(i), filesystem=self.fs) for i in ids]
        return pa.concat_tables(tables, promote_options="default") if tables else pa.table({})

    # -- the ledger ---------------------------------------------------------------------------
    def _ledger(self, job_id: str) -> Path:
        return Path(self._p(LEDGER_DIR, f"{job_id}.json"))

    def record_failure(self, job_id: str, error: str, traceback: str) -> Failure:
        """Counts attempts across restarts; the latest error and traceback are kept."""
        prev = self.failure(job_id)
        f = Failure(job_id, (prev.attempts if prev else 0) + 1, error, traceback)
        path = self._ledger(job_id)
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
        tmp.write_text(json.dumps({**f.__dict__, "time": time.time()}, sort_keys=True))
        os.replace(tmp, path)
        return f

    def failure(self, job_id: str) -> Failure | None:
        path = self._ledger(job_id)
        if not path.exists():
            return None
        d = json.loads(path.read_text())
        return Failure(d["job_id"], int(d["attempts"]), d["error"], d["traceback"])

    def clear_failure(self, job_id: str) -> None:
        self._ledger(job_id).unlink(missing_ok=True)
