"""The language of a `search:` block: its dimensions and the checks that hold it to the
rest of the matrix (what each dimension sets must exist; the objective's planner and
protocol are the matrix's; the confirmation's seeds are fresh). Resolution calls `check`;
the search driver (`orchestrator.search`) turns the dimensions into Optuna suggestions."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from intact.builtin_kinds import EVALUATE, TRAIN
from orchestrator.matrix.spec import MatrixSpec, SearchDim, SearchSpec

TARGETS = ("objective", "train", "planner")
VARIANT = "objective.variant"  # a categorical over named variants (or cells)
Fail = Callable[..., None]


# -- the space ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Dim:
    """A search dimension: its name in the space, what it sets (an objective option, a
    training override, or a planner setting's parameter) and its range."""

    name: str
    target: str  # objective | variant | train | planner
    key: str  # the option, override or parameter
    setting: str  # the planner setting, for a planner parameter
    spec: SearchDim

    def values(self) -> list[Any] | None:
        """The values a grid visits, if it can."""
        return list(self.spec.grid or self.spec.categorical or []) or None


def dims(search: SearchSpec) -> list[Dim]:
    out = []
    for name, d in search.space.items():
        parts = name.split(".")
        if name == VARIANT:
            out.append(Dim(name, "variant", "", "", d))
        elif parts[0] == "planner" and len(parts) == 3:
            out.append(Dim(name, "planner", parts[2], parts[1], d))
        else:
            out.append(Dim(name, parts[0], ".".join(parts[1:]), "", d))
    return out


def check(spec: MatrixSpec, planners: dict[str, Any], epochs: int, fail: Fail) -> None:
    """The search block against the rest of the matrix: every dimension names something the
    matrix has, with one well-formed range; the objective's planner is a setting; the
    confirmation's seeds are fresh."""
    search = spec.search
    if search is None:
        return
    objective_keys = {f for f in _objective_fields() if f != "name"}
    train_keys = set(TRAIN.override_keys())
    variants = set(spec.train.variants) | set(TRAIN.cells())
    for d in dims(search):
        path = ("search", "space", d.name)
        kinds = [k for k in (d.spec.float_, d.spec.int_, d.spec.categorical) if k is not None]
        if len(kinds) != 1:
            fail(path, "give exactly one of float: [low, high], int: [low, high], categorical")
            continue
        rng = d.spec.float_ or d.spec.int_
        if rng is not None and not rng[0] < rng[1]:
            fail(path, f"empty range {list(rng)}", "low < high")
        if rng is not None and d.spec.log and rng[0] <= 0:
            fail(path, "a log range must be positive", "0 < low < high")
        if d.spec.categorical is not None and (d.spec.log or d.spec.step or d.spec.grid):
            fail(path, "log, step and grid are for ranges", "categorical alone")
        if d.spec.grid is not None and rng is not None:
            outside = [v for v in d.spec.grid if not (isinstance(v, int | float)
                                                     and rng[0] <= v <= rng[1])]  # fmt: skip
            if outside:
                fail(path + ("grid",), f"values outside the range: {outside}", f"{list(rng)}")
        if d.target == "variant":
            if d.spec.categorical is None:
                fail(path, "the variant is categorical", "categorical: [names]")
            else:
                bad = [v for v in d.spec.categorical if v not in variants]
                if bad:
                    fail(path, f"unknown variants {bad}", ", ".join(sorted(variants)))
        elif d.target == "objective":
            if d.key not in objective_keys:
                fail(path, f"unknown objective option {d.key!r}", ", ".join(sorted(objective_keys)))
        elif d.target == "train":
            if d.key not in train_keys:
                fail(path, f"unknown training override {d.key!r}", ", ".join(sorted(train_keys)))
        elif d.target == "planner":
            if d.setting not in planners:
                fail(path, f"no planner setting {d.setting!r}", ", ".join(planners))
            else:
                known = _planner_params(planners[d.setting].cls)
                if d.key not in known:
                    fail(path, f"unknown parameter {d.key!r} of {planners[d.setting].cls}",
                         ", ".join(known))  # fmt: skip
        else:
            fail(path, "names what it sets as objective.<option>, train.<override>, "
                 "planner.<setting>.<parameter> or objective.variant")  # fmt: skip
    if search.sampler.name == "grid":
        for d in dims(search):
            if d.values() is None:
                fail(("search", "space", d.name), "a grid visits listed values",
                     "categorical: [...] or grid: [...]")  # fmt: skip
    if search.objective.planner not in planners:
        fail(("search", "objective", "planner"), f"no planner setting {search.objective.planner!r}",
             ", ".join(planners))  # fmt: skip
    if search.objective.protocol not in spec.eval.protocol:
        fail(("search", "objective", "protocol"), f"not a protocol of eval: "
             f"{search.objective.protocol!r}", ", ".join(spec.eval.protocol))  # fmt: skip
    epoch = search.objective.epoch
    if isinstance(epoch, int) and not 1 <= epoch <= epochs:
        fail(("search", "objective", "epoch"), f"epoch {epoch} is never trained",
             f"1 to {epochs}, or last")  # fmt: skip
    # selection never sees a test pair or a training episode: every trial trains on the
    # train split and is scored on validation pairs, the confirmation reports test pairs
    if spec.train.split != "train" and "split" in spec.train.model_fields_set:
        fail(("train", "split"), "a search's trials and confirmation train on the train "
             "split (validation and test episodes held out)", "train, or leave it out")  # fmt: skip
    if "pair_source" in spec.eval.model_fields_set:
        fail(("eval", "pair_source"), "a search scores its trials on validation pairs and "
             "confirms on test pairs; the matrix does not choose them", "leave it out")  # fmt: skip
    if len(spec.train.axes.objective) != 1:
        fail(("train", "axes", "objective"), "a search trains one objective (its trials vary it)",
             "one cell or variant")  # fmt: skip
    fresh = set(search.confirm.seeds) & set(spec.train.axes.seed)
    if fresh:
        fail(("search", "confirm", "seeds"), f"seeds {sorted(fresh)} trained the search",
             "training seeds the search did not use")  # fmt: skip
    p = search.pruner
    if p is not None and p.name == "threshold" and p.lower is None and p.upper is None:
        fail(("search", "pruner"), "a threshold pruner needs lower or upper")


def _objective_fields() -> list[str]:
    from dataclasses import fields

    return [f.name for f in fields(TRAIN.objective_class())]


def _planner_params(cls: str) -> list[str]:
    klass = EVALUATE.planner_classes()[cls]
    return [p for p in inspect.signature(klass.__init__).parameters if p != "self"]
