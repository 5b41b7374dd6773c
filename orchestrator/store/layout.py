"""Where a store is and where each artefact lies in it: the root (a directory or an
object-storage URI), its checks, the paths of its folders, and the folders jobs write.

Layout under the root:
    datasets/<dataset-id>/        HDF5 + manifest.json + SHA256SUMS (read locally by training)
    checkpoints/<train-id>/       epoch_N.pt + epoch_N.pt.sha256
    records/<eval-id>.parquet     one file per evaluation job, many episode rows, + .sha256
    records/parts/                what `intact store compact` folded them into: partitions
                                  task=<t>/objective=<o>/part-<sha>.parquet (+ .sha256) and
                                  manifest.json, the list of committed parts and their ids
    rows/<kind>/<job-id>.parquet  the rows of a registered checkpoint kind, + .sha256
    ledger/<job-id>.json          failures (with traceback) and attempt counts
    damaged/...                   artefacts that failed their hash, moved aside

A store on object storage (`s3://bucket/prefix`, see `orchestrator.store.objstore`) has no
shared disk: datasets and checkpoints are published there by `orchestrator.store.staging`
(files under `<dir>/attempts/<uuid>/`, visible once `<dir>/COMMIT.json` names them), as
`datasets/<id>/` and `checkpoints/<train-id>/epoch_<N>/` (the checkpoint, its sidecar, its
training state and the metrics so far), and read by workers through a node-local cache
(`orchestrator.executors.remote`)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pyarrow.fs as pafs

from intact.contract import LEDGER_DIR, RECORDS_DIR, STORE_DIRS
from orchestrator.store.objstore import (
    Destination,
    StoreURIError,
    canonical,
    display,
    is_local,
    open_filesystem,
)
from orchestrator.store.outage import impatient

# damaged/<kind>/...: artefacts that failed their hash, moved aside for inspection (the
# orchestrator's own folder: no job writes or reads it)
DAMAGED_DIR = "damaged"


class StoreError(ValueError):
    """A store root that cannot be used (a file, under a file, not writable): user input."""


class Layout:
    """A store's root and paths. `create=False` opens a store for reading (plan, status,
    results): nothing is written, and a store that does not exist yet reads as empty."""

    # the driver's lease of a store on S3 while it holds one (`orchestrator.store.lease`)
    lease: Any = None

    def check_lease(self) -> None:
        """Refuses to commit once the driver's lease of its bucket store was lost."""
        if self.lease is not None:
            self.lease.check()

    def __init__(
        self, root: str | os.PathLike[str], *, create: bool = True, waits: bool = False
    ) -> None:
        self.writable = create
        self.root = canonical(root)
        try:
            self.fs, self.base = open_filesystem(self.root)
        except StoreURIError as exc:
            raise StoreError(f"store {exc}") from None
        self.local = is_local(self.root)
        if not self.local:
            self._check_remote(waits)
            return
        self._check_root()
        if create:
            for sub in STORE_DIRS:
                try:
                    self.fs.create_dir(self._p(sub), recursive=True)
                except OSError as exc:
                    raise StoreError(f"store {self.root}: cannot create {sub}/: {exc}") from None
            if not os.access(self.base, os.W_OK):
                raise StoreError(f"store {self.root}: not writable")

    def _check_root(self) -> None:
        """The root, and every folder above it, must be a directory or not exist yet."""
        for path in (Path(self.base), *Path(self.base).parents):
            if path.exists():
                if not path.is_dir():
                    what = "is a file" if path == Path(self.base) else f"lies under the file {path}"
                    raise StoreError(f"store {self.root}: {what}; give a directory")
                return

    def _check_remote(self, waits: bool) -> None:
        """A store on object storage must answer and its bucket must exist: one line naming
        the problem now, rather than a traceback from the first job that writes. A worker's
        store (`waits`) was checked by its driver, so it waits out an outage here as in
        every later call (`orchestrator.store.outage`)."""
        bucket = self.base.split("/", 1)[0]
        fs = self.fs if waits else impatient(self.fs)
        try:
            info = fs.get_file_info(bucket)
        except OSError as exc:
            why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StoreError(f"store {display(self.root)}: cannot reach it: {why}") from None
        if info.type == pafs.FileType.NotFound:
            raise StoreError(
                f"store {display(self.root)}: the bucket {bucket!r} does not exist; create it "
                "first (intact never creates buckets)"
            )

    def probe(self) -> None:
        """One cheap call to a store on object storage: a driver whose workers wait out an
        outage of the endpoint waits it out too, and says so (`orchestrator.store.outage`),
        instead of sitting silent. Nothing on a local store."""
        if not self.local:
            self.fs.get_file_info(self.base)

    def _p(self, *parts: str) -> str:
        """A path of the store's filesystem, under the root."""
        return "/".join([self.base.rstrip("/"), *parts])

    # -- local artifact folders (training and evaluation read files) ------------------------
    def local_dir(self, kind: str, job_id: str) -> Path:
        """A job's artifact folder, created (for the jobs that write it)."""
        path = self.artifact_dir(kind, job_id)
        path.mkdir(parents=True, exist_ok=True)
        return path

    def artifact_dir(self, kind: str, job_id: str) -> Path:
        """A job's artifact folder, not created (for readers)."""
        if not self.local:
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
