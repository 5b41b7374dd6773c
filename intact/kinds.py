"""Job kinds that run on a training checkpoint, as the orchestrator sees them: one object per
kind, registered here, and nothing else to edit to add one.

Dataset, training and evaluation are the built-in kinds (`intact.builtin_kinds`); a kind
registered here (a mechanism analysis, a probe, a test's toy) fans out from every checkpoint
a matrix names beside the evaluations. A matrix declares its jobs under the kind's `key`:

    analyze:
      epochs: last            # last | all | [1, 3]: the checkpoints it runs on (default last)
      resources: {cpus: 1}    # per job (default one CPU)
      ...                     # the kind's own keys, checked by `validate`

For each such block the kind:

* `validate(block, ctx, fail)`: checks its own keys against the matrix's resolved values,
  calling `fail(path, problem, allowed)` once per problem (paths inside the block);
* `jobs(block, ctx, task)`: resolves the block to canonical configs, one `KindJob` per job
  of one checkpoint of `task` (defaults filled: nothing is looked up later); a config is what
  the job's id hashes with the checkpoint's SHA-256 and the kind's code identity;
* `run(config, checkpoint=, dataset_dir=, threads=, device=)`: computes the job's rows from
  the checkpoint and its task's dataset (one Parquet file per job in the store); a kind with
  `cross_task` set also gets `peer_dirs`, every dataset the checkpoint's cell trained on by
  task (its own included), for measurements across a shared encoder's tasks;
* `summarize(rows)`: the numbers tracking records for a job;
* `core_s(config, ctx)`: its estimated cost in core-seconds (None where not measured).

A kind's code identity is the import closure of its `code` modules (`intact.provenance`),
with its task's env package when `task_code` is set: an edit there re-runs its jobs and no
other kind's.

This module is an interface module: it changes no artefact (`INTERFACE_MODULES`)."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

Path_ = tuple[str | int, ...]
Fail = Callable[..., None]  # fail(path, problem, allowed="")


def each_once(fail: Fail, path: Path_, values: list[Any], registry: Any) -> None:
    """Each value once, and (when `registry` is given) one of its names: one problem per
    offending item, at its own index."""
    seen: set[Any] = set()
    for i, v in enumerate(values):
        if v in seen:
            fail(path + (i,), f"duplicate value {v!r}")
        seen.add(v)
        if registry is not None and v not in registry:
            what = "unknown name" if isinstance(v, str) else "value not allowed"
            fail(path + (i,), f"{what} {v!r}", ", ".join(map(str, sorted(registry))))


@dataclass(frozen=True)
class KindContext:
    """The resolved values of a matrix block a kind may check and resolve against."""

    preset: str
    tasks: tuple[str, ...]
    epochs: int  # epochs each cell trains
    objectives: tuple[str, ...]
    multitask: bool
    # Set when the graph resolves the jobs of one cell: whether its objective trains an
    # INTACT Predictor (LeWM does not), so a kind can leave out what such a cell cannot give.
    has_actor: bool | None = None


@dataclass(frozen=True)
class KindJob:
    """One job of a checkpoint kind on one checkpoint: its canonical config (hashed into the
    id), the axes its rows and the status are labelled with, and a cost to order by."""

    config: dict[str, Any]
    axes: dict[str, Any] = field(default_factory=dict)
    cost: int = 1


class CheckpointKind:
    """The base of a kind that runs on checkpoints; see the module docstring."""

    name: ClassVar[str]  # the job kind: id prefix, store folder, status row
    key: ClassVar[str]  # the matrix key declaring its jobs
    code: ClassVar[tuple[str, ...]] = ()  # intact modules its results rest on
    task_code: ClassVar[bool] = False  # whether it also runs its task's env
    cross_task: ClassVar[bool] = False  # whether `run` also reads the cell's other datasets

    def validate(self, block: dict[str, Any], ctx: KindContext, fail: Fail) -> None:
        """Unknown keys are refused unless a kind says otherwise."""
        for key in block:
            fail((key,), "unknown key", "epochs, resources")

    def jobs(self, block: dict[str, Any], ctx: KindContext, task: str) -> list[KindJob]:
        raise NotImplementedError

    def run(
        self,
        config: dict[str, Any],
        *,
        checkpoint: str,
        dataset_dir: str,
        threads: int,
        device: str,
    ) -> list[dict[str, Any]]:
        raise NotImplementedError

    def summarize(self, rows: list[dict[str, Any]]) -> dict[str, float]:
        return {"rows": float(len(rows))}

    def core_s(self, config: dict[str, Any], ctx: KindContext) -> float | None:
        """Core-seconds of one job, None where not measured (`intact plan` says so)."""
        return None


# Keys every checkpoint kind's block has, read by the orchestrator (not passed to the kind).
COMMON_KEYS: tuple[str, ...] = ("epochs", "resources")
# Matrix keys no kind may take (the matrix's own).
RESERVED_KEYS: tuple[str, ...] = (
    "name", "store", "tables", "executor", "tracking", "tasks", "data", "train", "eval",
    "blocks", "include", "search",
)  # fmt: skip

# The modules of the kinds the science ships: each registers its kind when imported.
SHIPPED: tuple[str, ...] = ("intact.analysis.kind",)


class _Registry(dict[str, CheckpointKind]):
    """Name -> kind. The shipped kinds' modules are imported on the first read, not when
    this module is: they import this one (for `register`) and the models, so importing the
    interface neither closes a cycle nor loads torch. A Ray worker unpickling a kind
    imports its module first, which registers it; reading the registry then adds the
    rest."""

    def __init__(self) -> None:
        super().__init__()
        self.loaded = False

    def load(self) -> None:
        if not self.loaded:
            self.loaded = True
            for module in SHIPPED:
                importlib.import_module(module)

    def __getitem__(self, name: str) -> CheckpointKind:
        self.load()
        return super().__getitem__(name)

    def __contains__(self, name: object) -> bool:
        self.load()
        return super().__contains__(name)

    def __iter__(self) -> Iterator[str]:
        self.load()
        return super().__iter__()

    def __len__(self) -> int:
        self.load()
        return super().__len__()

    def get(self, name: str, default: Any = None) -> Any:  # type: ignore[override]
        self.load()
        return super().get(name, default)

    def keys(self) -> Any:
        self.load()
        return super().keys()

    def values(self) -> Any:
        self.load()
        return super().values()

    def items(self) -> Any:
        self.load()
        return super().items()


CHECKPOINT_KINDS: dict[str, CheckpointKind] = _Registry()


def register(kind: CheckpointKind) -> CheckpointKind:
    """Adds a kind (by its `name`); a clash of names or matrix keys is an error, so two kinds
    never share a store folder or a matrix key."""
    if kind.name in ("dataset", "train", "evaluate") or kind.name in CHECKPOINT_KINDS:
        raise ValueError(f"a job kind named {kind.name!r} exists already")
    if kind.key in RESERVED_KEYS or any(k.key == kind.key for k in CHECKPOINT_KINDS.values()):
        raise ValueError(f"matrix key {kind.key!r} is taken")
    CHECKPOINT_KINDS[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    """Removes a kind (tests register toys and take them away again)."""
    CHECKPOINT_KINDS.pop(name, None)


def by_key() -> dict[str, CheckpointKind]:
    """Matrix key -> kind."""
    return {k.key: k for k in CHECKPOINT_KINDS.values()}
