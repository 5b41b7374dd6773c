"""Artefacts on a store no two machines need to share a disk for: published under a
unique attempt key and made visible by one small commit object written last; read back
through a node-local cache keyed by content hash.

Object stores have no rename (a "move" is a copy and a delete, visible half-done) and no
appends, so a job's output folder is published as

    <dir>/attempts/<attempt-uuid>/<file>...   the files, uploaded first
    <dir>/COMMIT.json                         {"attempt": ..., "files": {name: {sha256, size}}}

A reader looks at `COMMIT.json` only: before it exists the artefact does not exist; once it
exists it names exactly one attempt whose files it lists with their hashes. Two attempts of
one job (a retried task, a second driver) upload into different folders and each writes
one whole commit object, so readers see one complete copy or the other, never a mix. What
a reader fetches lands in `<cache>/<sha256>` after its hash is checked, so a node downloads
each content once however many jobs read it, and a damaged download is never used.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

import pyarrow.fs as pafs

from intact.data.manifest import sha256_file
from orchestrator.store.outage import missing

COMMIT_FILE = "COMMIT.json"
ATTEMPTS_DIR = "attempts"
CHUNK = 1 << 20


class StagingError(OSError):
    """A published artefact that does not match its commit (missing, wrong size or hash)."""


@dataclass(frozen=True)
class Entry:
    sha256: str
    size: int


@dataclass(frozen=True)
class Commit:
    attempt: str
    files: dict[str, Entry]

    def to_json(self) -> str:
        files = {k: {"sha256": e.sha256, "size": e.size} for k, e in sorted(self.files.items())}
        return json.dumps({"attempt": self.attempt, "files": files}, sort_keys=True) + "\n"

    @staticmethod
    def from_json(text: str) -> Commit:
        data = json.loads(text)
        files = {k: Entry(str(v["sha256"]), int(v["size"])) for k, v in data["files"].items()}
        return Commit(str(data["attempt"]), files)


def _join(*parts: str) -> str:
    return "/".join(p.strip("/") if i else p.rstrip("/") for i, p in enumerate(parts))


def _hash_file(path: Path) -> Entry:
    return Entry(sha256_file(path), path.stat().st_size)


def publish(fs: pafs.FileSystem, remote_dir: str, files: dict[str, Path]) -> Commit:
    """Upload `files` (name under the artefact -> local path) under a fresh attempt key,
    then write the commit object naming them: the artefact becomes visible in one put."""
    attempt = uuid.uuid4().hex
    entries: dict[str, Entry] = {}
    for name, local in sorted(files.items()):
        if name.startswith("/") or ".." in Path(name).parts:
            raise ValueError(f"{name!r}: an artefact's file names are relative, without '..'")
        entries[name] = _hash_file(local)
        dest = _join(remote_dir, ATTEMPTS_DIR, attempt, name)
        fs.create_dir(dest.rsplit("/", 1)[0], recursive=True)
        with local.open("rb") as src, fs.open_output_stream(dest) as out:
            shutil.copyfileobj(src, out, CHUNK)
    commit = Commit(attempt, entries)
    with fs.open_output_stream(_join(remote_dir, COMMIT_FILE)) as out:
        out.write(commit.to_json().encode())
    return commit


def read_commit(fs: pafs.FileSystem, remote_dir: str) -> Commit | None:
    """The artefact's commit, or None while it is not (completely) published. A commit
    object that does not parse is treated as absent: the job runs again and replaces it."""
    try:
        with fs.open_input_stream(_join(remote_dir, COMMIT_FILE)) as f:
            text = f.read().decode("utf-8")
    except OSError as exc:
        if missing(exc):
            return None
        raise  # a commit that could not be read is not an absent one: no job runs twice
    try:
        return Commit.from_json(text)
    except (ValueError, KeyError, TypeError):
        return None


class Cache:
    """A node-local, content-addressed cache of published files (`<root>/<sha256>`)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, entry: Entry) -> Path:
        return self.root / entry.sha256

    def fetch(self, fs: pafs.FileSystem, remote_dir: str, commit: Commit, name: str) -> Path:
        """The local copy of one committed file, downloaded once and checked by hash."""
        entry = commit.files[name]
        cached = self.path(entry)
        if cached.exists() and cached.stat().st_size == entry.size:
            return cached
        src = _join(remote_dir, ATTEMPTS_DIR, commit.attempt, name)
        tmp = cached.with_name(f".{entry.sha256}.{uuid.uuid4().hex}.part")
        h = hashlib.sha256()
        try:
            with fs.open_input_stream(src) as f, tmp.open("wb") as out:
                while block := f.read(CHUNK):
                    h.update(block)
                    out.write(block)
        except FileNotFoundError:
            tmp.unlink(missing_ok=True)
            raise StagingError(f"{src}: committed but missing") from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        if h.hexdigest() != entry.sha256 or tmp.stat().st_size != entry.size:
            tmp.unlink(missing_ok=True)
            raise StagingError(f"{src}: does not match its commit (sha256 {h.hexdigest()[:12]})")
        os.replace(tmp, cached)  # atomic: a concurrent fetch of the same content is harmless
        return cached

    def materialise(self, fs: pafs.FileSystem, remote_dir: str, commit: Commit, into: Path) -> Path:
        """A local folder holding every committed file under its name (hard links into the
        cache where the filesystem allows, copies elsewhere), for code that reads a folder."""
        into.mkdir(parents=True, exist_ok=True)
        for name in sorted(commit.files):
            cached = self.fetch(fs, remote_dir, commit, name)
            dest = into / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            if dest.exists() and dest.stat().st_size == commit.files[name].size:
                continue
            tmp = dest.with_name(f".{dest.name}.{uuid.uuid4().hex}")
            try:
                os.link(cached, tmp)
            except OSError:
                shutil.copyfile(cached, tmp)
            os.replace(tmp, dest)
        return into
