"""Resolution, once per matrix: every name a matrix gives is looked up here, and only here.

`resolve(spec)` checks the matrix against the science room's registries (tasks, presets,
cells, planners, protocols) and returns a `ResolvedMatrix`: the preset, the effective
training configuration, each task's data configuration, every objective as cell + options +
the resolved `Objective`, every planner setting as name + class + full parameters, and the
epochs evaluated. Expansion, the executors, status and the CLI read that object; none of
them looks a preset, an objective or a planner up again."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from orchestrator.spec import (
    AXES,
    Lines,
    MatrixError,
    MatrixSpec,
    Origins,
    Resources,
    problem_at,
    raise_all,
)

if TYPE_CHECKING:
    from intact.objectives import Objective
    from intact.presets import DataConfig, Preset
    from intact.train import TrainConfig


def non_default(values: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """Only the entries that differ from their defaults (unknown keys are kept)."""
    return {k: v for k, v in sorted(values.items()) if k not in defaults or defaults[k] != v}


@dataclass(frozen=True)
class PlannerSetting:
    """One `eval.planners` entry: the axis value `name`, the planner class, every parameter
    of the constructed planner, and those that differ from the class defaults (what a job
    id hashes, so spelling out a default keeps the id)."""

    name: str
    cls: str
    params: dict[str, Any]
    non_default: dict[str, Any]
    execute_blocks: int = 1  # action blocks carried out per solve before planning again

    @property
    def model_calls(self) -> int:
        """Model calls per replan: samples x iterations for sampling planners, else 1."""
        return int(self.params.get("samples", 1)) * int(self.params.get("iterations", 1))


@dataclass(frozen=True)
class ObjectiveSetting:
    """One objective-axis value: its cell, the options that differ from the cell's defaults
    (preset defaults, variant options and `objective_overrides` applied), and the resolved
    objective training runs."""

    name: str
    base: str
    options: dict[str, Any]
    objective: Objective


@dataclass(frozen=True)
class ResolvedKind:
    """A registered checkpoint kind's block, checked: the kind, the epochs it runs on, the
    resources of each job and the block's own keys (what `kind.jobs` resolves)."""

    kind: Any  # intact.kinds.CheckpointKind
    epochs: list[int]
    resources: Resources
    block: dict[str, Any]
    context: Any  # intact.kinds.KindContext


@dataclass(frozen=True)
class ResolvedMatrix:
    spec: MatrixSpec
    preset: Preset
    train: TrainConfig  # the preset's schedule with the matrix's overrides
    train_overrides: dict[str, Any]  # the overrides that differ from the preset
    data: dict[str, DataConfig]  # per task, as its datasets are generated (`data.episodes`)
    objectives: dict[str, ObjectiveSetting]  # every objective on the axis
    planners: dict[str, PlannerSetting]  # every planner setting, in matrix order
    epochs: list[int]  # the epochs evaluated
    multitask: bool
    kinds: dict[str, ResolvedKind] = field(default_factory=dict)  # by kind name


Fail = Callable[..., None]  # fail(path, problem, allowed="")

SEED_MAX = 2**32 - 1  # numpy's and torch's seeds are unsigned 32-bit


def seed_range(
    path: tuple[str | int, ...], seeds: list[int], fail: Fail, item: bool = True
) -> None:
    for i, s in enumerate(seeds):
        if not 0 <= s <= SEED_MAX:
            fail(path + ((i,) if item else ()), f"seed {s} is out of range", f"0 to {SEED_MAX}")


# What each training override may hold. The types are `intact.train.TrainConfig`'s; the
# ranges and choices are what its loop accepts (lr_factor's schedules, the autocast
# precisions): a wrong value is refused here, before a job fails on it or, worse, runs.
_POSITIVE_INT = ("epochs", "batch_size", "window_stride", "sigreg_projections", "log_every",
                 "diag_windows", "max_steps_per_epoch")  # fmt: skip
_CHOICES = {"schedule": ("cosine", "constant"), "precision": ("fp32", "bf16")}


def check_train_overrides(overrides: dict[str, Any], fail: Fail) -> None:
    """Types, ranges and choices of `train.overrides` (unknown keys are TrainConfig's)."""
    from dataclasses import fields

    from intact.train import TrainConfig

    types = {f.name: str(f.type) for f in fields(TrainConfig)}
    for key, v in overrides.items():
        path = ("train", "overrides", key)
        kind = types.get(key)
        if kind is None:
            continue  # TrainConfig.from_dict names the allowed keys
        if v is None and "None" not in kind:
            fail(path, "may not be null", kind)
            continue
        if v is None:
            continue
        if kind.startswith("int") and (isinstance(v, bool) or not isinstance(v, int)):
            fail(path, f"expected an integer, got {v!r}", "an integer")
        elif kind == "float" and (isinstance(v, bool) or not isinstance(v, int | float)):
            fail(path, f"expected a number, got {v!r}", "a number")
        elif kind == "bool" and not isinstance(v, bool):
            fail(path, f"expected true or false, got {v!r}", "true, false")
        elif kind == "str" and not isinstance(v, str):
            fail(path, f"expected a string, got {v!r}", ", ".join(_CHOICES.get(key, ())))
        elif key in _CHOICES and v not in _CHOICES[key]:
            fail(path, f"unknown {key} {v!r}", ", ".join(_CHOICES[key]))
        elif key in _POSITIVE_INT and v < 1:
            fail(path, f"must be >= 1, got {v}", ">= 1")
        elif key == "frames" and v < 2:
            fail(path, f"a window needs at least 2 frames, got {v}", ">= 2")
        elif key in ("lr", "grad_clip") and not v > 0:
            fail(path, f"must be > 0, got {v}", "> 0")
        elif key == "weight_decay" and v < 0:
            fail(path, f"must be >= 0, got {v}", ">= 0")
        elif key == "warmup_frac" and not 0 <= v < 1:
            fail(path, f"must be in [0, 1), got {v}", "0 <= warmup_frac < 1")


class _Problems:
    """Collects every problem of one matrix (file, line, key) before any is raised."""

    def __init__(self, file: str, lines: Lines | None, origins: Origins | None) -> None:
        self.file, self.lines, self.origins = file, lines or {}, origins or {}
        self.found: list[MatrixError] = []

    def fail(self, path: tuple[str | int, ...], problem: str, allowed: str = "") -> None:
        self.found.append(problem_at(self.file, self.lines, self.origins, path, problem, allowed))

    def names(self, path: tuple[str | int, ...], values: list[Any], registry: Any) -> None:
        """Each value once, and (when `registry` is given) one of its names."""
        seen: set[Any] = set()
        for i, v in enumerate(values):
            if v in seen:
                self.fail(path + (i,), f"duplicate value {v!r}")
            seen.add(v)
            if registry is not None and v not in registry:
                what = "unknown name" if isinstance(v, str) else "value not allowed"
                self.fail(path + (i,), f"{what} {v!r}", ", ".join(map(str, sorted(registry))))


def resolve(
    spec: MatrixSpec,
    file: str = "<matrix>",
    lines: Lines | None = None,
    origins: Origins | None = None,
) -> ResolvedMatrix:
    """Validates the matrix against the registries and resolves every name once; raises
    `MatrixError` naming the file, line and key of every problem found (checks that need
    a name that failed to resolve are skipped)."""
    from intact.presets import PRESETS
    from intact.tasks import TASKS
    from intact.train import TrainConfig

    ck = _Problems(file, lines, origins)
    ck.names(("tasks",), spec.tasks, TASKS)
    ck.names(("train", "axes", "seed"), spec.train.axes.seed, None)
    seed_range(("train", "axes", "seed"), spec.train.axes.seed, ck.fail)
    seed_range(("data", "seed"), [spec.data.seed], ck.fail, item=False)
    if spec.train.preset not in PRESETS:
        allowed = ", ".join(sorted(PRESETS))
        ck.fail(("train", "preset"), f"unknown preset {spec.train.preset!r}", allowed)
        raise_all(ck.found)  # everything below rests on the preset
    preset = PRESETS[spec.train.preset]
    check_train_overrides(spec.train.overrides, ck.fail)
    try:
        train = TrainConfig.from_dict({**preset.train.to_dict(), **spec.train.overrides})
    except (TypeError, ValueError) as exc:
        ck.fail(("train", "overrides"), str(exc))
        train = preset.train
    objectives = _objectives(spec, preset, ck)
    epochs = _epochs(spec, train, ck)
    planners = _planners(spec, ck)
    _evaluation(spec, preset, ck)
    _zips(spec, epochs, ck)
    _rules(spec, ck)
    multitask = spec.train.multitask if spec.train.multitask is not None else preset.multitask
    kinds = _kinds(spec, preset.name, train.epochs, bool(multitask), ck)
    raise_all(ck.found)
    data = {t: preset.data_for(t) for t in spec.tasks}
    if spec.data.episodes is not None:
        data = {t: replace(d, episodes=spec.data.episodes) for t, d in data.items()}
    return ResolvedMatrix(
        spec=spec,
        preset=preset,
        train=train,
        train_overrides=non_default(dict(spec.train.overrides), preset.train.to_dict()),
        data=data,
        objectives=objectives,
        planners=planners,
        epochs=epochs,
        multitask=bool(multitask),
        kinds=kinds,
    )


def _kinds(
    spec: MatrixSpec, preset: str, trained: int, multitask: bool, ck: _Problems
) -> dict[str, ResolvedKind]:
    """Every registered checkpoint kind's block: its epochs and resources checked here, the
    rest by the kind (`intact.kinds`), each problem at its own key."""
    from intact.kinds import COMMON_KEYS, KindContext, by_key

    registered = by_key()
    ctx = KindContext(
        preset=preset,
        tasks=tuple(spec.tasks),
        epochs=trained,
        objectives=tuple(spec.train.axes.objective),
        multitask=multitask,
    )
    out: dict[str, ResolvedKind] = {}
    for key, block in spec.checkpoint_kinds.items():
        kind = registered.get(key)
        if kind is None:
            ck.fail((key,), "unknown key", ", ".join(sorted(registered)))
            continue
        found = len(ck.found)
        epochs = named_epochs((key, "epochs"), block.get("epochs", "last"), trained, ck)
        try:
            resources = Resources.model_validate(block.get("resources", {}))
        except ValueError as exc:
            ck.fail((key, "resources"), str(exc).splitlines()[0], "cpus > 0, gpus >= 0")
            resources = Resources()
        own = {k: v for k, v in block.items() if k not in COMMON_KEYS}

        def fail(
            path: tuple[str | int, ...], problem: str, allowed: str = "", key: str = key
        ) -> None:
            ck.fail((key, *path), problem, allowed)

        kind.validate(own, ctx, fail)
        if len(ck.found) == found:
            out[kind.name] = ResolvedKind(kind, epochs, resources, own, ctx)
    return out


def _objectives(spec: MatrixSpec, preset: Preset, ck: _Problems) -> dict[str, ObjectiveSetting]:
    """Every objective on the axis as cell + options + resolved objective: the cells,
    the named variants and `objective_overrides`, checked."""
    from intact.objectives import CELLS, resolve_objective

    variants = spec.train.variants
    for name, variant in variants.items():
        path = ("train", "variants", name)
        if name in CELLS:
            ck.fail(path, f"a variant may not reuse the cell name {name!r}")
        base = variant.get("base")
        if base is None:
            ck.fail(path, "a variant needs a 'base' cell", ", ".join(sorted(CELLS)))
        elif base not in CELLS:
            ck.fail(path + ("base",), f"unknown cell {base!r}", ", ".join(sorted(CELLS)))
    broken = {n for n, v in variants.items() if n in CELLS or v.get("base") not in CELLS}
    known = {**CELLS, **{n: v for n, v in variants.items() if n not in broken}}
    axis = spec.train.axes.objective
    ck.names(("train", "axes", "objective"), [o for o in axis if o not in broken], known)
    for obj in spec.train.objective_overrides:
        if obj not in known:
            allowed = ", ".join(sorted(known))
            ck.fail(("train", "objective_overrides", obj), "unknown objective", allowed)

    def options_of(name: str) -> tuple[str, dict[str, Any]]:
        """(cell, options): the preset's objective defaults, then the variant's options,
        then `objective_overrides`."""
        variant = dict(variants.get(name, {}))
        base = str(variant.pop("base", name))
        options = {**preset.objective_defaults, **variant}
        return base, {**options, **spec.train.objective_overrides.get(name, {})}

    invalid: set[str] = set()
    for obj in known:
        base, options = options_of(obj)
        path = ("train", "variants" if obj in variants else "objective_overrides", obj)
        try:
            resolve_objective(base, obj, options)
        except (TypeError, ValueError) as exc:
            ck.fail(path, str(exc))
            invalid.add(obj)
    objectives: dict[str, ObjectiveSetting] = {}
    trains_the_same: dict[str, str] = {}
    for i, obj in enumerate(axis):
        if obj not in known or obj in invalid or obj in objectives:
            continue  # reported above
        base, options = options_of(obj)
        key = repr(sorted(resolve_objective(base, base, options).to_dict().items()))
        if key in trains_the_same:
            ck.fail(
                ("train", "axes", "objective", i),
                f"{obj!r} trains exactly what {trains_the_same[key]!r} trains (same cell and "
                "options)",
            )
        trains_the_same[key] = obj
        options_changed = non_default(options, CELLS[base].to_dict())
        objective = resolve_objective(base, obj, options)
        objectives[obj] = ObjectiveSetting(obj, base, options_changed, objective)
    return objectives


def _epochs(spec: MatrixSpec, train: TrainConfig, ck: _Problems) -> list[int]:
    """The epochs evaluated: the last, all, or a list of trained ones."""
    return named_epochs(("eval", "epochs"), spec.eval.epochs, train.epochs, ck)


def named_epochs(path: tuple[str | int, ...], value: Any, trained: int, ck: _Problems) -> list[int]:
    """The epochs a block names (`eval.epochs`, a checkpoint kind's `epochs`): `last`, `all`,
    or a list of trained epochs, each once; sorted."""
    if value == "last":
        return [trained]
    if value == "all":
        return list(range(1, trained + 1))
    if not isinstance(value, list) or not value:
        ck.fail(path, f"expected last, all or a list of epochs, got {value!r}", "last, all, [1, 2]")
        return []
    good: list[int] = []
    for i, e in enumerate(value):
        if isinstance(e, bool) or not isinstance(e, int):
            ck.fail((*path, i), f"expected an epoch number, got {e!r}", f"1 to {trained}")
        elif e in good:
            ck.fail((*path, i), f"duplicate value {e!r}")
        elif not 1 <= e <= trained:
            ck.fail((*path, i), f"epoch {e} is never trained", f"1 to {trained}")
        else:
            good.append(e)
    return sorted(good)


def _planners(spec: MatrixSpec, ck: _Problems) -> dict[str, PlannerSetting]:
    """Every planner setting as name + class + full parameters (and the non-default ones)."""
    from intact.planners import CLASS_KEY, PLANNERS, make_planner, resolve_setting

    planners: dict[str, PlannerSetting] = {}
    for name, entry in spec.eval.planners.items():
        cls_name = entry.get(CLASS_KEY, name)
        if cls_name not in PLANNERS:
            path = ("eval", "planners", name) + ((CLASS_KEY,) if CLASS_KEY in entry else ())
            ck.fail(path, f"unknown planner {cls_name!r}", ", ".join(sorted(PLANNERS)))
            continue
        try:
            cls_name, params = resolve_setting(name, entry)
            planner = make_planner(cls_name, **params)
            full = planner.params()
        except ValueError as exc:
            ck.fail(("eval", "planners", name), str(exc))
            continue
        defaults = make_planner(cls_name).params()
        execute = int(getattr(planner, "execute_blocks", 1))
        planners[name] = PlannerSetting(name, cls_name, full, non_default(full, defaults), execute)
    return planners


def _evaluation(spec: MatrixSpec, preset: Preset, ck: _Problems) -> None:
    """Evaluation seeds, episodes, history and protocols against the preset and tasks."""
    from intact.data.collect import OFFICIAL_EVAL_SEEDS
    from intact.evaluation import EVALUATOR_VERSIONS
    from intact.tasks import TASKS

    ck.names(("eval", "eval_seed"), spec.eval.eval_seed, {s: s for s in OFFICIAL_EVAL_SEEDS})
    pairs = preset.data.pairs_per_seed
    if spec.eval.episodes > pairs:
        ck.fail(
            ("eval", "episodes"),
            f"{spec.eval.episodes} episodes but preset {preset.name!r} datasets hold "
            f"{pairs} pairs per evaluation seed",
            f"1 to {pairs}",
        )
    most = preset.model.history
    if spec.eval.history is not None and spec.eval.history > most:
        ck.fail(
            ("eval", "history"),
            f"history {spec.eval.history} exceeds preset {preset.name!r}'s model history {most}",
            f"1 to {most}",
        )
    ck.names(("eval", "protocol"), spec.eval.protocol, EVALUATOR_VERSIONS)
    ck.names(("eval", "pair_source"), list(spec.eval.pair_source), None)
    for t in (t for t in spec.tasks if t in TASKS):
        supported = getattr(TASKS[t], "PROTOCOLS", ("official",))
        for i, protocol in enumerate(spec.eval.protocol):
            if protocol in EVALUATOR_VERSIONS and protocol not in supported:
                ck.fail(
                    ("eval", "protocol", i),
                    f"task {t!r} has no {protocol!r} evaluator",
                    ", ".join(supported),
                )


def _rules(spec: MatrixSpec, ck: _Problems) -> None:
    """`except` / `only`: each rule names axes and values that exist."""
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
                ck.fail(("eval", kind, i), "an empty rule would match every combination")
                continue
            for axis, value in rule.items():
                path = ("eval", kind, i, axis)
                if axis not in AXES:
                    ck.fail(path, f"no axis named {axis!r}", ", ".join(AXES))
                    continue
                if axis == "epoch" and not axis_values["epoch"]:
                    continue  # epochs resolved from the preset ('last'/'all'): any value may match
                for v in value if isinstance(value, list) else [value]:
                    if v not in axis_values[axis]:
                        ck.fail(
                            path,
                            f"value {v!r} is not on the {axis} axis",
                            ", ".join(map(str, axis_values[axis])),
                        )


def _zips(spec: MatrixSpec, epochs: list[int], ck: _Problems) -> None:
    """Each zipped group: two axes or more, each in one group only, of equal lengths."""
    lengths = {
        "seed": len(spec.train.axes.seed),
        "objective": len(spec.train.axes.objective),
        "epoch": len(epochs),
        "planner": len(spec.eval.planners),
        "protocol": len(spec.eval.protocol),
        "pair_source": len(spec.eval.pair_source),
        "eval_seed": len(spec.eval.eval_seed),
    }
    for block, groups in (("train", spec.train.axes.zip), ("eval", spec.eval.zip)):
        base = ("train", "axes", "zip") if block == "train" else ("eval", "zip")
        seen: set[str] = set()
        for i, group in enumerate(groups):
            path = (*base, i)
            if len(set(group)) < 2:
                ck.fail(path, f"a zip names two axes or more, got {group}")
                continue
            if again := seen & set(group):
                ck.fail(path, f"axis {sorted(again)[0]!r} is in two zip groups")
            seen |= set(group)
            sizes = {a: lengths[a] for a in group}
            if len(set(sizes.values())) > 1:
                shown = ", ".join(f"{a} has {n}" for a, n in sizes.items())
                ck.fail(path, f"zipped axes need as many values each: {shown}")
