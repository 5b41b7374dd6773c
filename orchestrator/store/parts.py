"""The compacted records of a store: the parts manifest `records/parts/manifest.json` (the
list of committed parts and the evaluations each holds), which parts still check out against
it, and the per-job files a committed part makes redundant. `orchestrator.store.compact`
writes the parts; this module is how every reader sees them, on a local disk or a bucket.

The manifest only changes by one write that is whole or absent (an atomic rename on a local
disk, one conditional PUT on a bucket), so a part exists for a reader exactly when the
manifest lists it. A listed part that no longer checks out (locally: its hash; on a bucket:
its size, see `verified_parts`) is damaged, never counted, and set aside in a writable
store."""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.fs as pafs

from intact.contract import RECORDS_DIR, SHA256_SUFFIX
from intact.data.manifest import sha256_file, write_text_atomic
from orchestrator.store.layout import StoreError
from orchestrator.store.objstore import (
    PRECONDITION_FAILED,
    display,
    is_s3,
    s3_client,
    s3_error_code,
)
from orchestrator.store.records import PARTS_DIR, PARTS_MANIFEST, SCHEMA_VERSION
from orchestrator.store.verify import Checked, Verify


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


def _path(part: Part) -> str:
    return part.path


@dataclass(frozen=True)
class Manifest:
    """The parts manifest as one read found it: its parts, whether it existed, and on a
    bucket (read for an update) its ETag. A commit replaces exactly this version."""

    parts: list[Part]
    exists: bool
    etag: str | None = None


class Parts(Verify):
    """The parts manifest, read, written and checked."""

    def records_dir(self) -> str:
        """`records/` in the store's filesystem (any kind of store)."""
        return self._p(RECORDS_DIR)

    def parts_dir(self) -> Path:
        return Path(self._p(RECORDS_DIR, PARTS_DIR))

    def parts_path(self, *rel: str) -> str:
        """A path under `records/parts/` in the store's filesystem (any kind of store)."""
        return self._p(RECORDS_DIR, PARTS_DIR, *rel)

    def parts(self) -> list[Part]:
        """The committed parts, as the manifest lists them (none before a compaction)."""
        return self.read_manifest().parts

    def read_manifest(self, for_update: bool = False) -> Manifest:
        """The manifest, read through the store's filesystem; `for_update` (a pass that
        will commit over it) reads it on a bucket with the ETag of the very bytes read,
        which pyarrow does not give. A manifest that does not parse is an error, not an
        empty list: reading it as empty would recompute every compacted evaluation."""
        path = self.parts_path(PARTS_MANIFEST)
        etag = None
        try:
            if for_update and not self.local:
                text, etag = self._get_object(path)
            else:
                with self.fs.open_input_stream(path) as f:
                    text = f.read().decode("utf-8")
            doc = json.loads(text)
            parts = [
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
            return Manifest([], exists=False)
        except (ValueError, KeyError, TypeError) as exc:
            raise StoreError(
                f"store {display(self.root)}: {path} is not a parts manifest "
                f"({type(exc).__name__}: {exc}); restore it from a backup, or move it away to "
                "recompute its evaluations"
            ) from None
        return Manifest(parts, exists=True, etag=etag)

    def _conditional(self) -> None:
        """Refuses an update of the manifest on an object store other than S3: it has no
        conditional write here, so a second writer's manifest could be overwritten."""
        if not is_s3(self.root):
            raise StoreError(
                f"store {display(self.root)}: the parts manifest is updated on a local disk "
                "or an s3:// bucket only (by a conditional write)"
            )

    def _get_object(self, path: str) -> tuple[str, str]:
        """(text, ETag) of an object of a bucket store, in one request."""
        self._conditional()
        bucket, key = path.split("/", 1)
        try:
            got = s3_client(self.root).get_object(Bucket=bucket, Key=key)
        except Exception as exc:
            if s3_error_code(exc) in ("NoSuchKey", "404"):
                raise FileNotFoundError(path) from None
            raise
        return got["Body"].read().decode("utf-8"), str(got["ETag"])

    def write_parts(self, parts: list[Part], over: Manifest) -> None:
        """Replaces the manifest `over` (as read at the start of the pass) by `parts`: the
        commit point of a compaction (or of a gc that rewrote parts). Parts not listed here
        do not exist for any reader. On a local disk one atomic rename (the kernel lock
        keeps every other writer out); on a bucket one PUT conditional on `over`
        (`If-Match` its ETag, `If-None-Match: *` when there was none), so a manifest that
        anyone else wrote since is never overwritten: the commit is refused instead."""
        self.check_lease()
        doc = {"schema": SCHEMA_VERSION, "parts": [p.to_json() for p in sorted(parts, key=_path)]}
        text = json.dumps(doc, indent=1) + "\n"
        if self.local:
            write_text_atomic(self.parts_path(PARTS_MANIFEST), text)
            return
        if over.exists and not over.etag:
            raise StoreError(
                f"store {display(self.root)}: the parts manifest was not read for an update "
                "(no ETag), so it cannot be replaced by a conditional write; nothing committed"
            )
        self._conditional()
        bucket, key = self.parts_path(PARTS_MANIFEST).split("/", 1)
        condition = {"IfMatch": str(over.etag)} if over.exists else {"IfNoneMatch": "*"}
        try:
            s3_client(self.root).put_object(
                Bucket=bucket, Key=key, Body=text.encode("utf-8"), **condition
            )
        except Exception as exc:
            if s3_error_code(exc) not in PRECONDITION_FAILED:
                raise
            raise StoreError(
                f"store {display(self.root)}: the parts manifest changed since this pass "
                "read it (another writer committed meanwhile); nothing was committed: run "
                "the pass again"
            ) from None

    def verified_parts(
        self,
        known: Checked | None = None,
        verified: Checked | None = None,
        listed: list[Part] | None = None,
    ) -> list[Part]:
        """The committed parts whose bytes hash to the manifest's digest. A damaged one is
        never counted (its evaluations run again) and, in a writable store, moved under
        `damaged/`; a missing one (moved aside earlier) is simply absent. Checked digests
        go in `verified` under `parts/<path>` (the index `done_evals` keeps). On a bucket
        the check is by size (`_sized_parts`). `listed`: the parts of a manifest already
        read (default: read it now)."""
        listed = self.parts() if listed is None else listed
        if not self.local:
            return self._sized_parts(listed)
        known = self._read_verified() if known is None else known
        good = []
        for part in listed:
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

    def _sized_parts(self, listed: list[Part]) -> list[Part]:
        """On a bucket: the listed parts whose objects exist at the manifest's size, from
        one listing. Hashing them would download every part for each `done_evals`; a PUT
        is whole or absent, so a crash never leaves a cut part, and the size catches an
        object replaced since (as a remote checkpoint is checked). A part of another size
        is damaged: never counted, and set aside in a writable store."""
        sel = pafs.FileSelector(self.parts_path(), recursive=True, allow_not_found=True)
        sizes = {i.path: i.size for i in self.fs.get_file_info(sel) if i.type == pafs.FileType.File}
        good = []
        for part in listed:
            path = self.parts_path(part.path)
            if path not in sizes:
                continue
            if sizes[path] != part.bytes:
                name = part.path.rsplit("/", 1)[-1]
                self._damage([path, path + SHA256_SUFFIX], f"{name} is not the manifest's size")
                continue
            good.append(part)
        return good

    def _done_parts(self, known: Checked, verified: Checked) -> set[str]:
        """The ids of the verified parts, less any that a failed part also lists (an
        evaluation whose rows span two parts is done only while both check out)."""
        listed = self.parts()
        good = self.verified_parts(known, verified, listed)
        lost = {e for part in listed if part not in good for e in part.evals}
        return {e for part in good for e in part.evals} - lost

    def per_job_files(self) -> dict[str, str]:
        """eval id -> its per-job records file under `records/` (a path of the store's
        filesystem)."""
        sel = pafs.FileSelector(self.records_dir(), allow_not_found=True)
        return {
            i.base_name[: -len(".parquet")]: i.path
            for i in self.fs.get_file_info(sel)
            if i.type == pafs.FileType.File
            and i.base_name.endswith(".parquet")
            and not i.base_name.startswith(".")
        }

    def delete_files(self, paths: list[str]) -> None:
        """Deletes files of the store's filesystem, in order; missing ones are fine."""
        for p in paths:
            with contextlib.suppress(FileNotFoundError):
                self.fs.delete_file(p)

    def clean_folded(self, parts: list[Part] | None = None) -> int:
        """Deletes the per-job files (and sidecars) whose evaluation a committed, verified
        part holds: what a compaction stopped between its commit and its deletions leaves.
        Safe at any time (their rows are in the part); returns how many records files."""
        if not self.writable:
            return 0
        good = self.verified_parts() if parts is None else parts
        held = {e for p in good for e in p.evals}
        files = self.per_job_files()
        doomed = sorted(held & set(files))
        for eval_id in doomed:
            self.delete_files([files[eval_id] + SHA256_SUFFIX, files[eval_id]])
        return len(doomed)
