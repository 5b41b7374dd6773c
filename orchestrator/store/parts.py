"""The compacted records of a local store: the parts manifest `records/parts/manifest.json`
(the list of committed parts and the evaluations each holds), which parts still hash to it,
and the per-job files a committed part makes redundant. `orchestrator.store.compact` writes
the parts; this module is how every reader sees them.

The manifest only changes by one atomic rename, so a part exists for a reader exactly when
the manifest lists it; a part that no longer hashes to the manifest's digest is damaged,
never counted, and set aside in a writable store."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from intact.contract import RECORDS_DIR, SHA256_SUFFIX
from intact.data.manifest import sha256_file, write_text_atomic
from orchestrator.store.layout import StoreError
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


class Parts(Verify):
    """The parts manifest, read, written and checked."""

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
        self, known: Checked | None = None, verified: Checked | None = None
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

    def _done_parts(self, known: Checked, verified: Checked) -> set[str]:
        """The ids of the verified parts, less any that a failed part also lists (an
        evaluation whose rows span two parts is done only while both check out)."""
        good = self.verified_parts(known, verified)
        lost = {e for part in self.parts() if part not in good for e in part.evals}
        return {e for part in good for e in part.evals} - lost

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
        if not self.local or not self.writable:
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
