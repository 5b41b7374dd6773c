"""Planners by registered name; a matrix names one and gives its parameters.

A planner setting is a name and an entry of parameters. The entry's optional `planner` key
names the planner class, so one class can appear under several settings
(`plan_cem_s005: {planner: plan_cem, sigma0: 0.05}`); without it the setting's name is the
class name.
"""

from __future__ import annotations

from typing import Any

from intact.planners.base import (
    Budget,
    InferenceIdentityError,
    Planner,
    PlanningContext,
    PlanTrace,
    episode_generator,
    episode_seed,
)
from intact.planners.cem import ActorCEMPlanner, PlanCEMPlanner, PureCEMPlanner
from intact.planners.direct import DirectPlanner
from intact.planners.guarded import GuardedPlanner, OneShotPlanner
from intact.planners.particles import ActorParticlesPlanner
from intact.planners.random_policy import RandomPlanner

PLANNERS: dict[str, type[Planner]] = {
    cls.name: cls
    for cls in (
        DirectPlanner,
        PureCEMPlanner,
        ActorCEMPlanner,
        PlanCEMPlanner,
        ActorParticlesPlanner,
        GuardedPlanner,
        OneShotPlanner,
        RandomPlanner,
    )
}

# The entry key that names the planner class of a named setting.
CLASS_KEY = "planner"


def resolve_setting(name: str, entry: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    """(class name, constructor parameters) of a planner setting; raises ValueError for an
    unknown class."""
    params = dict(entry or {})
    cls_name = params.pop(CLASS_KEY, name)
    if not isinstance(cls_name, str) or cls_name not in PLANNERS:
        raise ValueError(f"unknown planner {cls_name!r}; allowed: {sorted(PLANNERS)}")
    return cls_name, params


def make_planner(name: str, **params: Any) -> Planner:
    """The planner of setting `name` with entry `params` (see the module docstring)."""
    cls_name, kwargs = resolve_setting(name, params)
    try:
        return PLANNERS[cls_name](**kwargs)
    except TypeError as exc:
        raise ValueError(f"planner {cls_name!r}: bad parameters {kwargs}: {exc}") from None


__all__ = [
    "CLASS_KEY",
    "PLANNERS",
    "Budget",
    "InferenceIdentityError",
    "Planner",
    "PlanningContext",
    "PlanTrace",
    "episode_generator",
    "episode_seed",
    "make_planner",
    "resolve_setting",
]
