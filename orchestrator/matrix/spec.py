"""The matrix language: a typed schema for one experiment matrix in YAML.

A matrix names axes (tasks, training seeds, objectives, planners with their parameters,
evaluation seeds, protocols, epochs) and `except` / `only` rules that drop combinations.
Every error names the file, the line, the key, what was wrong and what is allowed, and is
raised before anything is written. Names are looked up in the science room's registries
once, by `orchestrator.matrix.resolve`; no string from a matrix is ever evaluated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    RootModel,
    ValidationError,
    create_model,
    field_validator,
)

import intact.axes as axis_table

if TYPE_CHECKING:
    from orchestrator.matrix.resolve import ResolvedMatrix

Scalar = int | float | str | bool | None

# The axes a rule may name (`intact.axes`: each declared once, with its path and type).
AXES: tuple[str, ...] = axis_table.NAMES


class MatrixError(ValueError):
    """An invalid matrix: the CLI prints it and exits 2."""

    def __init__(self, file: str, line: int | None, key: str, problem: str, allowed: str = ""):
        self.file, self.line, self.key, self.problem, self.allowed = (
            file,
            line,
            key,
            problem,
            allowed,
        )
        where = f"{file}:{line}" if line else file
        tail = f" (allowed: {allowed})" if allowed else ""
        super().__init__(f"{where}: {key}: {problem}{tail}")


class MatrixProblems(MatrixError):
    """Several problems of one matrix, all reported at once (one line each)."""

    def __init__(self, problems: list[MatrixError]) -> None:
        first = problems[0]
        self.problems = problems
        self.file, self.line, self.key, self.problem, self.allowed = (
            first.file, first.line, first.key, first.problem, first.allowed,
        )  # fmt: skip
        ValueError.__init__(self, "\n".join(str(p) for p in problems))


def raise_all(problems: list[MatrixError]) -> None:
    """Raises the problems found, if any: the one, or all of them together."""
    if len(problems) == 1:
        raise problems[0]
    if problems:
        raise MatrixProblems(sorted(problems, key=lambda p: p.line or 0))


Lines = dict[tuple[str | int, ...], int]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Resources(_Model):
    cpus: float = Field(1.0, gt=0)
    gpus: float = Field(0.0, ge=0)


class TrainResources(Resources):
    """A training cell's resources: `cpus` and `gpus` per worker, and how many workers train
    it (more than one: a task-per-rank group on Ray Train, `intact.distributed`)."""

    workers: int = Field(1, ge=1)


class Executor(RootModel[dict[str, dict[str, Any]]]):
    """`executor: {NAME: {OPTIONS}}`: the one executor a matrix runs on (default: a local
    Ray). The language checks the shape only; which names exist and what options each
    takes is the executors room's registry (`orchestrator.executors`, where a test may add
    one), which `orchestrator.matrix.load` asks with the matrix's lines."""

    model_config = ConfigDict(strict=True, frozen=True)
    root: dict[str, dict[str, Any]] = {"ray": {}}

    @field_validator("root")
    @classmethod
    def _one_name(cls, v: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        if len(v) != 1:
            raise ValueError("names exactly one executor, e.g. {ray: {}} or {serial: {}}")
        return v

    @property
    def name(self) -> str:
        return next(iter(self.root))

    @property
    def options(self) -> dict[str, Any]:
        return self.root[self.name]


class TrackingSpec(_Model):
    enabled: bool = True
    uri: str | None = None  # None: sqlite inside the store (<store>/mlflow.db)


class DataSpec(_Model):
    seed: int = 0
    episodes: int | None = Field(None, ge=1)
    resources: Resources = Resources()


def _item_type(a: axis_table.Axis) -> Any:
    """The schema type of one value of axis `a`: its type, its allowed values, its least
    value, null where null is a value."""
    item: Any = Literal[a.allowed] if a.allowed is not None else a.value  # type: ignore[valid-type]
    if a.minimum is not None:
        item = Annotated[item, Field(ge=a.minimum)]
    return item | None if a.nullable else item


def axis_fields(path: tuple[str, ...]) -> dict[str, Any]:
    """The schema fields of the plain-list axes declared directly under `path` (a list of
    values, at least one; one bare value where the axis allows it), by key."""
    out: dict[str, Any] = {}
    for a in axis_table.AXES:
        if a.source != "list" or a.path[:-1] != path:
            continue
        item = _item_type(a)
        typ: Any = Annotated[list[item], Field(min_length=1)]  # type: ignore[valid-type]
        if a.scalar:
            typ = typ | item
        if a.default is None:
            out[a.key] = (typ, ...)
        else:
            default = a.default[0] if a.scalar and len(a.default) == 1 else list(a.default)
            out[a.key] = (typ, default)
    return out


def axis_values(spec: MatrixSpec, name: str) -> list[Any]:
    """The values a matrix block gives a plain-list axis (its default where it gives
    none), as a list."""
    a = axis_table.axis(name)
    node: Any = spec
    for key in a.path:
        node = getattr(node, key)
    return list(node) if isinstance(node, list) else [node]


class _TrainAxes(_Model):
    # groups of axes that vary together ([[seed, objective]]: the i-th seed with the i-th
    # objective) instead of forming a product
    zip: list[list[Literal[axis_table.zippable("train")]]] = []  # type: ignore[valid-type]


TrainAxes = create_model(
    "TrainAxes", __base__=_TrainAxes, __module__=__name__, **axis_fields(("train", "axes"))
)


class TrainSpec(_Model):
    preset: str = "laptop"
    # one shared-encoder model over all tasks per (objective, seed); None: the preset's
    multitask: bool | None = None
    axes: TrainAxes
    # the episodes every cell of the block trains on: all (the paper's headline cells) or
    # the manifest's train split (the episode-disjoint audit, search trials), so that
    # validation and test pairs lie in episodes the cells never saw
    split: Literal[axis_table.TRAIN_SPLITS] = "all"  # type: ignore[valid-type]
    overrides: dict[str, Scalar] = {}
    # architecture values over the preset's (`intact.builtin_kinds.MODEL_OVERRIDES`)
    model: dict[str, Scalar] = {}
    # named objective variants: {name: {base: <cell>, <objective option>: value, ...}}, so an
    # ablation study is a list of names on the objective axis
    variants: dict[str, dict[str, Scalar]] = {}
    objective_overrides: dict[str, dict[str, Scalar]] = {}
    resources: TrainResources = TrainResources()


Rule = dict[str, Scalar | list[Scalar]]


class _EvalSpec(_Model):
    """The evaluation block; its plain-list axes (protocol, pair_source, history,
    eval_seed, ...) are added from `intact.axes`."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)

    epochs: list[int] | Literal["last", "all"] = "last"
    episodes: int = Field(100, ge=1)
    # at most this many episodes per evaluation job: an evaluation of `episodes` runs as
    # shards of the seed's pair list (the first keeps the id of an evaluation of that many
    # episodes), whose records are those of the whole; null = one job per evaluation
    episodes_per_job: int | None = Field(None, ge=1)
    # setting name -> constructor parameters; an optional `planner` key names the class
    # (default: the setting's name), so one class can run under several settings
    planners: dict[str, dict[str, Scalar]] = Field(min_length=1)
    # groups of evaluation axes that vary together instead of forming a product
    zip: list[list[Literal[axis_table.zippable("eval")]]] = []  # type: ignore[valid-type]
    except_: list[Rule] = Field([], alias="except")
    only: list[Rule] = []
    resources: Resources = Resources()

    @field_validator("epochs")
    @classmethod
    def _epochs(cls, v: list[int] | str) -> list[int] | str:
        if isinstance(v, list) and (not v or min(v) < 1):
            raise ValueError("epochs must be a non-empty list of integers >= 1, 'last' or 'all'")
        return v


EvalSpec = create_model("EvalSpec", __base__=_EvalSpec, __module__=__name__,
                        **axis_fields(("eval",)))  # fmt: skip


class SearchDim(_Model):
    """One dimension of a search space: a float or int range (`log` for a log scale, `step`
    for a lattice), or categorical values; `grid` lists the values a grid sampler visits of
    a range."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)

    float_: list[float] | None = Field(None, alias="float", min_length=2, max_length=2)
    int_: list[int] | None = Field(None, alias="int", min_length=2, max_length=2)
    categorical: list[Scalar] | None = Field(None, min_length=1)
    log: bool = False
    step: float | None = Field(None, gt=0)
    grid: list[Scalar] | None = Field(None, min_length=1)


class SearchSampler(_Model):
    name: Literal["tpe", "random", "grid"] = "tpe"
    seed: int = Field(0, ge=0)


class SearchPruner(_Model):
    # median: a trial below the median of earlier trials at the same epoch stops; threshold:
    # one whose value leaves [lower, upper] stops
    name: Literal["median", "threshold"] = "median"
    startup_trials: int = Field(2, ge=0)
    warmup_epochs: int = Field(0, ge=0)
    lower: float | None = None
    upper: float | None = None


class SearchObjective(_Model):
    """The value a trial is scored by: a results query over its own evaluations."""

    planner: str = Field(min_length=1)  # a setting of eval.planners
    metric: Literal["success"] = "success"
    pairs: Literal["validation"] = "validation"  # never the test pairs a confirmation uses
    epoch: Literal["last"] | int = "last"
    protocol: str = "official"
    macro: Literal["task"] = "task"  # the mean over tasks of each task's success
    direction: Literal["maximize", "minimize"] = "maximize"


class SearchConfirm(_Model):
    top: int = Field(2, ge=1)  # the best configurations confirmed against the default
    seeds: list[int] = Field(min_length=1)  # fresh training seeds


class SearchSpec(_Model):
    """`search:` (`orchestrator.search`): the space, the sampler, the budget, the objective
    and the confirmation."""

    space: dict[str, SearchDim] = Field(min_length=1)
    sampler: SearchSampler = SearchSampler()
    trials: int = Field(ge=1)
    concurrency: int = Field(1, ge=1)
    pruner: SearchPruner | None = None
    objective: SearchObjective
    confirm: SearchConfirm


class DecideComparison(_Model):
    """One comparison of `decide:`: condition a against b (axis values), pooled over the
    tasks or one comparison per task (`per_task`)."""

    a: dict[str, Scalar] = Field(min_length=1)
    b: dict[str, Scalar] = Field(min_length=1)
    per_task: bool = False


class DecideSpec(_Model):
    """`decide:` (`orchestrator.decide`): comparisons tested after every rung of a ladder
    of evaluation seeds by a group-sequential rule (`results.sequential`) at a family-wise
    alpha; a rung runs only the evaluations of the comparisons still open."""

    alpha: float = Field(0.05, gt=0, lt=1)
    # the evaluation seeds each rung adds, in order: together exactly the matrix's seeds
    rungs: list[list[int]] = Field(min_length=1)
    # the outer rungs: the training seeds each adds (default: all of them in one); a new
    # training rung starts at the first evaluation rung, the earlier seeds keep theirs
    train_rungs: list[list[int]] | None = None
    comparisons: dict[str, DecideComparison] = Field(min_length=1)


class _MatrixSpec(_Model):
    """One matrix block; the top-level axes (`tasks`) are added from `intact.axes`."""

    name: str = Field(min_length=1)
    store: str | None = None
    # the tables and figures of the paper (or of a report) this matrix's records feed, as
    # labels with a note: `intact plan` lists them
    tables: list[str] = []
    executor: Executor = Executor()
    tracking: TrackingSpec = TrackingSpec()
    data: DataSpec = DataSpec()
    train: TrainSpec
    eval: EvalSpec  # type: ignore[valid-type]
    # the blocks of registered checkpoint kinds (`intact.kinds`), by matrix key: each is
    # written at the top level under its kind's key and checked by the kind itself
    checkpoint_kinds: dict[str, dict[str, Any]] = {}
    search: SearchSpec | None = None
    decide: DecideSpec | None = None

    @property
    def store_path(self) -> str:
        return self.store or f"runs/{self.name}"


MatrixSpec = create_model("MatrixSpec", __base__=_MatrixSpec, __module__=__name__,
                          **axis_fields(()))  # fmt: skip


@dataclass(frozen=True)
class LoadedMatrix:
    """A validated matrix: its schema, where it came from, and its names resolved once
    (`orchestrator.matrix.resolve.ResolvedMatrix`)."""

    spec: MatrixSpec
    path: Path
    lines: dict[tuple[str | int, ...], int]
    resolved: ResolvedMatrix  # the first block's (the only one without `blocks`)
    # path -> the file it came from, where it is not `path` (an `include`)
    origins: dict[tuple[str | int, ...], str] = field(default_factory=dict)
    # every block resolved: a matrix's jobs are the union of its blocks' jobs
    blocks: tuple[ResolvedMatrix, ...] = ()
    # each block's line map and origins, by paths inside the block (the file's shared keys
    # included), so that a job can say which line declared it
    block_lines: tuple[dict[tuple[str | int, ...], int], ...] = ()
    block_origins: tuple[dict[tuple[str | int, ...], str], ...] = ()

    def __post_init__(self) -> None:
        if not self.blocks:
            object.__setattr__(self, "blocks", (self.resolved,))
        if not self.block_lines:
            object.__setattr__(self, "block_lines", (self.lines,) * len(self.blocks))
            object.__setattr__(self, "block_origins", (self.origins,) * len(self.blocks))


# -- YAML with line numbers ----------------------------------------------------------------
def _line_map(node: yaml.Node, file: str) -> dict[tuple[str | int, ...], int]:
    """Path -> 1-based line of every key and item; duplicate keys are an error (safe_load
    would silently keep the last one)."""
    lines: dict[tuple[str | int, ...], int] = {}

    def walk(n: yaml.Node, path: tuple[str | int, ...]) -> None:
        lines.setdefault(path, n.start_mark.line + 1)
        if isinstance(n, yaml.MappingNode):
            seen: set[str] = set()
            for k, v in n.value:
                key = str(k.value)
                if key in seen:
                    raise MatrixError(
                        file, k.start_mark.line + 1, _dotted(path + (key,)), "duplicate key"
                    )
                seen.add(key)
                lines[path + (key,)] = k.start_mark.line + 1
                walk(v, path + (key,))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                walk(v, path + (i,))

    walk(node, ())
    return lines


def _dotted(path: tuple[str | int, ...]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<top>"


def _line_of(lines: dict[tuple[str | int, ...], int], path: tuple[str | int, ...]) -> int | None:
    for k in range(len(path), -1, -1):
        if path[:k] in lines:
            return lines[path[:k]]
    return None


Origins = dict[tuple[str | int, ...], str]


def _file_of(origins: Origins, path: tuple[str | int, ...], default: str) -> str:
    """The file a path's value came from (an included one, or the matrix itself)."""
    for k in range(len(path), -1, -1):
        if path[:k] in origins:
            return origins[path[:k]]
    return default


def problem_at(
    file: str, lines: Lines, origins: Origins, path: tuple[str | int, ...], problem: str,
    allowed: str = "", *, near: tuple[str | int, ...] | None = None,
) -> MatrixError:  # fmt: skip
    """A problem at `path`, naming the file and line its value came from (or, for a key
    that is missing, those of `near`, its parent)."""
    at = path if near is None else near
    return MatrixError(
        _file_of(origins, at, file), _line_of(lines, at), _dotted(path), problem, allowed
    )


# -- the language above plain YAML: ranges and includes -----------------------------------
MAX_RANGE = 1_000_000  # items one `range` may expand to
MAX_INCLUDE_DEPTH = 8


def _range_items(spec: Any, file: str, line: int | None, key: str) -> list[Any]:
    """`{range: [start, stop]}` or `{range: [start, stop, step]}`: Python's half-open range
    over integers; with a float anywhere, the same over floats (start + i * step, rounded
    to 12 significant digits so 0.1 steps read back as written)."""
    ok = isinstance(spec, list) and len(spec) in (2, 3)
    nums = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in spec)
    if not nums:
        raise MatrixError(
            file, line, key, f"a range is [start, stop] or [start, stop, step], got {spec!r}"
        )
    start, stop, step = (*spec, 1) if len(spec) == 2 else spec
    if step == 0:
        raise MatrixError(file, line, key, "a range's step may not be 0")
    count = max(0, math.ceil((stop - start) / step))
    if count == 0:
        raise MatrixError(file, line, key, f"the range {spec!r} is empty")
    if count > MAX_RANGE:
        raise MatrixError(
            file, line, key, f"the range {spec!r} has {count:,} values", f"at most {MAX_RANGE:,}"
        )
    if all(isinstance(v, int) for v in (start, stop, step)):
        return list(range(start, stop, step))
    return [float(f"{start + i * step:.12g}") for i in range(count)]


def _expand_ranges(data: Any, lines: Lines, file: str, path: tuple[str | int, ...] = ()) -> Any:
    """Replaces every `{range: ...}` mapping by the list it stands for (its items keep the
    range's line)."""
    if isinstance(data, dict):
        if set(data) == {"range"}:
            line = _line_of(lines, path + ("range",))
            items = _range_items(data["range"], file, line, _dotted(path))
            for i in range(len(items)):
                lines[path + (i,)] = line or 0
            return items
        return {k: _expand_ranges(v, lines, file, path + (k,)) for k, v in data.items()}
    if isinstance(data, list):
        return [_expand_ranges(v, lines, file, path + (i,)) for i, v in enumerate(data)]
    return data


def _merge(base: Any, over: Any) -> Any:
    """`over` on top of `base`: mappings merge key by key, anything else is replaced."""
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v) if k in base else v
        return out
    return over


def _document(p: Path, stack: tuple[Path, ...]) -> tuple[dict[str, Any], Lines, Origins]:
    """One matrix file with its includes merged under it: (data, lines, origins)."""
    file = str(p)
    node, data = _parse(_read_text(p, file), file)
    if node is None or not isinstance(data, dict):
        raise MatrixError(file, 1, "<top>", "a matrix is a YAML mapping", _allowed_keys(MatrixSpec))
    lines = _line_map(node, file)
    if set(data) == {"range"}:  # the whole document would expand into a list
        raise MatrixError(file, 1, "<top>", "a matrix is a YAML mapping", _allowed_keys(MatrixSpec))
    data = _expand_ranges(data, lines, file)
    mine: Origins = {path: file for path in lines} if stack[1:] else {}
    include = data.pop("include", None)
    if include is None:
        return data, lines, mine
    names = [include] if isinstance(include, str) else include
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise MatrixError(
            file, _line_of(lines, ("include",)), "include", "expected a file or a list of files"
        )
    merged: dict[str, Any] = {}
    all_lines: Lines = {}
    origins: Origins = {}
    for i, name in enumerate(names):
        where = _line_of(lines, ("include", i) if isinstance(include, list) else ("include",))
        target = (p.parent / name).resolve()
        if target in stack:
            cycle = " -> ".join(str(s) for s in (*stack, target))
            raise MatrixError(file, where, "include", f"includes itself: {cycle}")
        if len(stack) > MAX_INCLUDE_DEPTH:
            raise MatrixError(
                file, where, "include", f"includes nest deeper than {MAX_INCLUDE_DEPTH}"
            )
        if not target.is_file():
            raise MatrixError(file, where, "include", f"no such file: {target}")
        d, l, o = _document(target, (*stack, target))
        merged = _merge(merged, d)
        all_lines.update(l)
        origins.update(o)
    origins = {k: v for k, v in origins.items() if k not in lines}
    all_lines.update(lines)
    origins.update(mine)
    return _merge(merged, data), all_lines, origins


def _allowed_keys(model: type[BaseModel]) -> str:
    names = {f.alias or name for name, f in model.model_fields.items()}
    if model is MatrixSpec:  # the registered kinds' keys stand in for their field
        from intact.kinds import by_key

        names = (names - {"checkpoint_kinds"}) | set(by_key())
    return ", ".join(sorted(names))


def _kind_blocks(data: dict[str, Any]) -> dict[str, Any]:
    """The block with the registered checkpoint kinds' keys moved under `checkpoint_kinds`
    (their line numbers stay at their own keys)."""
    from intact.kinds import by_key

    keys = [k for k in data if k in by_key()]
    if not keys:
        return data
    out = {k: v for k, v in data.items() if k not in keys}
    out["checkpoint_kinds"] = {k: data[k] for k in keys}
    return out


def _model_at(path: tuple[str | int, ...]) -> type[BaseModel] | None:
    """The schema model that owns the mapping at `path`, to list its allowed keys."""
    model: Any = MatrixSpec
    for p in path:
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return None
        field = next((f for n, f in model.model_fields.items() if (f.alias or n) == p), None)
        if field is None:
            return None
        model = field.annotation
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


# Limits that keep a hostile or broken file from taking the machine: a matrix is a few KB.
MAX_BYTES = 10_000_000
MAX_DEPTH = 64  # nesting of mappings and lists
MAX_NODES = 200_000  # YAML nodes after alias expansion (an alias bomb expands to billions)


def _check_size(node: yaml.Node, file: str) -> None:
    """Depth and alias-expanded size of a composed document, counted without expanding it
    (each node's size is memoised by identity), so an alias bomb is refused in
    microseconds."""
    sizes: dict[int, int] = {}

    def size(n: yaml.Node, depth: int) -> int:
        if depth > MAX_DEPTH:
            raise MatrixError(
                file, n.start_mark.line + 1, "<yaml>", f"nested deeper than {MAX_DEPTH} levels"
            )
        known = sizes.get(id(n))
        if known is not None:
            return known
        if isinstance(n, yaml.MappingNode):
            total = 1 + sum(size(k, depth + 1) + size(v, depth + 1) for k, v in n.value)
        elif isinstance(n, yaml.SequenceNode):
            total = 1 + sum(size(v, depth + 1) for v in n.value)
        else:
            total = 1
        sizes[id(n)] = total
        if total > MAX_NODES:
            raise MatrixError(
                file,
                n.start_mark.line + 1,
                "<yaml>",
                f"the document expands to more than {MAX_NODES:,} values (aliases of aliases?)",
            )
        return total

    size(node, 0)


def _read_text(p: Path, file: str) -> str:
    try:
        if p.is_dir():
            raise MatrixError(file, None, "<file>", "is a directory, not a matrix YAML file")
        raw = p.read_bytes()
    except OSError as exc:
        raise MatrixError(file, None, "<file>", f"cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_BYTES:
        raise MatrixError(
            file, None, "<file>", f"{len(raw):,} bytes; a matrix is at most {MAX_BYTES:,}"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MatrixError(
            file, line, "<file>", f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
            f"{exc.start})",
        ) from None  # fmt: skip
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise MatrixError(file, line, "<file>", "a binary file (NUL byte), not a matrix YAML")
    return text


class _DepthLimitedLoader(yaml.SafeLoader):
    """A safe loader whose composer refuses nesting past MAX_DEPTH as it descends, so a
    file of 20,000 opening brackets fails at bracket 65 instead of recursing until
    Python's recursion limit (a second of unwinding on a slow box)."""

    def __init__(self, text: str, file: str) -> None:
        super().__init__(text)
        self._file = file
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:  # type: ignore[override]
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH + 1:
                mark = self.peek_event().start_mark
                raise MatrixError(
                    self._file, mark.line + 1, "<yaml>", f"nested deeper than {MAX_DEPTH} levels"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _parse(text: str, file: str) -> tuple[yaml.Node | None, Any]:
    """(node graph, data) from one parse: the graph gives the line map and the size check,
    and the data is constructed from it (safe constructors only)."""
    loader = _DepthLimitedLoader(text, file)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, None
        _check_size(node, file)
        return node, loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise MatrixError(
            file, line, "<yaml>", f"not valid YAML: {getattr(exc, 'problem', exc)}"
        ) from None
    except RecursionError:
        raise MatrixError(file, None, "<yaml>", f"nested deeper than {MAX_DEPTH} levels") from None
    finally:
        loader.dispose()


def _one_member(errors: list[Any]) -> list[tuple[tuple[str | int, ...], Any]]:
    """(location, error) of every schema error, where an axis that takes one bare value or a
    list (`history: 1`) reports only for the form the file used, at the value's own path
    (its union's member tag left out)."""
    scalar = [a.path for a in axis_table.AXES if a.scalar]
    bare = {
        tuple(e["loc"][:-1]) for e in errors
        if e["type"] == "list_type" and tuple(e["loc"][:-1]) in scalar
    }  # fmt: skip
    out = []
    for err in errors:
        loc = tuple(err["loc"])
        path = next((p for p in scalar if loc[: len(p)] == p and len(loc) > len(p)
                     and isinstance(loc[len(p)], str)), None)  # fmt: skip
        if path is not None:
            from_list = str(loc[len(path)]).startswith("list[")
            if from_list == (path in bare):
                continue  # the other form's complaint
            loc = path + loc[len(path) + 1 :]
        out.append((loc, err))
    return out


def _schema_problems(
    exc: ValidationError, file: str, lines: Lines, origins: Origins
) -> list[MatrixError]:
    """Every schema error of the document, in document order."""
    out = []
    # value errors by field: a union (`epochs: list | 'last' | 'all'`) reports once per
    # member, tagged with the member's type; they make one problem at the field
    wrong: dict[tuple[str | int, ...], tuple[list[str], Any]] = {}
    for loc, err in _one_member(exc.errors()):
        cut = next((i for i, p in enumerate(loc) if isinstance(p, str) and "[" in p), None)
        loc = loc if cut is None else loc[:cut]
        if loc[:1] == ("checkpoint_kinds",):  # a kind's block sits at its own key
            loc = loc[1:]
        if err["type"] == "extra_forbidden":
            owner = _model_at(loc[:-1])
            allowed = _allowed_keys(owner) if owner else ""
            out.append(problem_at(file, lines, origins, loc, "unknown key", allowed))
        elif err["type"] == "missing":
            out.append(
                problem_at(file, lines, origins, loc, "required key is missing", near=loc[:-1])
            )
        else:
            wrong.setdefault(loc, ([], err.get("input")))[0].append(err["msg"].lower())
    for loc, (messages, got) in wrong.items():
        out.append(problem_at(file, lines, origins, loc, f"{'; or '.join(messages)}, got {got!r}"))
    return sorted(out, key=lambda e: e.line or 0)


# What every block shares: one matrix, one store, one executor, one tracking store.
SHARED_KEYS = ("name", "store", "tables", "executor", "tracking", "decide")


def _blocks(
    data: dict[str, Any], lines: Lines, origins: Origins, file: str
) -> list[tuple[dict[str, Any], Lines, Origins]]:
    """`blocks: [...]`: sub-matrices that share the file's other keys as defaults (each
    block merged over them, key by key); without `blocks`, the one matrix itself."""
    blocks = data.pop("blocks", None)
    if blocks is None:
        return [(data, lines, origins)]
    where = _line_of(lines, ("blocks",))
    if not isinstance(blocks, list) or not blocks or not all(isinstance(b, dict) for b in blocks):
        raise MatrixError(file, where, "blocks", "expected a non-empty list of sub-matrices")
    problems = [
        problem_at(file, lines, origins, ("blocks", i, k), "is shared by every block: set it "
                   "outside `blocks`")
        for i, b in enumerate(blocks) for k in SHARED_KEYS if k in b
    ]  # fmt: skip
    raise_all(problems)
    top_lines = {p: n for p, n in lines.items() if p[:1] != ("blocks",)}
    top_origins = {p: f for p, f in origins.items() if p[:1] != ("blocks",)}
    out = []
    for i, block in enumerate(blocks):
        mine = {p[2:]: n for p, n in lines.items() if p[:2] == ("blocks", i)}
        theirs = {p[2:]: f for p, f in origins.items() if p[:2] == ("blocks", i)}
        out.append((_merge(data, block), {**top_lines, **mine}, {**top_origins, **theirs}))
    return out


def document(path: str | Path) -> dict[str, Any]:
    """The matrix file's mapping with its includes merged, as written (not validated)."""
    p = Path(path)
    return _document(p, (p.resolve(),))[0]


def rule_matches(rule: Rule, combo: dict[str, Any]) -> bool:
    """A rule matches when every axis it names holds one of its values."""
    for axis, value in rule.items():
        allowed = value if isinstance(value, list) else [value]
        if combo.get(axis) not in allowed:
            return False
    return True


def keep(spec: MatrixSpec, combo: dict[str, Any]) -> bool:
    """`only` rules (any of them) must match, and no `except` rule may."""
    if spec.eval.only and not any(rule_matches(r, combo) for r in spec.eval.only):
        return False
    return not any(rule_matches(r, combo) for r in spec.eval.except_)
