"""The objective as one explicit definition of which calls and weights are on (`Objective`),
and the paper's cells as named values of it (`CELLS`). The losses that read these fields
live in `intact.objectives`; this module imports no torch, so a matrix resolves its cells
without loading it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

from intact.models.config import CONDITIONS, GOAL_INTENTS, INTERACTIONS, SHARING

GoalIntent = Literal["displacement", "waypoint"]
GoalBranch = Literal["anchor_detached", "joint", "detached"]
Linearity = Literal["flexible", "strict"]

_CHOICES: dict[str, tuple[str, ...]] = {
    "goal_intent": GOAL_INTENTS,
    "goal_branch": ("anchor_detached", "joint", "detached"),
    "linearity_kind": ("flexible", "strict"),
    "actor_sharing": SHARING,
    "actor_condition": CONDITIONS,
    "actor_interaction": INTERACTIONS,
}
_WEIGHTS = ("forward_weight", "sigreg_weight", "local_weight", "goal_weight", "linearity_weight")
# the fields a model configuration takes from its objective
MODEL_FIELDS = ("actor_sharing", "actor_condition", "actor_interaction")


@dataclass(frozen=True)
class Objective:
    name: str
    forward_weight: float = 1.0
    sigreg_weight: float = 0.02
    local_weight: float = 0.0
    goal_weight: float = 0.0
    goal_intent: GoalIntent = "displacement"
    goal_branch: GoalBranch = "anchor_detached"
    # Bernoulli endpoints: one call per transition, the goal endpoint with probability p and
    # the physical successor otherwise, weighted local_weight + goal_weight (None: both calls)
    endpoint_p: float | None = None
    # the latent-linearity penalty (appendix `linearity_control`); 0 leaves it off
    linearity_weight: float = 0.0
    linearity_kind: Linearity = "flexible"
    actor_sharing: str = "shared"
    actor_condition: str = "displacement"
    actor_interaction: str = "matched"

    def __post_init__(self) -> None:
        for key in _WEIGHTS:
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
                raise ValueError(f"{key}: must be a number >= 0, got {v!r}")
        for key, allowed in _CHOICES.items():
            if getattr(self, key) not in allowed:
                raise ValueError(
                    f"{key}: unknown value {getattr(self, key)!r}; allowed: {', '.join(allowed)}"
                )
        p = self.endpoint_p
        if p is not None:
            if isinstance(p, bool) or not isinstance(p, int | float) or not 0 <= p <= 1:
                raise ValueError(f"endpoint_p: must be a probability in [0, 1], got {p!r}")
            if not self.has_actor:
                raise ValueError("endpoint_p: Bernoulli endpoints need local or goal weight > 0")

    @property
    def has_actor(self) -> bool:
        """LeWM has no actor at all: no parameters, no calls."""
        return self.local_weight > 0 or self.goal_weight > 0

    def to_dict(self) -> dict:
        return asdict(self)

    def with_overrides(self, **values: Any) -> Objective:
        known = {f.name for f in fields(self)} - {"name"}
        bad = set(values) - known
        if bad:
            raise ValueError(f"unknown objective keys {sorted(bad)}; allowed {sorted(known)}")
        return replace(self, **values)

    def model_options(self) -> dict[str, str]:
        """The architecture options this objective fixes (the actor ablations)."""
        return {k: getattr(self, k) for k in MODEL_FIELDS}


def _cell(name: str, **kw: Any) -> Objective:
    return Objective(name, **kw)


# The paper's waypoint experiments feed the actor the endpoint grammar
# h = [z; q; z * q; A(a_prev)], q = z + m_waypoint (tex: "The waypoint experiments use"), so
# that is the waypoint cells' default; `actor_condition: displacement` is grammar C (the
# centred waypoint displacement, the grammar study's variant `grammar_c`).
WAYPOINT_GRAMMAR: dict[str, Any] = {"actor_condition": "endpoint", "actor_interaction": "matched"}

# The six cells of the controlled factorial (NOTES.md section 2 weights). The NLL weights
# 0.1 (local) and 0.05 (goal) are the paper's, calibrated with the NLL averaged over the
# action block's dimensions (`gaussian_nll`: mean, not sum), which keeps them comparable
# across 10-D and 25-D blocks; a summed NLL would need them divided by the block size.
CELLS: dict[str, Objective] = {
    o.name: o
    for o in (
        _cell("lewm"),
        _cell("inverse", local_weight=0.1),
        _cell("waypoint_intent", goal_weight=0.05, goal_intent="waypoint", **WAYPOINT_GRAMMAR),
        _cell("goal_intent", goal_weight=0.05),
        _cell(
            "waypoint_intact",
            local_weight=0.1,
            goal_weight=0.05,
            goal_intent="waypoint",
            **WAYPOINT_GRAMMAR,
        ),
        _cell("goal_intact", local_weight=0.1, goal_weight=0.05),
    )
}


def get_objective(name: str) -> Objective:
    try:
        return CELLS[name]
    except KeyError:
        raise ValueError(f"unknown objective {name!r}; allowed: {sorted(CELLS)}") from None


def resolve_objective(
    base: str, name: str | None = None, *layers: dict[str, Any] | None
) -> Objective:
    """A cell with option layers applied in order (a preset's defaults, then a matrix's
    variant options and overrides), renamed to `name` (a variant's name is what its records
    carry, so a study's rows tell the variants apart)."""
    obj = get_objective(base)
    for layer in layers:
        if layer:
            obj = obj.with_overrides(**layer)
    return replace(obj, name=name) if name and name != obj.name else obj
