"""Reacher, one folder: `sim` (dynamics, predicates, renderer), `env` (`ReacherEnv`), `expert`
(the scripted data policy) and `source` (its data source for `intact.data.collect`).

The package namespace is the simulator's plus the env class, so `intact.tasks.reacher.success`,
`.render_state`, `.HOLDS`, `.PROTOCOLS` and `.ReacherEnv` name what they always named; `expert` and
`source` are imported only when asked for (see `intact.tasks.REGISTRY`)."""

import torch  # noqa: F401 - before MuJoCo opens a GL context (the reverse crashed)

from intact.tasks.reacher.env import ReacherEnv as ReacherEnv
from intact.tasks.reacher.sim import *  # noqa: F403 - the simulator's public names are the task's
