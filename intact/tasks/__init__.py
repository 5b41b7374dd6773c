"""Tasks (simulated environments). Importing this package registers them with gymnasium.

`TASKS` maps the project's short task names to their environment classes, so that configs can
name a task without knowing its module. Task modules are imported on first use: the MuJoCo
tasks load their simulator (and pick a GL backend) at import, which a TwoRoom run or a
matrix validation that never touches them should not pay for.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping

import gymnasium

# short name -> (gymnasium id, "module:Class")
REGISTRY: dict[str, tuple[str, str]] = {
    "tworoom": ("intact/TwoRoom-v0", "intact.tasks.tworoom:TwoRoomEnv"),
    "pusht": ("intact/PushT-v0", "intact.tasks.pusht:PushTEnv"),
    "reacher": ("intact/Reacher-v0", "intact.tasks.reacher:ReacherEnv"),
    "cube": ("intact/Cube-v0", "intact.tasks.cube:CubeEnv"),
}
TWOROOM_ID = REGISTRY["tworoom"][0]


class _LazyTasks(Mapping[str, type]):
    """Name -> environment class, importing a task's module when it is first looked up."""

    def __init__(self) -> None:
        self._loaded: dict[str, type] = {}

    def __getitem__(self, name: str) -> type:
        if name not in REGISTRY:
            raise KeyError(name)
        if name not in self._loaded:
            if name != "tworoom":
                import torch  # noqa: F401 - before any MuJoCo GL context (the reverse crashed)
            module, cls = REGISTRY[name][1].split(":")
            self._loaded[name] = getattr(importlib.import_module(module), cls)
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter(REGISTRY)

    def __len__(self) -> int:
        return len(REGISTRY)


TASKS: Mapping[str, type] = _LazyTasks()


def register_all() -> None:
    """Register every task with gymnasium; safe to call any number of times."""
    for env_id, entry_point in REGISTRY.values():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


register_all()

__all__ = ["REGISTRY", "TASKS", "TWOROOM_ID", "register_all"]
