"""Keeping a store fast and small: `compact` folds per-job records files into partitioned
parts, `collect` (the `intact store gc` command) removes what no named matrix references.

A store of 100k evaluations holds 200k small files under `records/`: every query opens
every footer, and `done_evals` lists them all. Compaction folds them into one Parquet part
per (task, objective) and compaction pass, under `records/parts/task=<t>/objective=<o>/`,
with the same discipline as a single records file: each part is written whole under its
final, content-addressed name (its sidecar first; on a local disk under a temporary name,
then renamed; on a bucket by one PUT), and a part no manifest lists does not exist for any
reader. Then ONE write of `records/parts/manifest.json` commits them (an atomic rename on a
local disk; on a bucket one PUT conditional on the manifest the pass read, so a manifest
someone else wrote meanwhile is never overwritten: `Parts.write_parts`), and only then are
the folded files deleted. A crash before the commit leaves the store as it was (plus stray
parts the next pass removes); a crash after it leaves per-job files whose ids the manifest
already holds, which every reader counts once and the next pass (or `intact run`) deletes.

Both hold the store's lock (its lease on a bucket), so neither runs beside an `intact run`
on the same store. Both go through the store's filesystem (`store.fs`), so one code serves a
directory and a bucket; only writing a file whole and removing a folder differ.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from urllib.parse import quote

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from intact.contract import CHECKPOINTS_DIR, DATASETS_DIR, LEDGER_DIR, SHA256_SUFFIX
from orchestrator.store import DAMAGED_DIR, Part, Store, StoreError
from orchestrator.store.parts import Manifest
from orchestrator.store.records import PARTS_MANIFEST, RecordsError, conform
from orchestrator.store.staging import COMMIT_FILE

PARTITIONS = ("task", "objective")


@dataclass
class Compacted:
    """What one compaction did, for the command to print."""

    folded: int = 0  # per-job records files folded into new parts
    rows: int = 0  # rows in the new parts
    parts: list[Part] = field(default_factory=list)  # the new parts
    bytes_before: int = 0  # the folded files and their sidecars
    bytes_after: int = 0  # the new parts and their sidecars
    cleaned: int = 0  # per-job files an interrupted pass had folded already, deleted now
    strays: int = 0  # uncommitted part files of an interrupted pass, deleted
    dropped: list[str] = field(default_factory=list)  # manifest parts gone (damaged, moved)


def _listing(store: Store, folder: str, recursive: bool = False) -> list[pafs.FileInfo]:
    """What a folder of the store holds (files and folders), sorted by path."""
    sel = pafs.FileSelector(folder, recursive=recursive, allow_not_found=True)
    return sorted(store.fs.get_file_info(sel), key=lambda i: i.path)


def _sizes(store: Store, folder: str) -> dict[str, int]:
    """path -> size of the files directly in a folder: one listing, not a request a file."""
    return {i.path: i.size for i in _listing(store, folder) if i.type == pafs.FileType.File}


def _with_sidecar(path: str) -> list[str]:
    return [path, path + SHA256_SUFFIX]


def remove_files(store: Store, paths: Iterable[str]) -> None:
    """Deletes files that a committed manifest made redundant (missing ones are fine)."""
    store.delete_files(list(paths))


def _put(store: Store, path: str, data: bytes) -> None:
    """One file, whole under its final name or absent: on a local disk written under a
    temporary name and renamed; on a bucket one PUT (there is no rename there, and a PUT is
    whole or absent)."""
    if not store.local:
        with store.fs.open_output_stream(path) as out:
            out.write(data)
        return
    folder, name = path.rsplit("/", 1)
    Path(folder).mkdir(parents=True, exist_ok=True)
    tmp = f"{folder}/.{name}.{uuid.uuid4().hex}.tmp"
    try:
        with store.fs.open_output_stream(tmp) as out:
            out.write(data)
        store.fs.move(tmp, path)
    finally:
        store.delete_files([tmp])


def _partition_dir(values: tuple[object, ...]) -> str:
    """`task=<t>/objective=<o>`, each value percent-encoded so that no name escapes."""
    return "/".join(
        f"{k}={quote(str(v), safe='') if v is not None else '__null__'}"
        for k, v in zip(PARTITIONS, values, strict=True)
    )


def write_part(store: Store, folder: str, table: pa.Table) -> Part:
    """One part, committed to its final name (`part-<sha>.parquet`, its sidecar first) but
    not yet listed: it exists for readers only once a manifest lists it."""
    table = table.sort_by([("job_id", "ascending"), ("episode", "ascending")])
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf, compression="zstd")
    data = buf.getvalue().to_pybytes()
    digest = hashlib.sha256(data).hexdigest()
    name = f"part-{digest[:20]}.parquet"
    final = store.parts_path(folder, name)
    _put(store, final + SHA256_SUFFIX, (digest + "\n").encode())
    _put(store, final, data)
    evals = tuple(sorted(set(table["job_id"].to_pylist())))
    return Part(f"{folder}/{name}", digest, table.num_rows, len(data), evals)


def write_parts(store: Store, table: pa.Table) -> list[Part]:
    """The rows split by task and objective, one part each. An evaluation goes whole into
    the part of its first row, so each evaluation's rows are in exactly one part (a damaged
    part then loses whole evaluations, which run again, never half of one)."""
    keys: dict[tuple[object, ...], list[str]] = {}
    seen: set[str] = set()
    for row in table.select(["job_id", *PARTITIONS]).to_pylist():
        if row["job_id"] not in seen:
            seen.add(row["job_id"])
            keys.setdefault(tuple(row[k] for k in PARTITIONS), []).append(row["job_id"])
    parts = []
    for key, ids in sorted(keys.items(), key=lambda kv: str(kv[0])):
        mask = pc.is_in(table["job_id"], pa.array(ids, pa.string()))
        parts.append(write_part(store, _partition_dir(key), table.filter(mask)))
    return parts


def _strays(store: Store, committed: list[Part]) -> list[str]:
    """Part files (and temporaries) under `records/parts/` that no manifest lists: what an
    interrupted pass left before its commit (or, for gc, before deleting the parts it
    replaced). Only compaction and gc write there, under the lock."""
    keep = {store.parts_path(PARTS_MANIFEST)}
    for p in committed:
        keep.update(_with_sidecar(store.parts_path(p.path)))
    files = _listing(store, store.parts_path(), recursive=True)
    return [i.path for i in files if i.type == pafs.FileType.File and i.path not in keep]


FOLD_BATCH = 1000  # files read before their tables are combined into one


def _concat(store: Store, tables: list[pa.Table]) -> pa.Table:
    try:
        return pa.concat_tables(tables, promote_options="permissive").combine_chunks()
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise StoreError(f"store {store.root}: records do not combine: {exc}") from None


def _read_folded(store: Store, files: list[tuple[str, str]]) -> pa.Table:
    """The rows of the files, in the declared schema. Combined a batch at a time: small
    tables held at once cost about 80 KB each in overhead (116 MB for 1,500 measured), so
    100k of them would need gigabytes for a few megabytes of rows. Each file is read whole
    (one GET on a bucket, rather than a request per footer and column)."""
    batches = []
    for start in range(0, len(files), FOLD_BATCH):
        tables = []
        for eval_id, path in files[start : start + FOLD_BATCH]:
            with store.fs.open_input_stream(path) as f:
                data = f.read()
            try:
                # ParquetFile: half the overhead of read_table's dataset layer
                tables.append(conform(pq.ParquetFile(pa.BufferReader(data)).read(), job_id=eval_id))
            except RecordsError as exc:
                raise StoreError(f"{path}: cannot fold: {exc}") from None
        batches.append(_concat(store, tables))
    return _concat(store, batches)


def compact(store: Store) -> Compacted:
    """Folds every done per-job records file into new parts (see the module docstring).
    A pass with nothing new to fold writes nothing; committed parts are never rewritten."""
    if not store.writable:
        raise StoreError(f"store {store.root}: opened read-only; compaction writes")
    out = Compacted()
    with store.lock():
        manifest = store.read_manifest(for_update=True)  # what the commit replaces
        good = store.verified_parts(listed=manifest.parts)
        out.dropped = [p.path for p in manifest.parts if p not in good]
        strays = _strays(store, good)
        remove_files(store, strays)
        out.strays = len(strays)
        out.cleaned = store.clean_folded(good)
        done = store.done_evals()  # verifies the per-job files (damaged ones moved aside)
        files = store.per_job_files()
        fold = sorted(set(files) & done)
        if fold:
            table = _read_folded(store, [(i, files[i]) for i in fold])
            out.parts = write_parts(store, table)
            out.rows = table.num_rows
            out.folded = len(fold)
            out.bytes_after = sum(p.bytes + 65 for p in out.parts)  # the sidecar: 64 + \n
        if out.parts or out.dropped:
            store.write_parts(good + out.parts, manifest)  # the commit point
        if fold:
            doomed = [q for i in fold for q in _with_sidecar(files[i])]
            sizes = _sizes(store, store.records_dir())
            out.bytes_before = sum(sizes.get(q, 0) for q in doomed)
            remove_files(store, doomed)
    return out


# -- garbage collection ---------------------------------------------------------------------
@dataclass(frozen=True)
class Referenced:
    """The job ids a set of matrices stands for in one store."""

    datasets: frozenset[str]
    trains: frozenset[str]
    evals: frozenset[str]

    @property
    def jobs(self) -> frozenset[str]:
        return self.datasets | self.trains | self.evals


@dataclass(frozen=True)
class Removal:
    """One thing gc removes (a file or folder, a path of the store's filesystem)."""

    path: str
    bytes: int
    why: str


@dataclass
class Collected:
    removals: list[Removal] = field(default_factory=list)
    rewrites: list[tuple[Part, int, int]] = field(default_factory=list)  # part, rows, evals
    new_parts: list[Part] = field(default_factory=list)
    strays: int = 0  # uncommitted part files of an interrupted pass, deleted

    @property
    def bytes(self) -> int:
        return sum(r.bytes for r in self.removals)


def _tree_size(store: Store, info: pafs.FileInfo) -> int:
    if store.local:  # by lstat: a link counts as itself, never as what it points to
        path = Path(info.path)
        if path.is_symlink() or path.is_file():
            return path.lstat().st_size
        return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file() or p.is_symlink())
    if info.type == pafs.FileType.File:
        return int(info.size or 0)
    files = _listing(store, info.path, recursive=True)
    return sum(int(i.size or 0) for i in files if i.type == pafs.FileType.File)


def _inside(store: Store, path: str) -> str:
    """Refuses any path outside the store root (a bug, never a user's input)."""
    root = PurePosixPath(os.path.abspath(store.base) if store.local else store.base)
    full = PurePosixPath(os.path.abspath(path) if store.local else path)
    if ".." in full.parts or full == root or not full.is_relative_to(root):
        raise StoreError(f"store {store.root}: refusing to delete {path}: not inside the store")
    return str(full)


def _remove(store: Store, path: str) -> None:
    """Deletes a file or a folder. On a bucket a folder's commit objects go first: the
    artefact stops existing at once, and a crash leaves only uncommitted files, which the
    next gc removes."""
    full = _inside(store, path)
    if store.local:
        local = Path(full)
        if local.is_symlink() or local.is_file():
            local.unlink(missing_ok=True)
        elif local.is_dir():
            shutil.rmtree(local)
        return
    info = store.fs.get_file_info(full)
    if info.type == pafs.FileType.File:
        store.delete_files([full])
    elif info.type == pafs.FileType.Directory:
        files = [i for i in _listing(store, full, recursive=True) if i.type == pafs.FileType.File]
        store.delete_files([i.path for i in files if i.base_name == COMMIT_FILE])
        store.fs.delete_dir(full)


def _entries(store: Store, folder: str) -> list[pafs.FileInfo]:
    return _listing(store, store._p(folder))


def plan_collection(store: Store, ref: Referenced, manifest: Manifest | None = None) -> Collected:
    """What gc would remove, and which parts of `manifest` (default: as read now) it would
    rewrite, removing nothing."""
    out = Collected()
    for sub, keep, what in (
        (DATASETS_DIR, ref.datasets, "dataset"),
        (CHECKPOINTS_DIR, ref.trains, "checkpoints of training job"),
    ):
        for i in _entries(store, sub):
            if i.base_name not in keep:
                why = f"{what} {i.base_name}: not referenced"
                out.removals.append(Removal(i.path, _tree_size(store, i), why))
    sizes = _sizes(store, store.records_dir())
    for eval_id, path in sorted(store.per_job_files().items()):
        if eval_id not in ref.evals:
            for q in _with_sidecar(path):
                if q in sizes:
                    out.removals.append(Removal(q, sizes[q], f"records of {eval_id}"))
    for i in _entries(store, LEDGER_DIR):
        job = i.base_name.removesuffix(".json")
        if i.type == pafs.FileType.File and i.base_name.endswith(".json") and job not in ref.jobs:
            out.removals.append(Removal(i.path, int(i.size or 0), f"ledger entry of {job}"))
    for i in _entries(store, DAMAGED_DIR):
        out.removals.append(Removal(i.path, _tree_size(store, i), "set aside as damaged"))
    for part in (manifest or store.read_manifest()).parts:
        gone = [e for e in part.evals if e not in ref.evals]
        if gone:
            path = store.parts_path(part.path)
            rows = part.rows if len(gone) == len(part.evals) else _rows_of(store, path, set(gone))
            out.rewrites.append((part, rows, len(gone)))
    return out


def _rows_of(store: Store, path: str, evals: set[str]) -> int:
    if store.fs.get_file_info(path).type != pafs.FileType.File:
        return 0
    ids = pq.read_table(path, columns=["job_id"], filesystem=store.fs)["job_id"]
    return int(pc.sum(pc.is_in(ids, pa.array(sorted(evals), pa.string()))).as_py() or 0)


def collect(store: Store, referenced: Callable[[], Referenced], *, dry_run: bool) -> Collected:
    """Removes what the matrices do not reference (see `plan_collection`), under the lock;
    parts holding unreferenced rows are rewritten without them and committed by one write
    of the manifest (as a compaction commits) before the old parts are deleted. The
    references are taken under the lock, so a run that finished just before cannot lose
    what it wrote. Stray parts of an interrupted pass go first. `dry_run` only plans."""
    if dry_run:
        return plan_collection(store, referenced())
    with store.lock():
        manifest = store.read_manifest(for_update=True)  # what the commit replaces
        ref = referenced()
        strays = _strays(store, manifest.parts)
        remove_files(store, strays)
        plan = plan_collection(store, ref, manifest)
        plan.strays = len(strays)
        if plan.rewrites:
            rewritten = {p.path for p, _, _ in plan.rewrites}
            kept = [p for p in manifest.parts if p.path not in rewritten]
            for part, _, _ in plan.rewrites:
                if any(e in ref.evals for e in part.evals):
                    table = pq.read_table(store.parts_path(part.path), filesystem=store.fs)
                    keep = pc.is_in(table["job_id"], pa.array(sorted(ref.evals), pa.string()))
                    folder = part.path.rsplit("/", 1)[0]
                    plan.new_parts.append(write_part(store, folder, table.filter(keep)))
            new_paths = {p.path for p in plan.new_parts}
            store.write_parts(kept + plan.new_parts, manifest)  # the commit point
            for part, _, _ in plan.rewrites:
                if part.path not in new_paths:  # the same rows again: the same part
                    remove_files(store, _with_sidecar(store.parts_path(part.path)))
        for r in plan.removals:
            _remove(store, r.path)
    return plan
