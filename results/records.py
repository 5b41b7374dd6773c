"""Per-episode records behind a query engine: `read` puts a store, a Parquet or CSV file, a
DataFrame or an Arrow table behind one DuckDB view, and `Records` narrows and asks it.

Every question is one SQL statement that DuckDB runs over the columns it needs, so a store of
tens of millions of episodes is read in parallel, column by column, never row by row in
Python. A `Records` is immutable: `filter` returns a new one, so a narrowed query can be
shared and reused (the report asks one query many questions).

This is the room's lowest layer: the tables, paired tests and correlations are built on it,
and `results.query.Results` adds them to it as methods.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Self

import duckdb
import pyarrow as pa

from intact.contract import RECORDS_DIR
from results.columns import DESIGN, EVAL, SEED
from results.errors import ResultsError

VIEW = "records"
# A compacted store keeps its parts under records/parts/, listed by manifest.json (written by
# `intact store compact`; the names are `orchestrator.store.records.PARTS_DIR` / `PARTS_MANIFEST`,
# which this room may not import: tests/test_store_compact.py checks that they agree).
PARTS_DIR = "parts"
PARTS_MANIFEST = "manifest.json"
_NUMERIC = ("TINYINT", "SMALLINT", "INTEGER", "BIGINT", "HUGEINT", "UTINYINT", "USMALLINT")
_NUMERIC += ("UINTEGER", "UBIGINT", "FLOAT", "DOUBLE", "REAL")


def quote(name: str) -> str:
    """An SQL identifier, quoted: column names come from files and users, never trusted."""
    return '"' + name.replace('"', '""') + '"'


def literal(text: str) -> str:
    """An SQL string literal (file paths inside a view definition cannot be bound)."""
    return "'" + text.replace("'", "''") + "'"


def one_line(exc: BaseException) -> str:
    """DuckDB's messages run over several lines (a caret, a hint); the first says it."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0] if lines else type(exc).__name__


def text_of(value: Any) -> str:
    """How a value reads in a label, a listing or a message. A parameter struct (a dict:
    `planner_params`, `objective_config`) reads as the JSON its older files held, with the
    parameters its planner does not take (null in the union struct) left out."""
    if isinstance(value, Mapping):
        return json.dumps({k: v for k, v in value.items() if v is not None}, sort_keys=True)
    return str(value)


def distinct_texts(values: pa.Array | pa.ChunkedArray) -> list[str]:
    """The distinct values of a column as `text_of` shows them, sorted (pyarrow's own
    `unique` has no kernel for structs)."""
    return sorted({text_of(v) for v in values.to_pylist()})


def to_arrow(con: duckdb.DuckDBPyConnection, sql: str, params: Sequence[Any] = ()) -> pa.Table:
    """The result of one statement as an Arrow table, on DuckDB 1.x and 2.x alike."""
    rel = con.sql(sql, params=list(params)) if params else con.sql(sql)
    fetch = getattr(rel, "to_arrow_table", None) or rel.arrow
    return fetch()


def read(source: Any, *, name: str | None = None, jobs: Collection[str] | None = None) -> Records:
    """Records from anything with the record columns (`intact.contract.RECORD_FIELDS`):

    - a store directory (its per-job `records/*.parquet` and the parts its compaction
      manifest lists, each evaluation once), or any directory of Parquet files, hive
      partitions (`task=pusht/part.parquet`) included;
    - one `.parquet` or `.csv` file, or a list of Parquet files;
    - a pyarrow Table, a pandas DataFrame, or a list of record dicts.

    `jobs` keeps only the rows of those evaluation ids (`job_id`): a matrix's rows inside
    compacted parts that other matrices share. Files written before the declared records
    schema (`planner_params`, `objective_config` as JSON strings) read beside current ones
    (structs): DuckDB's `union_by_name` casts the strings to the structs.

    Files are read lazily by each query; a file that cannot be read fails here, by name."""
    con = duckdb.connect()
    # Every answer that has an order says so (ORDER BY); not keeping file order lets DuckDB
    # aggregate without a final reordering pass.
    con.execute("SET preserve_insertion_order = false")
    if jobs is not None:
        con.register("_jobs", pa.table({"job_id": pa.array(sorted(jobs), pa.string())}))
    try:
        described = _attach(con, source, jobs is not None)
    except duckdb.Error as exc:
        raise ResultsError(f"{source}: cannot read the records: {one_line(exc)}") from None
    label = name or described
    try:
        desc = con.execute(f"DESCRIBE SELECT * FROM {VIEW}").fetchall()
    except duckdb.Error as exc:
        raise ResultsError(f"{label}: cannot read the records: {one_line(exc)}") from None
    types = {str(row[0]): str(row[1]) for row in desc}
    return Records(con, label, types)


def _attach(con: duckdb.DuckDBPyConnection, source: Any, only_jobs: bool = False) -> str:
    """Defines the view over `source` (only the rows of the registered `_jobs` when
    `only_jobs`); returns how messages name it."""
    if isinstance(source, pa.Table):
        con.register("_records_arrow", source)
        con.execute(f"CREATE VIEW {VIEW} AS SELECT * FROM _records_arrow")
        return "arrow table"
    if type(source).__module__.split(".")[0] == "pandas":
        con.register("_records_arrow", pa.Table.from_pandas(source, preserve_index=False))
        con.execute(f"CREATE VIEW {VIEW} AS SELECT * FROM _records_arrow")
        return "DataFrame"
    if isinstance(source, str | os.PathLike):
        return _attach_path(con, Path(source))
    if isinstance(source, Sequence) and source:
        if all(isinstance(s, str | os.PathLike) for s in source):
            files = [Path(s) for s in source]
            for f in files:
                if not f.is_file():
                    raise ResultsError(f"{f}: no such file")
            _parquet_view(con, [str(f) for f in files], hive=False, only_jobs=only_jobs)
            return f"{len(files)} Parquet files"
        if all(isinstance(s, Mapping) for s in source):
            return _attach(con, pa.Table.from_pylist([dict(s) for s in source]))
    if isinstance(source, Sequence):
        raise ResultsError("no records: the list given is empty")
    raise ResultsError(
        f"cannot load records from a {type(source).__name__}; give a store or Parquet "
        "directory, a .parquet or .csv file, a list of Parquet files, a pyarrow Table, a "
        "pandas DataFrame or a list of record dicts"
    )


def _attach_path(con: duckdb.DuckDBPyConnection, path: Path) -> str:
    if not path.exists():
        raise ResultsError(f"{path}: no such file or directory")
    if path.is_dir():
        store_records = path / RECORDS_DIR
        if store_records.is_dir():  # a store: per-job files and compacted parts
            files = store_files(store_records)
            if not files:
                raise ResultsError(f"{path}: the store holds no record files yet")
            _parquet_view(con, files, hive=False)
            return str(path)
        if not any(path.rglob("*.parquet")):
            raise ResultsError(f"{path}: no Parquet files in this directory")
        hive = any(p.is_dir() and "=" in p.name for p in path.iterdir())
        _parquet_view(con, [str(path / "**" / "*.parquet")], hive=hive)
        return str(path)
    suffixes = "".join(path.suffixes[-2:]).lower()
    if path.suffix.lower() in (".parquet", ".pq"):
        _parquet_view(con, [str(path)], hive=False)
    elif suffixes.endswith((".csv", ".csv.gz")):
        csv = f"read_csv_auto({literal(str(path))}, header = true)"
        con.execute(f"CREATE VIEW {VIEW} AS SELECT * FROM {csv}")
    else:
        raise ResultsError(f"{path}: unknown file type; allowed: .parquet, .pq, .csv, .csv.gz")
    return str(path)


def store_files(records: Path) -> list[str]:
    """A store's record files, each evaluation in exactly one: the parts the compaction
    manifest lists (those still there: a damaged one is moved aside), and the per-job files
    of the evaluations no listed part holds (a compaction stopped before its deletions
    leaves files its parts already hold). Hashes are the orchestrator's to check."""
    manifest = records / PARTS_DIR / PARTS_MANIFEST
    held: set[str] = set()
    files: list[str] = []
    try:
        doc = json.loads(manifest.read_text(encoding="utf-8"))
        parts = [(str(p["path"]), [str(e) for e in p["evals"]]) for p in doc["parts"]]
    except FileNotFoundError:
        parts = []
    except (ValueError, KeyError, TypeError) as exc:
        raise ResultsError(f"{manifest}: not a parts manifest ({type(exc).__name__})") from None
    for rel, evals in parts:
        path = records / PARTS_DIR / rel
        if path.is_file():
            files.append(str(path))
            held.update(evals)
    for p in sorted(records.glob("*.parquet")):
        if not p.name.startswith(".") and p.name[: -len(".parquet")] not in held:
            files.append(str(p))
    return files


def _parquet_view(
    con: duckdb.DuckDBPyConnection, files: list[str], *, hive: bool, only_jobs: bool = False
) -> None:
    listing = "[" + ", ".join(literal(f) for f in files) + "]"
    where = f" WHERE {quote('job_id')} IN (SELECT job_id FROM _jobs)" if only_jobs else ""
    con.execute(
        f"CREATE VIEW {VIEW} AS SELECT * FROM read_parquet({listing}, union_by_name = true, "
        f"hive_partitioning = {'true' if hive else 'false'}){where}"
    )


@dataclass(frozen=True)
class Records:
    """A set of episode records and the filters narrowing it (conditions are ANDed)."""

    con: duckdb.DuckDBPyConnection = field(repr=False)
    source: str
    types: dict[str, str] = field(repr=False)
    conditions: tuple[tuple[str, tuple[Any, ...]], ...] = ()

    # -- what is there ------------------------------------------------------------------------
    @property
    def columns(self) -> list[str]:
        return list(self.types)

    def require(self, *columns: str, why: str = "") -> None:
        """Fails with the file and the columns it does have when one is missing."""
        missing = [c for c in columns if c not in self.types]
        if missing:
            role = f" (needed for {why})" if why else ""
            raise ResultsError(
                f"{self.source}: no column {', '.join(map(repr, missing))}{role}; "
                f"columns: {', '.join(self.columns)}"
            )

    @property
    def filters(self) -> dict[str, tuple[Any, ...]]:
        return dict(self.conditions)

    def where(self) -> tuple[str, list[Any]]:
        """The WHERE clause of this query and its bound parameters."""
        parts: list[str] = []
        params: list[Any] = []
        for col, values in self.conditions:
            named = [v for v in values if v is not None]
            terms = [f"{quote(col)} IS NULL"] if len(named) < len(values) else []
            if named:
                terms.append(f"{quote(col)} IN ({', '.join('?' * len(named))})")
                params.extend(named)
            parts.append("(" + " OR ".join(terms) + ")")
        return (" WHERE " + " AND ".join(parts)) if parts else "", params

    def sql(self, select: str, tail: str = "") -> tuple[str, list[Any]]:
        """`SELECT <select> FROM records WHERE <filters> <tail>` and its parameters."""
        where, params = self.where()
        return f"SELECT {select} FROM {VIEW}{where} {tail}", params

    def fetch(self, select: str, tail: str = "") -> list[tuple[Any, ...]]:
        sql, params = self.sql(select, tail)
        return self.con.execute(sql, params).fetchall()

    def arrow(self, select: str, tail: str = "") -> pa.Table:
        sql, params = self.sql(select, tail)
        return to_arrow(self.con, sql, params)

    def check(self) -> list[str]:
        """What makes these records unusable, every problem at once (empty list: none):
        no rows, a success that is missing or not 0/1, the same episode recorded twice, a
        file that cannot be read. The commands refuse such records instead of printing a
        table of 171% or silently dropping rows; library users may call it too."""
        try:
            counts = "count(*)"
            if "success" in self.types:  # counted in the same scan as the rows
                s = quote("success")
                num = f"TRY_CAST({s} AS DOUBLE)"
                bad = f"{s} IS NOT NULL AND ({num} IS NULL OR {num} NOT IN (0, 1))"
                counts += (
                    f", count(*) FILTER (WHERE {s} IS NULL), count(*) FILTER (WHERE {bad}), "
                    f"any_value({s}) FILTER (WHERE {bad})"
                )
            n, *success = self.fetch(counts)[0]
            if n == 0:
                return [f"{self.source}: no records (0 rows)"]
            problems = []
            if success:
                blank, bad, example = success
                if blank:
                    problems.append(f"{self.source}: {blank} of {n} rows have no success value")
                if bad:
                    problems.append(
                        f"{self.source}: {bad} of {n} rows have a success that is not 0/1 or "
                        f"true/false (e.g. {example!r})"
                    )
            key = [c for c in (*DESIGN, SEED, EVAL, "episode") if c in self.types]
            if "episode" in key:
                cols = ", ".join(quote(c) for c in key)
                rows_sql, params = self.sql("*")
                dup, rows = self.con.execute(
                    f"SELECT count(*), coalesce(sum(c), 0) FROM (SELECT count(*) AS c FROM "
                    f"({rows_sql}) GROUP BY {cols} HAVING count(*) > 1)",
                    params,
                ).fetchall()[0]
                if dup:
                    problems.append(
                        f"{self.source}: {dup} episodes are recorded more than once ({rows} rows; "
                        f"an episode is {', '.join(key)})"
                    )
            return problems
        except duckdb.Error as exc:
            return [f"{self.source}: cannot read the records: {one_line(exc)}"]

    # -- narrowing ----------------------------------------------------------------------------
    def filter(self, conditions: Mapping[str, Any] | None = None, **more: Any) -> Self:
        """Keep the rows whose column equals the value (or one of a list of values); None
        matches a missing value. Values are coerced to the column's type, so `epoch="3"`
        from a command line matches the integer 3."""
        merged = {**(conditions or {}), **more}
        self.require(*merged, why="a filter")
        added = []
        for col, value in merged.items():
            values = value if isinstance(value, list | tuple | set | frozenset) else [value]
            added.append((col, tuple(self._coerce(col, v) for v in values)))
        return replace(self, conditions=self.conditions + tuple(added))

    def _coerce(self, col: str, value: Any) -> Any:
        kind = self.types[col].upper()
        if value is None or not isinstance(value, str):
            return value
        try:
            if kind == "BOOLEAN":
                if value.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(value)
                return value.lower() in ("true", "1")
            if kind in ("FLOAT", "DOUBLE", "REAL") or kind.startswith("DECIMAL"):
                return float(value)
            if kind in _NUMERIC:
                return int(value)
        except ValueError:
            raise ResultsError(
                f"{self.source}: column {col!r} holds {kind}; {value!r} is not one"
            ) from None
        return value

    # -- reading ------------------------------------------------------------------------------
    def count(self) -> int:
        return int(self.fetch("count(*)")[0][0])

    def values(self, column: str) -> list[Any]:
        """The distinct values of one column, sorted (missing values last)."""
        self.require(column)
        q = quote(column)
        return [r[0] for r in self.fetch(f"DISTINCT {q}", f"ORDER BY {q} NULLS LAST")]

    def select(self, *columns: str) -> pa.Table:
        """The filtered rows with only these columns (all when none is named), as Arrow."""
        self.require(*columns)
        return self.arrow(", ".join(quote(c) for c in columns) if columns else "*")

    def to_arrow(self) -> pa.Table:
        return self.select()

    def to_pandas(self) -> Any:
        return self.select().to_pandas()

    def partitions(self, *columns: str) -> list[tuple[dict[str, Any], Self]]:
        """One narrowed query per distinct combination of the columns that exist (the CLI
        prints one table per protocol this way instead of pooling them)."""
        present = [c for c in columns if c in self.types]
        if not present:
            return [({}, self)]
        cols = ", ".join(quote(c) for c in present)
        combos = self.fetch(f"DISTINCT {cols}", f"ORDER BY {cols} NULLS LAST")
        return [
            (
                dict(zip(present, combo, strict=True)),
                self.filter(dict(zip(present, combo, strict=True))),
            )
            for combo in combos
        ]
