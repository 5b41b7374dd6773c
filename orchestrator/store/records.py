"""The declared Arrow schema of evaluation records, and the conversion every write goes through.

Before this schema each records file had the types pyarrow inferred from its rows, and the
parameters of a planner and the config of an objective were JSON strings: a query could
group by them but not look inside, and two files could disagree on a column's type. Now
every file the store writes has the same columns with the same types, in this order:

- identity: `job_id` (the evaluation id), `matrix` and `matrix_hash` (the matrix that ran it
  and a hash of its loaded spec) and `code_version`;
- the design, provenance and per-episode columns of `intact.contract.RECORD_FIELDS` and the
  others the evaluator emits, each with its Arrow type;
- `objective_config` as a struct of the objective's fields (`intact.cells.Objective`)
  and `planner_params` as a struct over the union of every registered planner's parameter
  names (`intact.planners.PLANNERS`): the same struct type in every file, so DuckDB's
  `union_by_name` reads a store as one table; a parameter a planner does not take is null;
- `job_meta`: the JSON the file's metadata carries about the job (its training job, config
  and inputs), so it survives when compaction folds many files into one.

The file's metadata says `intact.schema: records/2`. A column the evaluator adds later that
is not declared here is kept, appended after the declared ones with the type pyarrow infers
(never dropped); a parameter key that the structs do not know is refused, since it could not
be stored without changing the struct type of every other file. The science keeps emitting
JSON strings; the conversion happens here, at write time, and when compaction upgrades a
file written before this schema (`conform`).
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import json
import types
import typing
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import pyarrow as pa

if TYPE_CHECKING:
    from orchestrator.matrix.spec import LoadedMatrix

SCHEMA_VERSION = "records/2"
SCHEMA_KEY = "intact.schema"  # file metadata: which schema the file was written in
JOB_KEY = "intact.job"  # file metadata: the job that wrote it (also the `job_meta` column)
IDENTITY = ("job_id", "matrix", "matrix_hash", "code_version")
STRUCTS = ("objective_config", "planner_params")
# Where compaction keeps its parts, under `records/`; results/query.py reads the same names
# (the analysis room may not import this one: tests/test_store_compact.py checks they agree).
PARTS_DIR = "parts"
PARTS_MANIFEST = "manifest.json"

# The scalar columns after the identity ones, in file order (structs are filled in below).
_COLUMNS: tuple[tuple[str, pa.DataType | None], ...] = (
    ("task", pa.string()),
    ("objective", pa.string()),
    ("objective_config", None),
    ("train_seed", pa.int64()),
    ("epoch", pa.int64()),
    ("planner", pa.string()),
    ("planner_class", pa.string()),
    ("planner_params", None),
    ("protocol", pa.string()),
    ("evaluator_version", pa.string()),
    ("pair_source", pa.string()),
    ("history", pa.int64()),
    ("hold", pa.int64()),
    ("eval_seed", pa.int64()),
    ("budget", pa.int64()),
    ("checkpoint_sha256", pa.string()),
    ("dataset_sha256", pa.string()),
    ("manifest_sha256", pa.string()),
    ("preset", pa.string()),
    ("architecture", pa.string()),
    ("train_split", pa.string()),
    ("device", pa.string()),
    ("torch_version", pa.string()),
    ("numerics_class", pa.string()),
    ("numerics", pa.string()),
    ("train_code_version", pa.string()),
    ("episode", pa.int64()),
    ("start_id", pa.int64()),
    ("goal_id", pa.int64()),
    ("success", pa.bool_()),
    ("steps", pa.int64()),
    ("final_distance", pa.float64()),
    ("planning_ms", pa.float64()),
    ("planner_calls", pa.int64()),
    ("candidates", pa.int64()),
    ("cost_calls", pa.int64()),
    ("sampled", pa.int64()),
    ("job_meta", pa.string()),
)


class RecordsError(ValueError):
    """Records that do not fit the declared schema (a value of the wrong type, a parameter
    the structs do not know): the write is refused, naming the column and the value."""


def arrow_type(hint: Any, where: str) -> pa.DataType:
    """The Arrow type of a constructor annotation: int, float, str, bool, a Literal of them,
    or a union of those (with None: nullable anyway); int with float is float."""
    origin = typing.get_origin(hint)
    if origin is Literal:
        return merge_types([arrow_type(type(v), where) for v in typing.get_args(hint)], where)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return merge_types([arrow_type(a, where) for a in args], where)
    scalar = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
    if hint in scalar:
        return scalar[hint]
    raise TypeError(f"{where}: no Arrow type for the annotation {hint!r}; declare it here")


def merge_types(kinds: Sequence[pa.DataType], where: str) -> pa.DataType:
    """One type for several: equal ones stay, int64 with float64 is float64."""
    unique = set(kinds)
    if len(unique) == 1:
        return kinds[0]
    if unique == {pa.int64(), pa.float64()}:
        return pa.float64()
    raise TypeError(f"{where}: conflicting types {sorted(map(str, unique))}")


def _init_types(cls: type, where: str) -> dict[str, pa.DataType]:
    """A class's constructor parameters (all but self) and their Arrow types."""
    hints = typing.get_type_hints(cls.__init__)
    names = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
    return {n: arrow_type(hints[n], f"{where}.{n}") for n in names}


@functools.cache
def planner_struct() -> pa.StructType:
    """The union of every registered planner's parameters, by name, sorted."""
    from intact.builtin_kinds import EVALUATE

    found: dict[str, list[pa.DataType]] = {}
    for name, cls in EVALUATE.planner_classes().items():
        for key, kind in _init_types(cls, f"planner {name}").items():
            found.setdefault(key, []).append(kind)
    return pa.struct(
        [(k, merge_types(v, f"planner parameter {k}")) for k, v in sorted(found.items())]
    )


@functools.cache
def objective_struct() -> pa.StructType:
    """The objective's fields (the dataclass `intact.cells.Objective`), sorted."""
    import dataclasses

    from intact.builtin_kinds import TRAIN

    objective = TRAIN.objective_class()
    hints = typing.get_type_hints(objective)
    fields = sorted(f.name for f in dataclasses.fields(objective))
    return pa.struct([(f, arrow_type(hints[f], f"objective.{f}")) for f in fields])


@functools.cache
def records_schema() -> pa.Schema:
    """The declared columns, identity first (built on first use: the planner registry
    imports torch, which `intact plan` and `intact results` never need)."""
    structs = {"objective_config": objective_struct(), "planner_params": planner_struct()}
    identity = [pa.field(n, pa.string()) for n in IDENTITY]
    rest = [pa.field(n, t if t is not None else structs[n]) for n, t in _COLUMNS]
    return pa.schema(identity + rest + axis_columns({n for n, _ in _COLUMNS}))


def axis_columns(declared: set[str]) -> list[pa.Field]:
    """The record column of every axis (`intact.axes`) not declared above, typed by the
    axis's value type: a new axis's column is in every file's schema without an edit
    here."""
    import intact.axes as axis_table

    return [
        pa.field(a.record, arrow_type(a.value, f"axis {a.name}"))
        for a in axis_table.AXES
        if a.record is not None and a.record not in declared
    ]


def _params(value: Any, kind: pa.StructType, column: str) -> dict[str, Any] | None:
    """A parameter struct's value from the JSON string the science writes (or a dict)."""
    if value is None:
        return None
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError as exc:
            raise RecordsError(f"{column}: not JSON ({exc}): {value[:80]!r}") from None
    if not isinstance(value, Mapping):
        raise RecordsError(f"{column}: expected an object, got {value!r}")
    known = {kind.field(i).name for i in range(kind.num_fields)}
    unknown = sorted(set(value) - known)
    if unknown:
        raise RecordsError(
            f"{column}: unknown keys {unknown}; the declared struct has {sorted(known)} "
            "(a new parameter is added to the constructor it belongs to, which adds it here)"
        )
    return dict(value)


def _array(values: list[Any], kind: pa.DataType, column: str) -> pa.Array:
    if pa.types.is_struct(kind):
        values = [_params(v, kind, column) for v in values]
    try:
        return pa.array(values, type=kind)
    except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError) as exc:
        example = next((v for v in values if v is not None), None)
        raise RecordsError(
            f"column {column!r}: values do not fit {kind} (e.g. {example!r}): {exc}"
        ) from None


def _metadata(job: Mapping[str, Any]) -> dict[str, str]:
    return {SCHEMA_KEY: SCHEMA_VERSION, JOB_KEY: json.dumps(dict(job), sort_keys=True)}


def records_table(rows: Sequence[Mapping[str, Any]], job: Mapping[str, Any]) -> pa.Table:
    """The rows of one evaluation in the declared schema; `job` is the file's job metadata
    (`job_id`, and `matrix` / `matrix_hash` when the executor gives them), which fills the
    identity columns that the rows do not carry themselves."""
    schema = records_schema()
    meta_json = json.dumps(dict(job), sort_keys=True)
    fill = {n: job.get(n) for n in IDENTITY} | {"job_meta": meta_json}
    arrays = []
    for f in schema:
        if f.name in ("job_id", "matrix", "matrix_hash", "job_meta"):
            values = [fill[f.name]] * len(rows)
        else:
            values = [r.get(f.name) for r in rows]
        arrays.append(_array(values, f.type, f.name))
    extras = sorted({k for r in rows for k in r} - set(schema.names))
    fields = list(schema)
    for name in extras:
        try:
            arr = pa.array([r.get(name) for r in rows])
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise RecordsError(f"column {name!r} (not declared): mixed values: {exc}") from None
        arrays.append(arr)
        fields.append(pa.field(name, arr.type))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=_metadata(job)))


def conform(table: pa.Table, job_id: str | None = None) -> pa.Table:
    """A table in the declared schema: a file written before it (JSON strings, inferred
    types, no identity columns) is upgraded; a current one passes unchanged. Columns it does
    not declare are kept after the declared ones. `job_id` names a file without one."""
    schema = records_schema()
    meta = table.schema.metadata or {}
    if (
        meta.get(SCHEMA_KEY.encode()) == SCHEMA_VERSION.encode()
        and table.schema.names[: len(schema)] == schema.names
        and all(table.schema.field(f.name).type == f.type for f in schema)
    ):
        return table
    raw = meta.get(JOB_KEY.encode())
    job: dict[str, Any] = json.loads(raw) if raw else {}
    if job_id is not None:
        job.setdefault("job_id", job_id)
    n = table.num_rows
    arrays = []
    for f in schema:
        if f.name in table.column_names:
            col = table[f.name]
            if pa.types.is_struct(f.type) or col.type != f.type:
                arrays.append(_array(col.to_pylist(), f.type, f.name))
            else:
                arrays.append(col.combine_chunks())
        elif f.name == "job_meta":
            arrays.append(pa.array([json.dumps(job, sort_keys=True)] * n, f.type))
        elif f.name in job:
            arrays.append(_array([job[f.name]] * n, f.type, f.name))
        else:
            arrays.append(pa.nulls(n, f.type))
    fields = list(schema)
    for name in table.column_names:
        if name not in schema.names:
            arrays.append(table[name].combine_chunks())
            fields.append(table.schema.field(name))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=_metadata(job)))


def matrix_hash(loaded: LoadedMatrix) -> str:
    """A short hash of a matrix's loaded spec (every block, after includes and defaults),
    so records tell which version of a matrix file wrote them. Where it ran (`store`,
    `executor`, `tracking`) is left out: the same matrix on a laptop and on a cluster, on a
    local store or a bucket, is one matrix; nor are the `tables` it feeds (documentation)."""
    where = {"store", "executor", "tracking", "tables"}
    specs = [
        {
            k: v
            for k, v in b.spec.model_dump(mode="json").items()
            if k not in where and not (k == "checkpoint_kinds" and not v)  # none: as before
        }
        for b in loaded.blocks
    ]
    text = json.dumps(specs, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def matrix_identity(loaded: LoadedMatrix) -> dict[str, str]:
    """The `matrix` and `matrix_hash` an executor passes to `Store.write_records`."""
    return {"matrix": loaded.spec.name, "matrix_hash": matrix_hash(loaded)}
