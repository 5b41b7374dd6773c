"""Keeping a store fast and small: `compact` folds per-job records files into partitioned
parts, `collect` (the `intact store gc` command) removes what no named matrix references.

A store of 100k evaluations holds 200k small files under `records/`: every query opens
every footer, and `done_evals` lists them all. Compaction folds them into one Parquet part
per (task, objective) and compaction pass, under `records/parts/task=<t>/objective=<o>/`,
with the same discipline as a single records file: parts are written under temporary names,
hashed and renamed (a part no manifest lists does not exist for any reader), then ONE atomic
rename of `records/parts/manifest.json` commits them, and only then are the folded files
deleted. A crash before the rename leaves the store as it was (plus stray parts the next
pass removes); a crash after it leaves per-job files whose ids the manifest already holds,
which every reader counts once and the next pass (or `intact run`) deletes.

Both hold the store's lock, so neither runs beside an `intact run` on the same store.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from intact.contract import CHECKPOINTS_DIR, DATASETS_DIR, LEDGER_DIR, SHA256_SUFFIX
from intact.data.manifest import write_text_atomic
from orchestrator.store import DAMAGED_DIR, Part, Store, StoreError
from orchestrator.store.records import PARTS_MANIFEST, RecordsError, conform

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


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _with_sidecar(path: Path) -> list[Path]:
    return [path, path.with_name(path.name + SHA256_SUFFIX)]


def remove_files(paths: Iterable[Path]) -> None:
    """Deletes files that a committed manifest made redundant (missing ones are fine)."""
    for p in paths:
        p.unlink(missing_ok=True)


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
    directory = store.parts_dir() / folder
    directory.mkdir(parents=True, exist_ok=True)
    final = directory / f"part-{digest[:20]}.parquet"
    tmp = directory / f".{final.name}.{uuid.uuid4().hex}.tmp"
    try:
        tmp.write_bytes(data)
        write_text_atomic(final.with_name(final.name + SHA256_SUFFIX), digest + "\n")
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)
    evals = tuple(sorted(set(table["job_id"].to_pylist())))
    return Part(f"{folder}/{final.name}", digest, table.num_rows, len(data), evals)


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


def _strays(store: Store, committed: list[Part]) -> list[Path]:
    """Part files (and temporaries) under `records/parts/` that no manifest lists: what an
    interrupted pass left before its commit. Only compaction writes there, under the lock."""
    root = store.parts_dir()
    if not root.is_dir():
        return []
    keep = {root / PARTS_MANIFEST}
    for p in committed:
        keep.update(_with_sidecar(root / p.path))
    return sorted(p for p in root.rglob("*") if p.is_file() and p not in keep)


FOLD_BATCH = 1000  # files read before their tables are combined into one


def _concat(store: Store, tables: list[pa.Table]) -> pa.Table:
    try:
        return pa.concat_tables(tables, promote_options="permissive").combine_chunks()
    except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise StoreError(f"store {store.root}: records do not combine: {exc}") from None


def _read_folded(store: Store, files: list[tuple[str, Path]]) -> pa.Table:
    """The rows of the files, in the declared schema. Combined a batch at a time: small
    tables held at once cost about 80 KB each in overhead (116 MB for 1,500 measured), so
    100k of them would need gigabytes for a few megabytes of rows."""
    batches = []
    for start in range(0, len(files), FOLD_BATCH):
        tables = []
        for eval_id, path in files[start : start + FOLD_BATCH]:
            try:
                # ParquetFile: half the overhead of read_table's dataset layer
                tables.append(conform(pq.ParquetFile(path).read(), job_id=eval_id))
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
        listed = store.parts()
        good = store.verified_parts()
        out.dropped = [p.path for p in listed if p not in good]
        strays = _strays(store, good)
        remove_files(strays)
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
            store.write_parts(good + out.parts)  # the commit point
        if fold:
            doomed = [q for i in fold for q in _with_sidecar(files[i])]
            out.bytes_before = sum(_size(q) for q in doomed)
            remove_files(doomed)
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
    """One thing gc removes (a file or folder) or a part it rewrites without some rows."""

    path: Path
    bytes: int
    why: str


@dataclass
class Collected:
    removals: list[Removal] = field(default_factory=list)
    rewrites: list[tuple[Part, int, int]] = field(default_factory=list)  # part, rows, evals
    new_parts: list[Part] = field(default_factory=list)

    @property
    def bytes(self) -> int:
        return sum(r.bytes for r in self.removals)


def _tree_size(path: Path) -> int:
    if path.is_symlink() or path.is_file():
        return path.lstat().st_size
    return sum(p.lstat().st_size for p in path.rglob("*") if p.is_file() or p.is_symlink())


def _inside(store: Store, path: Path) -> Path:
    """Refuses any path outside the store root (a bug, never a user's input)."""
    root = Path(store.base).absolute()
    full = Path(os.path.abspath(path))
    if full == root or not full.is_relative_to(root):
        raise StoreError(f"store {store.root}: refusing to delete {path}: not inside the store")
    return full


def _remove(store: Store, path: Path) -> None:
    full = _inside(store, path)
    if full.is_symlink() or full.is_file():
        full.unlink(missing_ok=True)
    elif full.is_dir():
        shutil.rmtree(full)


def _entries(folder: Path) -> list[Path]:
    return sorted(folder.iterdir()) if folder.is_dir() else []


def plan_collection(store: Store, ref: Referenced) -> Collected:
    """What gc would remove, and which parts it would rewrite, removing nothing."""
    out = Collected()
    base = Path(store.base)
    for sub, keep, what in (
        (DATASETS_DIR, ref.datasets, "dataset"),
        (CHECKPOINTS_DIR, ref.trains, "checkpoints of training job"),
    ):
        for p in _entries(base / sub):
            if p.name not in keep:
                out.removals.append(Removal(p, _tree_size(p), f"{what} {p.name}: not referenced"))
    for eval_id, path in sorted(store.per_job_files().items()):
        if eval_id not in ref.evals:
            for q in _with_sidecar(path):
                if q.exists():
                    out.removals.append(Removal(q, _size(q), f"records of {eval_id}"))
    for p in _entries(base / LEDGER_DIR):
        job = p.name.removesuffix(".json")
        if p.is_file() and p.name.endswith(".json") and job not in ref.jobs:
            out.removals.append(Removal(p, _size(p), f"ledger entry of {job}"))
    for p in _entries(base / DAMAGED_DIR):
        out.removals.append(Removal(p, _tree_size(p), "set aside as damaged"))
    for part in store.parts():
        gone = [e for e in part.evals if e not in ref.evals]
        if gone:
            path = store.parts_dir() / part.path
            rows = part.rows if len(gone) == len(part.evals) else _rows_of(path, set(gone))
            out.rewrites.append((part, rows, len(gone)))
    return out


def _rows_of(path: Path, evals: set[str]) -> int:
    try:
        ids = pq.read_table(path, columns=["job_id"])["job_id"]
    except FileNotFoundError:
        return 0
    return int(pc.sum(pc.is_in(ids, pa.array(sorted(evals), pa.string()))).as_py() or 0)


def collect(store: Store, referenced: Callable[[], Referenced], *, dry_run: bool) -> Collected:
    """Removes what the matrices do not reference (see `plan_collection`), under the lock;
    parts holding unreferenced rows are rewritten without them and committed by one manifest
    rename before the old parts are deleted. The references are taken under the lock, so a
    run that finished just before cannot lose what it wrote. `dry_run` only plans."""
    if dry_run:
        return plan_collection(store, referenced())
    with store.lock():
        ref = referenced()
        plan = plan_collection(store, ref)
        if plan.rewrites:
            rewritten = {p.path for p, _, _ in plan.rewrites}
            kept = [p for p in store.parts() if p.path not in rewritten]
            for part, _, _ in plan.rewrites:
                path = store.parts_dir() / part.path
                if len(part.evals) > sum(e not in ref.evals for e in part.evals):
                    table = pq.read_table(path)
                    keep = pc.is_in(table["job_id"], pa.array(sorted(ref.evals), pa.string()))
                    folder = part.path.rsplit("/", 1)[0]
                    plan.new_parts.append(write_part(store, folder, table.filter(keep)))
            new_paths = {p.path for p in plan.new_parts}
            store.write_parts(kept + plan.new_parts)  # the commit point
            for part, _, _ in plan.rewrites:
                if part.path not in new_paths:  # the same rows again: the same part
                    remove_files(_with_sidecar(store.parts_dir() / part.path))
        for r in plan.removals:
            _remove(store, r.path)
    return plan
