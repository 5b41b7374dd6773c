"""Tasks (simulated environments), one folder each, and the one registry of them.

`REGISTRY` maps the project's short task names to where each task's parts live: its
gymnasium id, its env class, its expert module and its data source. Nothing is imported until
it is used: the MuJoCo tasks load their simulator (and pick a GL backend) at import, which a
TwoRoom run or a matrix validation that never touches them should not pay for, and `import
intact` registers every id with gymnasium from these names alone. A MuJoCo task's package
imports torch before MuJoCo (the reverse order crashed on these machines).

`TASKS` (name -> env class) and `SOURCES` (name -> data source class) are lazy views of the
registry; `source_factory` builds the picklable factory the data generator spawns workers
with.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import partial
from types import ModuleType
from typing import TYPE_CHECKING, Any

import gymnasium

if TYPE_CHECKING:  # the generator's types; importing it here would load h5py with `intact`
    from intact.data.collect import DataSource, SourceFactory

# The evaluator's step budget per episode (`intact.data.collect.generate_dataset(budget=50)`,
# written into every manifest), the registered default episode length of every task.
EVAL_BUDGET = 50


@dataclass(frozen=True)
class Task:
    """Where one task's parts live, as names (importing them is left to first use)."""

    name: str
    env_id: str
    package: str
    env_class: str
    source_class: str
    max_episode_steps: int = EVAL_BUDGET

    @property
    def entry_point(self) -> str:
        """The gymnasium entry point, "module:Class"."""
        return f"{self.package}.env:{self.env_class}"

    def env(self) -> type:
        """The environment class (imports the task)."""
        return getattr(importlib.import_module(f"{self.package}.env"), self.env_class)

    def expert(self) -> ModuleType:
        """The expert module: the scripted policy, its rollouts and task sampling."""
        return importlib.import_module(f"{self.package}.expert")

    def source(self) -> type:
        """The data source class for `intact.data.collect`."""
        return getattr(importlib.import_module(f"{self.package}.source"), self.source_class)


REGISTRY: dict[str, Task] = {
    t.name: t
    for t in (
        Task("tworoom", "intact/TwoRoom-v0", "intact.tasks.tworoom", "TwoRoomEnv", "TwoRoomSource"),
        Task("pusht", "intact/PushT-v0", "intact.tasks.pusht", "PushTEnv", "PushTSource"),
        Task("reacher", "intact/Reacher-v0", "intact.tasks.reacher", "ReacherEnv", "ReacherSource"),
        Task("cube", "intact/Cube-v0", "intact.tasks.cube", "CubeEnv", "CubeSource"),
    )
}
TWOROOM_ID = REGISTRY["tworoom"].env_id


class _Lazy(Mapping[str, type]):
    """Name -> one of a task's classes, imported when it is first looked up."""

    def __init__(self, load: Callable[[Task], type]) -> None:
        self._load = load
        self._loaded: dict[str, type] = {}

    def __getitem__(self, name: str) -> type:
        if name not in REGISTRY:
            raise KeyError(name)
        if name not in self._loaded:
            self._loaded[name] = self._load(REGISTRY[name])
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(REGISTRY)

    def __len__(self) -> int:
        return len(REGISTRY)


TASKS: Mapping[str, type] = _Lazy(Task.env)
SOURCES: Mapping[str, type] = _Lazy(Task.source)


def source_factory(task: str, **kwargs: Any) -> SourceFactory:
    """A picklable factory of `task`'s data source; unknown names are a clear error."""
    try:
        cls = SOURCES[task]
    except KeyError:
        raise ValueError(f"no data source for task {task!r}; allowed: {sorted(SOURCES)}") from None
    return partial(cls, **kwargs)


def make_source(task: str, **kwargs: Any) -> DataSource:
    """`task`'s data source, built here."""
    return source_factory(task, **kwargs)()


def register_all() -> None:
    """Register every task with gymnasium (by entry-point name: nothing is imported); safe to
    call any number of times."""
    for t in REGISTRY.values():
        if t.env_id not in gymnasium.registry:
            gymnasium.register(
                id=t.env_id, entry_point=t.entry_point, max_episode_steps=t.max_episode_steps
            )


register_all()

__all__ = [
    "EVAL_BUDGET",
    "REGISTRY",
    "SOURCES",
    "TASKS",
    "TWOROOM_ID",
    "Task",
    "make_source",
    "register_all",
    "source_factory",
]
