"""OpenRoom, the task of the tutorial "Adding a task": a point agent in one walled room,
moving towards a target. `sim` (dynamics, predicates, renderer), `env` (`OpenRoomEnv`) and
`source` (its data source, with the expert inline)."""

from .env import OpenRoomEnv as OpenRoomEnv
from .sim import *  # noqa: F403 - the simulator's public names are the task's
