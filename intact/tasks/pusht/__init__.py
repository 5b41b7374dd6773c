"""PushT, one folder: `sim` (dynamics, predicates, renderer), `env` (`PushTEnv`), `expert`
(the scripted data policy) and `source` (its data source for `intact.data.collect`).

The package namespace is the simulator's plus the env class, so `intact.tasks.pusht.success`,
`.render_state`, `.HOLDS`, `.PROTOCOLS` and `.PushTEnv` name what they always named; `expert` and
`source` are imported only when asked for (see `intact.tasks.REGISTRY`)."""

from intact.tasks.pusht.env import PushTEnv as PushTEnv
from intact.tasks.pusht.sim import *  # noqa: F403 - the simulator's public names are the task's
