"""The matrix language: a typed schema for one experiment matrix in YAML.

A matrix names axes (tasks, training seeds, objectives, planners with their parameters,
evaluation seeds, protocols, epochs) and `except` / `only` rules that drop combinations.
Every error names the file, the line, the key, what was wrong and what is allowed, and is
raised before anything is written. Names are looked up in the science room's registries;
no string from a matrix is ever evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

Scalar = int | float | str | bool | None

# The axes a rule may name, and where their values come from.
AXES: tuple[str, ...] = (
    "task",
    "seed",
    "objective",
    "planner",
    "protocol",
    "pair_source",
    "eval_seed",
    "epoch",
)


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


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Resources(_Model):
    cpus: float = Field(1.0, gt=0)
    gpus: float = Field(0.0, ge=0)


class RayExecutor(_Model):
    address: str | None = None  # None: a local Ray on 127.0.0.1 with this machine's CPUs
    num_cpus: int | None = Field(None, ge=1)


class Executor(_Model):
    ray: RayExecutor = RayExecutor()


class TrackingSpec(_Model):
    enabled: bool = True
    uri: str | None = None  # None: sqlite inside the store (<store>/mlflow.db)


class DataSpec(_Model):
    seed: int = 0
    episodes: int | None = Field(None, ge=1)
    resources: Resources = Resources()


class TrainAxes(_Model):
    seed: list[int] = Field(min_length=1)
    objective: list[str] = Field(min_length=1)


class TrainSpec(_Model):
    preset: str = "laptop"
    # one shared-encoder model over all tasks per (objective, seed); None: the preset's
    multitask: bool | None = None
    axes: TrainAxes
    overrides: dict[str, Scalar] = {}
    # named objective variants: {name: {base: <cell>, <objective option>: value, ...}}, so an
    # ablation study is a list of names on the objective axis
    variants: dict[str, dict[str, Scalar]] = {}
    objective_overrides: dict[str, dict[str, Scalar]] = {}
    resources: Resources = Resources()

    @property
    def is_multitask(self) -> bool:
        if self.multitask is not None:
            return self.multitask
        from intact.presets import PRESETS

        preset = PRESETS.get(self.preset)
        return bool(preset and preset.multitask)

    def objective_spec(self, name: str) -> tuple[str, dict[str, Any]]:
        """(cell, options) of an objective-axis value: the preset's objective defaults,
        then the variant's options, then `objective_overrides`."""
        from intact.presets import PRESETS

        variant = dict(self.variants.get(name, {}))
        base = str(variant.pop("base", name))
        preset = PRESETS.get(self.preset)
        options = {**(preset.objective_defaults if preset else {}), **variant}
        return base, {**options, **self.objective_overrides.get(name, {})}


Rule = dict[str, Scalar | list[Scalar]]


class EvalSpec(_Model):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, populate_by_name=True)

    epochs: list[int] | Literal["last", "all"] = "last"
    protocol: list[str] = Field(["official"], min_length=1)
    # "all": pairs from every episode (the paper's default); "test": from the manifest's
    # test episodes only (the episode-disjoint evaluation)
    pair_source: list[Literal["all", "test"]] = Field(["all"], min_length=1)
    eval_seed: list[int] = Field(min_length=1)
    episodes: int = Field(100, ge=1)
    # real past latents planning conditions on (1 = the official LeWM evaluation); null =
    # the model's history (3): what its Forward Predictor was trained on
    history: int | None = Field(None, ge=1)
    # setting name -> constructor parameters; an optional `planner` key names the class
    # (default: the setting's name), so one class can run under several settings
    planners: dict[str, dict[str, Scalar]] = Field(min_length=1)
    except_: list[Rule] = Field([], alias="except")
    only: list[Rule] = []
    resources: Resources = Resources()

    @field_validator("epochs")
    @classmethod
    def _epochs(cls, v: list[int] | str) -> list[int] | str:
        if isinstance(v, list) and (not v or min(v) < 1):
            raise ValueError("epochs must be a non-empty list of integers >= 1, 'last' or 'all'")
        return v


class MatrixSpec(_Model):
    name: str = Field(min_length=1)
    store: str | None = None
    executor: Executor = Executor()
    tracking: TrackingSpec = TrackingSpec()
    tasks: list[str] = Field(["tworoom"], min_length=1)
    data: DataSpec = DataSpec()
    train: TrainSpec
    eval: EvalSpec

    @property
    def store_path(self) -> str:
        return self.store or f"runs/{self.name}"


@dataclass(frozen=True)
class LoadedMatrix:
    spec: MatrixSpec
    path: Path
    lines: dict[tuple[str | int, ...], int]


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


def _allowed_keys(model: type[BaseModel]) -> str:
    return ", ".join(sorted(f.alias or name for name, f in model.model_fields.items()))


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


def load_matrix(path: str | Path) -> LoadedMatrix:
    """Parse and validate; raises MatrixError (never a traceback) on any problem."""
    p = Path(path)
    file = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise MatrixError(file, None, "<file>", f"cannot read: {exc.strerror or exc}") from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark else None
        raise MatrixError(
            file, line, "<yaml>", f"not valid YAML: {getattr(exc, 'problem', exc)}"
        ) from None
    if node is None or not isinstance(data, dict):
        raise MatrixError(file, 1, "<top>", "a matrix is a YAML mapping", _allowed_keys(MatrixSpec))
    lines = _line_map(node, file)
    try:
        spec = MatrixSpec.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        key = _dotted(loc)
        if err["type"] == "extra_forbidden":
            owner = _model_at(loc[:-1])
            allowed = _allowed_keys(owner) if owner else ""
            raise MatrixError(file, _line_of(lines, loc), key, "unknown key", allowed) from None
        if err["type"] == "missing":
            raise MatrixError(
                file, _line_of(lines, loc[:-1]), key, "required key is missing"
            ) from None
        got = err.get("input")
        raise MatrixError(
            file, _line_of(lines, loc), key, f"{err['msg'].lower()}, got {got!r}"
        ) from None
    _check_names(spec, file, lines)
    return LoadedMatrix(spec=spec, path=p, lines=lines)


# -- semantic checks against the registries -------------------------------------------------
def _check_names(spec: MatrixSpec, file: str, lines: dict[tuple[str | int, ...], int]) -> None:
    from intact.evaluation import EVALUATOR_VERSIONS
    from intact.objectives import CELLS
    from intact.planners import CLASS_KEY, PLANNERS, make_planner
    from intact.presets import PRESETS
    from intact.tasks import TASKS

    def fail(path: tuple[str | int, ...], problem: str, allowed: str = "") -> None:
        raise MatrixError(file, _line_of(lines, path), _dotted(path), problem, allowed)

    def names(path: tuple[str | int, ...], values: list[Any], registry: Any) -> None:
        seen: set[Any] = set()
        for i, v in enumerate(values):
            if v in seen:
                fail(path + (i,), f"duplicate value {v!r}")
            seen.add(v)
            if registry is not None and v not in registry:
                what = "unknown name" if isinstance(v, str) else "value not allowed"
                fail(path + (i,), f"{what} {v!r}", ", ".join(map(str, sorted(registry))))

    names(("tasks",), spec.tasks, TASKS)
    if spec.train.preset not in PRESETS:
        fail(
            ("train", "preset"), f"unknown preset {spec.train.preset!r}", ", ".join(sorted(PRESETS))
        )
    else:
        from intact.train import TrainConfig

        try:
            TrainConfig.from_dict(
                {**PRESETS[spec.train.preset].train.to_dict(), **spec.train.overrides}
            )
        except (TypeError, ValueError) as exc:
            fail(("train", "overrides"), str(exc))
    for name, variant in spec.train.variants.items():
        path = ("train", "variants", name)
        if name in CELLS:
            fail(path, f"a variant may not reuse the cell name {name!r}")
        base = variant.get("base")
        if base is None:
            fail(path, "a variant needs a 'base' cell", ", ".join(sorted(CELLS)))
        if base not in CELLS:
            fail(path + ("base",), f"unknown cell {base!r}", ", ".join(sorted(CELLS)))
    objectives = {**CELLS, **spec.train.variants}
    names(("train", "axes", "objective"), spec.train.axes.objective, objectives)
    names(("train", "axes", "seed"), spec.train.axes.seed, None)
    from intact.data.generate import OFFICIAL_EVAL_SEEDS

    names(("eval", "eval_seed"), spec.eval.eval_seed, {s: s for s in OFFICIAL_EVAL_SEEDS})
    if spec.train.preset in PRESETS:
        pairs = PRESETS[spec.train.preset].data.pairs_per_seed
        if spec.eval.episodes > pairs:
            fail(
                ("eval", "episodes"),
                f"{spec.eval.episodes} episodes but preset {spec.train.preset!r} datasets hold "
                f"{pairs} pairs per evaluation seed",
                f"1 to {pairs}",
            )
        most = PRESETS[spec.train.preset].model.history
        if spec.eval.history is not None and spec.eval.history > most:
            fail(
                ("eval", "history"),
                f"history {spec.eval.history} exceeds preset {spec.train.preset!r}'s model "
                f"history {most}",
                f"1 to {most}",
            )
    names(("eval", "protocol"), spec.eval.protocol, EVALUATOR_VERSIONS)
    names(("eval", "pair_source"), list(spec.eval.pair_source), None)
    for t in spec.tasks:
        supported = getattr(TASKS.get(t), "PROTOCOLS", ("official",))
        for i, protocol in enumerate(spec.eval.protocol):
            if t in TASKS and protocol not in supported:
                fail(
                    ("eval", "protocol", i),
                    f"task {t!r} has no {protocol!r} evaluator",
                    ", ".join(supported),
                )
    if isinstance(spec.eval.epochs, list):
        names(("eval", "epochs"), spec.eval.epochs, None)
        if spec.train.preset in PRESETS:
            total = PRESETS[spec.train.preset].train.to_dict()["epochs"]
            total = int(spec.train.overrides.get("epochs", total) or total)
            for i, e in enumerate(spec.eval.epochs):
                if e > total:
                    fail(("eval", "epochs", i), f"epoch {e} is never trained", f"1 to {total}")
    for obj in spec.train.objective_overrides:
        if obj not in objectives:
            fail(
                ("train", "objective_overrides", obj),
                "unknown objective",
                ", ".join(sorted(objectives)),
            )
    from intact.objectives import resolve_objective

    resolved: dict[str, str] = {}
    for obj in objectives:
        base, options = spec.train.objective_spec(obj)
        path = ("train", "variants" if obj in spec.train.variants else "objective_overrides", obj)
        try:
            resolve_objective(base, obj, options)
        except (TypeError, ValueError) as exc:
            fail(path, str(exc))
    for i, obj in enumerate(spec.train.axes.objective):
        base, options = spec.train.objective_spec(obj)
        key = repr(sorted(resolve_objective(base, base, options).to_dict().items()))
        if key in resolved:
            fail(
                ("train", "axes", "objective", i),
                f"{obj!r} trains exactly what {resolved[key]!r} trains (same cell and options)",
            )
        resolved[key] = obj
    for name, params in spec.eval.planners.items():
        cls_name = params.get(CLASS_KEY, name)
        if cls_name not in PLANNERS:
            where = ("eval", "planners", name) + ((CLASS_KEY,) if CLASS_KEY in params else ())
            fail(where, f"unknown planner {cls_name!r}", ", ".join(sorted(PLANNERS)))
        try:
            make_planner(name, **params)
        except ValueError as exc:
            fail(("eval", "planners", name), str(exc))

    axis_values: dict[str, list[Any]] = {
        "task": spec.tasks,
        "seed": spec.train.axes.seed,
        "objective": spec.train.axes.objective,
        "planner": list(spec.eval.planners),
        "protocol": spec.eval.protocol,
        "pair_source": list(spec.eval.pair_source),
        "eval_seed": spec.eval.eval_seed,
        "epoch": spec.eval.epochs if isinstance(spec.eval.epochs, list) else [],
    }
    for kind, rules in (("except", spec.eval.except_), ("only", spec.eval.only)):
        for i, rule in enumerate(rules):
            if not rule:
                fail(("eval", kind, i), "an empty rule would match every combination")
            for axis, value in rule.items():
                path = ("eval", kind, i, axis)
                if axis not in AXES:
                    fail(path, f"no axis named {axis!r}", ", ".join(AXES))
                if axis == "epoch" and not axis_values["epoch"]:
                    continue  # epochs resolved from the preset ('last'/'all'): any value may match
                for v in value if isinstance(value, list) else [value]:
                    if v not in axis_values[axis]:
                        fail(
                            path,
                            f"value {v!r} is not on the {axis} axis",
                            ", ".join(map(str, axis_values[axis])),
                        )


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
