"""How a store knows an artefact's bytes are whole, and what it does when they are not: a
file checked against its SHA-256 sidecar (and remembered, in memory and in
`records/.verified`, by size and mtime as git's index does), and a damaged artefact noted
and, in a writable store, moved under `damaged/` so its job runs again. A damaged file is
never counted as done."""

from __future__ import annotations

import contextlib
import os
import time
import uuid
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

import pyarrow.fs as pafs

from intact.contract import RECORDS_DIR
from intact.data.manifest import sha256_file, write_text_atomic
from orchestrator.store.layout import DAMAGED_DIR, Layout
from orchestrator.store.staging import COMMIT_FILE

VERIFIED_FILE = ".verified"  # records/.verified: the hashes already checked (see done_evals)
RACY_NS = 2_000_000_000  # files modified this recently are not trusted to the index

# name -> (size, mtime_ns, sidecar size, sidecar mtime_ns, sha256): one line of `.verified`
Checked = dict[str, tuple[int, int, int, int, str]]


class Verify(Layout):
    """The checks every reader of a store shares: hashing against sidecars, the index of
    hashes already checked, and setting damaged artefacts aside."""

    def __init__(
        self, root: str | os.PathLike[str], *, create: bool = True, waits: bool = False
    ) -> None:
        super().__init__(root, create=create, waits=waits)
        # damaged artefacts met so far: path -> why (moved aside when the store is writable)
        self.damaged: dict[str, str] = {}
        self._verified: dict[str, tuple[int, int, str]] = {}  # path -> (size, mtime, sha)
        self._committed: dict[str, str] = {}  # remote checkpoint folder -> attempt checked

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

    def _damage(self, paths: Sequence[str | Path], why: str) -> None:
        """Notes a damaged artefact and, in a writable store, moves its files under
        `damaged/` (kept for inspection, out of every listing) so the job runs again: a
        rename on a local disk, a copy and a delete on object storage."""
        key = str(paths[0])
        self.damaged[key] = why
        if not self.writable:
            return
        stamp = time.strftime("%Y%m%dT%H%M%S") + f"-{uuid.uuid4().hex[:6]}"
        for p in map(str, paths):
            if self.fs.get_file_info(p).type == pafs.FileType.NotFound:
                continue
            rel = PurePosixPath(p).relative_to(self.base)
            dest = self._p(DAMAGED_DIR, *rel.parts[:-1], f"{rel.name}.{stamp}")
            if self.local:
                Path(dest).parent.mkdir(parents=True, exist_ok=True)
            self.fs.move(p, dest)
        self._verified.pop(key, None)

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

    def set_aside(self) -> list[Path]:
        """The files earlier runs moved under `damaged/`."""
        if not self.local:
            sel = pafs.FileSelector(self._p(DAMAGED_DIR), recursive=True, allow_not_found=True)
            files = self.fs.get_file_info(sel)
            return sorted(Path(i.path) for i in files if i.type == pafs.FileType.File)
        folder = Path(self._p(DAMAGED_DIR))
        return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []

    # -- records/.verified: the hashes already checked, kept across processes ---------------
    def _verified_path(self) -> Path:
        return Path(self._p(RECORDS_DIR, VERIFIED_FILE))

    def _read_verified(self) -> Checked:
        """The index as written; an unreadable or torn one is simply empty (everything is
        hashed again)."""
        out: Checked = {}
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

    def _write_verified(self, verified: Checked) -> None:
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
