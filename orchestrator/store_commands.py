"""The `intact store` commands: `compact` (fold per-job records into partitioned parts) and
`gc` (remove what none of the named matrices references), over `orchestrator.store.compact`.

Bad input (a matrix that does not load, matrices on different stores, a path that is not a
store, a store in use by a run) raises `MatrixError` or `StoreError`: the console script
prints it on stderr and exits 2, having removed nothing. The store's modules (Arrow, DuckDB)
are imported by the commands, not with this module (`intact --help` builds it)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

from intact.contract import RECORDS_DIR

if TYPE_CHECKING:
    from orchestrator.store import Store
    from orchestrator.store.compact import Collected, Referenced


def _mb(n: int) -> str:
    return f"{n / 1e6:,.2f} MB"


def _records_bytes(store: Store) -> tuple[int, int]:
    """(files, bytes) under `records/`: what a query or a listing walks."""
    import pyarrow.fs as pafs

    sel = pafs.FileSelector(store.records_dir(), recursive=True, allow_not_found=True)
    files = [i for i in store.fs.get_file_info(sel) if i.type == pafs.FileType.File]
    return len(files), sum(int(i.size or 0) for i in files)


def _is_matrix(path: Path) -> bool:
    return path.suffix.lower() in (".yaml", ".yml")


def _maintainable(root: str) -> str:
    """A store root compaction and gc can work on: a local directory (made absolute), or
    an `s3://` bucket, whose parts manifest is replaced by a conditional write. Any other
    object store is refused by name, before anything is opened: it has no such write here,
    so a second writer's manifest could be overwritten."""
    from orchestrator.store import StoreError
    from orchestrator.store.objstore import display, is_s3, local_path

    path = local_path(root)
    if path is not None:
        return str(path)
    if is_s3(root):
        return root
    raise StoreError(
        f"store {display(root)}: compaction and gc work on a local store or an s3:// bucket "
        "only (they commit by a conditional write); this store is read and resumed as it is"
    )


def _name(store: Store) -> str:
    """The store as messages print it: a bucket's URI without its query (credentials)."""
    from orchestrator.store.objstore import display

    return store.root if store.local else display(store.root)


def _with_records(root: str) -> Store:
    """The store at `root`, refused (nothing created) unless it holds `records/`."""
    import pyarrow.fs as pafs

    from orchestrator.store import Store, StoreError
    from orchestrator.store.objstore import is_s3

    local = None if is_s3(root) else Path(root)
    if local is not None and not (local / RECORDS_DIR).is_dir():
        what = "does not exist" if not local.exists() else f"holds no {RECORDS_DIR}/ folder"
        raise StoreError(f"store {root}: {what}; give a store directory or a matrix YAML")
    st = Store(root)  # a bucket: checks that it answers and exists
    records = st.fs.get_file_info(st.records_dir())
    if records.type != pafs.FileType.Directory:
        raise StoreError(f"store {_name(st)}: holds no {RECORDS_DIR}/ yet; nothing to maintain")
    return st


def open_store(target: str) -> Store:
    """A store to maintain: a matrix's (its `store:`), or a store directory that exists, or
    an `s3://` bucket store. `target` is a string as typed: a `Path` would fold an `s3://`
    URI's `//`."""
    if _is_matrix(Path(target)):
        from orchestrator.matrix.load import load_matrix

        return _with_records(_maintainable(load_matrix(Path(target)).spec.store_path))
    return _with_records(_maintainable(target))


def referenced(matrices: list[Path], store: str | None) -> tuple[Store, Referenced]:
    """The store the matrices share and the ids they reference: every one must load and
    name the same store."""
    from orchestrator.commands import open_matrix
    from orchestrator.executors.base import matrix_eval_ids
    from orchestrator.store import StoreError
    from orchestrator.store.compact import Referenced

    if store is not None:
        _maintainable(store)
    opened = [open_matrix(m, store) for m in matrices]
    roots = {_maintainable(o.store.root) for o in opened}
    if len(roots) > 1:
        named = ", ".join(f"{m} -> {_name(o.store)}" for m, o in zip(matrices, opened, strict=True))
        raise StoreError(f"the matrices use different stores ({named}); gc one store at a time")
    st = _with_records(roots.pop())
    ref = Referenced(
        frozenset(j.id for o in opened for j in o.graph.datasets),
        frozenset(j.id for o in opened for j in o.graph.trains),
        frozenset(e for o in opened for e in matrix_eval_ids(o.graph, o.store, o.code)),
    )
    return st, ref


def _print_collection(console: Console, store: Store, got: Collected, dry_run: bool) -> None:
    base = store.base.rstrip("/") + "/"
    verb = "would remove" if dry_run else "removed"
    if got.strays:
        console.print(f"removed {got.strays} uncommitted part files of an interrupted pass")
    for r in got.removals:
        line = f"{verb} {r.path.removeprefix(base)} ({_mb(r.bytes)}): {r.why}"
        console.print(line, highlight=False)
    for part, rows, evals in got.rewrites:
        action = "would rewrite" if dry_run else "rewrote"
        if rows == part.rows:
            action = "would drop" if dry_run else "dropped"
        console.print(
            f"{action} records/parts/{part.path}: {rows} of {part.rows} rows, {evals} "
            "evaluations not referenced",
            highlight=False,
        )
    dropped_rows = sum(rows for _, rows, _ in got.rewrites)
    console.print(
        f"{'dry run: ' if dry_run else ''}{verb} {len(got.removals)} files or folders "
        f"({_mb(got.bytes)}) and {dropped_rows} rows from {len(got.rewrites)} parts "
        f"in store {_name(store)}",
        highlight=False,
    )


def build(console: Console) -> typer.Typer:
    app = typer.Typer(no_args_is_help=True, help="Keep a store fast and small: compact, gc.")

    @app.command("compact")
    def compact_cmd(
        target: Annotated[
            str,
            typer.Argument(
                metavar="STORE_OR_MATRIX", help="A store directory or s3:// URI, or a matrix YAML."
            ),
        ],
    ) -> None:
        """Fold the per-job records files into partitioned parts under records/parts/
        (task=<t>/objective=<o>/part-<sha>.parquet), committed by one write of the
        manifest (a rename on a local disk, a conditional PUT on an s3:// bucket); then
        delete the folded files. Idempotent: a second pass with nothing new writes
        nothing. Refused while a run holds the store."""
        from orchestrator.store.compact import compact

        st = open_store(target)
        before = _records_bytes(st)
        got = compact(st)
        after = _records_bytes(st)
        console.print(
            f"store {_name(st)}: folded {got.folded} records files ({_mb(got.bytes_before)}) "
            f"into {len(got.parts)} parts ({_mb(got.bytes_after)}), {got.rows} rows",
            highlight=False,
        )
        for p in got.parts:
            console.print(
                f"  wrote records/parts/{p.path}: {p.rows} rows of {len(p.evals)} evaluations",
                highlight=False,
            )
        if got.cleaned or got.strays or got.dropped:
            console.print(
                f"cleaned {got.cleaned} files an interrupted pass had folded, {got.strays} "
                f"uncommitted part files; {len(got.dropped)} parts gone from the manifest "
                "(damaged: their evaluations run again)",
                highlight=False,
            )
        console.print(
            f"records/: {before[0]} files, {_mb(before[1])} -> {after[0]} files, {_mb(after[1])}",
            highlight=False,
        )

    @app.command("gc")
    def gc_cmd(
        matrices: Annotated[
            list[Path], typer.Argument(metavar="MATRIX...", help="Every matrix to keep.")
        ],
        store: Annotated[
            str | None,
            typer.Option(help="Store directory or s3:// URI (default: the matrices')."),
        ] = None,
        dry_run: Annotated[
            bool, typer.Option("--dry-run", help="List what would go, with sizes; remove nothing.")
        ] = False,
    ) -> None:
        """Remove from the store what none of the named matrices references under this code
        version: datasets, checkpoints, records (per-job files, and rows of parts, which are
        rewritten), ledger entries, and damaged/ leftovers. Records of an older code version
        count as unreferenced: run with --dry-run first."""
        from orchestrator.store.compact import collect

        st, _ = referenced(list(matrices), store)  # refuses before anything is locked
        got = collect(st, lambda: referenced(list(matrices), store)[1], dry_run=dry_run)
        _print_collection(console, st, got, dry_run)

    return app
