"""Planners by registered name; a matrix names one and gives its parameters."""

from __future__ import annotations

from typing import Any

from intact.planners.base import InferenceIdentityError, Planner, PlanningContext, PlanTrace
from intact.planners.cem import PureCEMPlanner
from intact.planners.direct import DirectPlanner
from intact.planners.random_policy import RandomPlanner

PLANNERS: dict[str, type[Planner]] = {
    DirectPlanner.name: DirectPlanner,
    PureCEMPlanner.name: PureCEMPlanner,
    RandomPlanner.name: RandomPlanner,
}


def make_planner(name: str, **params: Any) -> Planner:
    try:
        cls = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; allowed: {sorted(PLANNERS)}") from None
    try:
        return cls(**params)
    except TypeError as exc:
        raise ValueError(f"planner {name!r}: bad parameters {params}: {exc}") from None


__all__ = [
    "PLANNERS",
    "InferenceIdentityError",
    "Planner",
    "PlanningContext",
    "PlanTrace",
    "make_planner",
]
