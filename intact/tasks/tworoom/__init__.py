"""TwoRoom, one folder: `sim` (dynamics, predicates, renderer), `env` (`TwoRoomEnv`), `expert`
(the scripted data policy) and `source` (its data source for `intact.data.collect`).

The package namespace is the simulator's plus the env class, so `intact.tasks.tworoom.success`,
`.render_state`, `.HOLDS`, `.PROTOCOLS` and `.TwoRoomEnv` name what they always named; `expert` and
`source` are imported only when asked for (see `intact.tasks.REGISTRY`)."""

from intact.tasks.tworoom.env import TwoRoomEnv as TwoRoomEnv
from intact.tasks.tworoom.sim import *  # noqa: F403 - the simulator's public names are the task's
