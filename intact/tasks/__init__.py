"""Tasks (simulated environments). Importing this package registers them with gymnasium.

`TASKS` maps the project's short task names to their environment classes, so that configs can
name a task without knowing its module."""

from __future__ import annotations

import gymnasium

from intact.tasks.tworoom import TwoRoomEnv

TWOROOM_ID = "intact/TwoRoom-v0"

TASKS: dict[str, type[gymnasium.Env]] = {"tworoom": TwoRoomEnv}


def register_all() -> None:
    """Register every task with gymnasium; safe to call any number of times."""
    if TWOROOM_ID not in gymnasium.registry:
        gymnasium.register(id=TWOROOM_ID, entry_point="intact.tasks.tworoom:TwoRoomEnv")


register_all()

__all__ = ["TASKS", "TWOROOM_ID", "TwoRoomEnv", "register_all"]
