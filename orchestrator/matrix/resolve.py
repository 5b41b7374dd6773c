"""Resolution, once per matrix: every name a matrix gives is resolved here, and only here.

`resolve(spec)` hands each job kind its part of the matrix (`intact.builtin_kinds`: the
dataset kind checks the tasks, the training kind the preset, overrides and objectives, the
evaluation kind the planners, seeds and protocols; a registered checkpoint kind its own
block) and checks what is the matrix's own (rules, zips, epochs). It returns a
`ResolvedMatrix`: the preset, the effective training configuration, each task's data
configuration, every objective as cell + options + the resolved `Objective`, every planner
setting as name + class + full parameters, and the epochs evaluated. Expansion, the
executors, status and the CLI read that object; none of them looks a name up again."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import intact.axes as axis_table
from intact.builtin_kinds import (
    DATASET,
    EVALUATE,
    TRAIN,
    ObjectiveSetting,
    PlannerSetting,
    Training,
)
from intact.kinds import COMMON_KEYS, KindContext, by_key, each_once
from orchestrator.matrix.search_space import check as check_search
from orchestrator.matrix.spec import (
    AXES,
    Lines,
    MatrixError,
    MatrixSpec,
    Origins,
    Resources,
    axis_values,
    problem_at,
    raise_all,
)

if TYPE_CHECKING:
    from intact.presets import DataConfig, Preset
    from intact.train_config import TrainConfig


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
    training: Training  # the training block as the training kind resolved it
    data: dict[str, DataConfig]  # per task, as its datasets are generated (`data.episodes`)
    planners: dict[str, PlannerSetting]  # every planner setting, in matrix order
    epochs: list[int]  # the epochs evaluated
    kinds: dict[str, ResolvedKind] = field(default_factory=dict)  # by kind name

    @property
    def preset(self) -> Preset:
        return self.training.preset

    @property
    def train(self) -> TrainConfig:
        """The preset's schedule with the matrix's overrides."""
        return self.training.train

    @property
    def train_overrides(self) -> dict[str, Any]:
        """The overrides that differ from the preset."""
        return self.training.train_overrides

    @property
    def objectives(self) -> dict[str, ObjectiveSetting]:
        """Every objective on the axis."""
        return self.training.objectives

    @property
    def multitask(self) -> bool:
        return self.training.multitask

    def values(self, name: str) -> list[Any]:
        """The resolved values of axis `name` (`intact.axes`): planner settings by name,
        the epochs evaluated, or the block's list (its default where it gives none)."""
        source = axis_table.axis(name).source
        if source == "planners":
            return list(self.planners)
        if source == "epochs":
            return list(self.epochs)
        return axis_values(self.spec, name)


Fail = Callable[..., None]  # fail(path, problem, allowed="")


class _Problems:
    """Collects every problem of one matrix (file, line, key) before any is raised."""

    def __init__(self, file: str, lines: Lines | None, origins: Origins | None) -> None:
        self.file, self.lines, self.origins = file, lines or {}, origins or {}
        self.found: list[MatrixError] = []

    def fail(self, path: tuple[str | int, ...], problem: str, allowed: str = "") -> None:
        self.found.append(problem_at(self.file, self.lines, self.origins, path, problem, allowed))

    def names(self, path: tuple[str | int, ...], values: list[Any], registry: Any) -> None:
        """Each value once, and (when `registry` is given) one of its names."""
        each_once(self.fail, path, values, registry)


def resolve(
    spec: MatrixSpec,
    file: str = "<matrix>",
    lines: Lines | None = None,
    origins: Origins | None = None,
) -> ResolvedMatrix:
    """Validates the matrix against the registries and resolves every name once; raises
    `MatrixError` naming the file, line and key of every problem found (checks that need
    a name that failed to resolve are skipped)."""
    ck = _Problems(file, lines, origins)
    DATASET.validate(spec.tasks, spec.data.seed, ck.fail)
    preset = TRAIN.preset(spec.train.preset, ck.fail)
    if preset is None:
        raise_all(ck.found)  # everything below rests on the preset
    assert preset is not None
    t = spec.train
    training: Training = TRAIN.resolve(
        preset,
        seeds=t.axes.seed,
        objectives=t.axes.objective,
        overrides=t.overrides,
        variants=t.variants,
        objective_overrides=t.objective_overrides,
        multitask=t.multitask,
        fail=ck.fail,
        model=t.model,
        split=t.split,
    )
    epochs = named_epochs(("eval", "epochs"), spec.eval.epochs, training.train.epochs, ck)
    planners = EVALUATE.planners(spec.eval.planners, ck.fail)
    values = {a.name: axis_values(spec, a.name) for a in axis_table.of_kind("evaluate")
              if a.source == "list"}  # fmt: skip
    EVALUATE.validate(preset, spec.tasks, values, episodes=spec.eval.episodes, fail=ck.fail)
    _held_out(spec, values, ck)
    _workers(spec, training.multitask, ck)
    if spec.search is not None:
        check_search(spec, planners, training.train.epochs, ck.fail)
    _decide(spec, values, planners, ck)
    _zips(spec, epochs, ck)
    _rules(spec, ck)
    kinds = _kinds(spec, preset.name, training.train.epochs, training.multitask, ck)
    raise_all(ck.found)
    return ResolvedMatrix(
        spec=spec,
        training=training,
        data=DATASET.resolve(preset, spec.tasks, spec.data.episodes),
        planners=planners,
        epochs=epochs,
        kinds=kinds,
    )


def _decide(spec: MatrixSpec, values: dict[str, list[Any]], planners: Any, ck: _Problems) -> None:
    """The `decide:` block against this block: its rungs hold each of the block's
    evaluation seeds once; each comparison names two different conditions on the same axes
    (the values are checked against every block at once: `decide_values`)."""
    d = spec.decide
    if d is None:
        return
    if spec.search is not None:
        ck.fail(("decide",), "a search matrix decides by its confirmation", "search or decide")
    seeds = [s for rung in d.rungs for s in rung]
    if any(not rung for rung in d.rungs):
        ck.fail(("decide", "rungs"), "a rung adds no evaluation seed", "non-empty rungs")
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        ck.fail(("decide", "rungs"), f"evaluation seeds {twice} in more than one rung",
                "each seed in one rung")  # fmt: skip
    missing = sorted(set(values.get("eval_seed", [])) - set(seeds))
    if missing:
        ck.fail(("decide", "rungs"), f"the matrix evaluates seeds {missing} that no rung holds",
                "every evaluation seed in a rung")  # fmt: skip
    if len(d.rungs) * len(d.train_rungs or [[]]) < 2:
        ck.fail(("decide",), "one rung is one look: nothing to stop early",
                "two rungs or more (rungs x train_rungs)")  # fmt: skip
    if d.train_rungs is not None:
        trained = [s for rung in d.train_rungs for s in rung]
        path = ("decide", "train_rungs")
        if any(not r for r in d.train_rungs) or len(set(trained)) != len(trained):
            ck.fail(path, "a training rung is empty or a seed is in two", "disjoint, non-empty")
        seeds_here = axis_values(spec, "seed")
        if sorted(set(seeds_here) - set(trained)):
            ck.fail(path, f"training seeds {sorted(set(seeds_here) - set(trained))} are in no "
                    "rung", "every training seed in a rung")  # fmt: skip
        if any("seed" in group for group in spec.train.axes.zip):
            ck.fail(path, "training seeds zipped with another axis cannot be rungs",
                    "an unzipped seed axis")  # fmt: skip
    for name, c in d.comparisons.items():
        path = ("decide", "comparisons", name)
        if set(c.a) != set(c.b):
            ck.fail(path, f"a names {sorted(c.a)}, b names {sorted(c.b)}", "the same axes")
            continue
        if c.a == c.b:
            ck.fail(path, "a and b are the same condition", "two different conditions")
        for side, cond in (("a", c.a), ("b", c.b)):
            for key in cond:
                if key not in DECIDE_AXES:
                    ck.fail((*path, side, key), "not an axis a comparison can hold",
                            ", ".join(DECIDE_AXES))  # fmt: skip


# What a decide: comparison may name: the design axes of a training cell and an evaluation,
# but the evaluation seed (the rungs are made of it) and the training seed (pooled over).
DECIDE_AXES: tuple[str, ...] = tuple(
    a.name for a in axis_table.AXES if a.name not in ("eval_seed", "seed")
)


def decide_values(blocks: list[ResolvedMatrix]) -> list[tuple[tuple[str | int, ...], str, str]]:
    """(path, problem, allowed) for every value a `decide:` comparison names that no block
    of the matrix has, and every rung seed no block evaluates."""
    d = blocks[0].spec.decide if blocks else None
    if d is None:
        return []
    have: dict[str, set[Any]] = {}
    for m in blocks:
        have.setdefault("task", set()).update(m.spec.tasks)
        have.setdefault("planner", set()).update(m.spec.eval.planners)
        for name in DECIDE_AXES:
            if name not in ("task", "planner"):
                try:
                    have.setdefault(name, set()).update(axis_values(m.spec, name))
                except (KeyError, ValueError, TypeError):
                    continue
    out: list[tuple[tuple[str | int, ...], str, str]] = []
    seeds = {s for m in blocks for s in axis_values(m.spec, "eval_seed")}
    idle = sorted({s for r in d.rungs for s in r} - seeds)
    if idle:
        out.append((("decide", "rungs"), f"seeds {idle} are evaluated by no block",
                    ", ".join(map(str, sorted(seeds)))))  # fmt: skip
    for name, c in d.comparisons.items():
        for side, cond in (("a", c.a), ("b", c.b)):
            for key, value in cond.items():
                allowed = have.get(key)
                if allowed and value not in allowed:
                    out.append((("decide", "comparisons", name, side, key),
                                f"{value!r} is not a value of the matrix",
                                ", ".join(map(str, sorted(allowed, key=str)))))  # fmt: skip
    return out


def _held_out(spec: MatrixSpec, values: dict[str, list[Any]], ck: _Problems) -> None:
    """Validation and test pairs lie in episodes held out from training: only cells trained
    on the train split may be scored on them (a cell trained on every episode has seen
    them, and a score there is a score on training data)."""
    held = [v for v in values["pair_source"] if v != "all"]
    if held and spec.train.split != "train":
        ck.fail(("eval", "pair_source"),
                f"pair_source {held[0]!r} needs cells trained without those episodes, and this "
                f"block's cells train on split {spec.train.split!r} (every episode)",
                "train.split: train, or pair_source: [all]")  # fmt: skip


def _workers(spec: MatrixSpec, multitask: bool, ck: _Problems) -> None:
    """More than one training worker: a task-per-rank group, so a multitask cell of at least
    as many tasks (a single-task cell has no task to give a second rank)."""
    n = spec.train.resources.workers
    path = ("train", "resources", "workers")
    if n > 1 and not multitask:
        ck.fail(path, f"{n} workers need a multitask cell (one task per worker)",
                "1, or train.multitask: true")  # fmt: skip
    elif n > len(spec.tasks):
        ck.fail(path, f"{n} workers for {len(spec.tasks)} tasks (one task per worker at most)",
                f"1 to {len(spec.tasks)}")  # fmt: skip


def _kinds(
    spec: MatrixSpec, preset: str, trained: int, multitask: bool, ck: _Problems
) -> dict[str, ResolvedKind]:
    """Every registered checkpoint kind's block: its epochs and resources checked here, the
    rest by the kind (`intact.kinds`), each problem at its own key."""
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


def rule_values(spec: MatrixSpec, name: str) -> list[Any]:
    """The values a rule may name on axis `name`: the block's own (planner settings by
    name; epochs only where listed, since `last`/`all` resolve from the preset)."""
    a = axis_table.axis(name)
    if a.source == "planners":
        return list(spec.eval.planners)
    if a.source == "epochs":
        return spec.eval.epochs if isinstance(spec.eval.epochs, list) else []
    return axis_values(spec, name)


def _rules(spec: MatrixSpec, ck: _Problems) -> None:
    """`except` / `only`: each rule names axes and values that exist."""
    for kind, rules in (("except", spec.eval.except_), ("only", spec.eval.only)):
        for i, rule in enumerate(rules):
            if not rule:
                ck.fail(("eval", kind, i), "an empty rule would match every combination")
                continue
            for name, value in rule.items():
                path = ("eval", kind, i, name)
                if name not in AXES:
                    ck.fail(path, f"no axis named {name!r}", ", ".join(AXES))
                    continue
                known = rule_values(spec, name)
                if axis_table.axis(name).source == "epochs" and not known:
                    continue  # epochs resolved from the preset ('last'/'all'): any value may match
                for v in value if isinstance(value, list) else [value]:
                    if v not in known:
                        ck.fail(
                            path,
                            f"value {v!r} is not on the {name} axis",
                            ", ".join(map(str, known)),
                        )


def _zips(spec: MatrixSpec, epochs: list[int], ck: _Problems) -> None:
    """Each zipped group: two axes or more, each in one group only, of equal lengths."""

    def length(name: str) -> int:
        source = axis_table.axis(name).source
        return len(epochs) if source == "epochs" else len(rule_values(spec, name))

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
            sizes = {a: length(a) for a in group}
            if len(set(sizes.values())) > 1:
                shown = ", ".join(f"{a} has {n}" for a, n in sizes.items())
                ck.fail(path, f"zipped axes need as many values each: {shown}")
