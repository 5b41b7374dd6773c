"""Cube, one folder: `sim` (dynamics, predicates, renderer), `env` (`CubeEnv`), `expert`
(the scripted data policy) and `source` (its data source for `intact.data.collect`).

The package namespace is the simulator's plus the env class, so `intact.tasks.cube.success`,
`.render_state`, `.HOLDS`, `.PROTOCOLS` and `.CubeEnv` name what they always named; `expert` and
`source` are imported only when asked for (see `intact.tasks.REGISTRY`)."""

import torch  # noqa: F401 - before MuJoCo opens a GL context (the reverse crashed)

from intact.tasks.cube.env import CubeEnv as CubeEnv
from intact.tasks.cube.sim import *  # noqa: F403 - the simulator's public names are the task's
