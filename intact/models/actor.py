"""INTACT Predictor G_eta: one conditional action operator used for both the local
(physical successor) and the goal (deployable) call, and the paper's ablations of it.

Its input is the four typed slots [z; m; z*m; A(a_prev)]; the product slot lets the same
displacement mean different actions in different states. It outputs a diagonal Gaussian
over one action block with log-std clamped to [-5, 2].

The actor owns its previous-action embedder (same architecture as A_omega) so that a
single module holds everything the two calls share; with the paper's widths this gives
3.07M parameters against the paper's 3.11M (within the 2% the reproduction allows).

Ablations (paper tables `actor_sharing` and `intent_grammar`) are options of this module,
never separate code paths in the loss:

- sharing: `shared` (the default: one network for both calls), `condition_token` (one
  network that also sees which call it serves, +1 goal / -1 local), `two_outputs` (a shared
  trunk with one head per call), `independent_matched` (two networks whose widths are solved
  so the total matches the shared one's parameter count), `independent_double` (two full
  networks, twice the parameters).
- grammar: the main condition is the displacement m (default) or the endpoint q = z + m;
  the interaction slot is `matched` (z * main), `centred` (z * m, the displacement, whatever
  the main condition) or `omitted` (the slot removed, its input width with it).
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor, nn

from intact.models.action import ActionEmbedder
from intact.models.config import CONDITIONS, GOAL_INTENTS, INTERACTIONS, SHARING

LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0

Sharing = Literal[
    "shared", "condition_token", "two_outputs", "independent_matched", "independent_double"
]
Condition = Literal["displacement", "endpoint"]
Interaction = Literal["matched", "centred", "omitted"]
Call = Literal["local", "goal"]


def check_goal_intent(kind: str) -> str:
    if kind not in GOAL_INTENTS:
        raise ValueError(f"unknown goal intent {kind!r}; allowed: {', '.join(GOAL_INTENTS)}")
    return kind


def steps_left(horizon: int, step: int) -> int:
    """Steps left of an H-step segment at step k (0-based): H - k, and never below 1.

    The waypoint goal call divides the goal displacement by it. Training uses it at teacher
    step k of an H-transition window; planning uses it at rollout step k of a plan, the
    phase restarting at every re-plan (the paper: "every reset also restarts its 1/h
    phase"). A plan longer than the trained H keeps dividing by 1 past the segment."""
    return max(int(horizon) - int(step), 1)


def goal_coordinate(z: Tensor, z_goal: Tensor, kind: str, remaining: Tensor | int = 1) -> Tensor:
    """The goal call's intent m for latents z and (broadcastable) goal latents z_goal.

    `displacement`: m = z_g - z (the final INTACT route). `waypoint`: the equal-progress
    share m = (z_g - z) / remaining, `remaining` from `steps_left`. The one definition both
    training (`intact.objectives.goal_intent`) and every planner that calls the actor
    (`WorldModel.goal_intent_at`) use, so what is deployed is what was trained. `kind` is
    checked where it enters (`check_goal_intent`), not on this per-step path."""
    m = z_goal - z
    return m / remaining if kind == "waypoint" else m


def _slots(interaction: str) -> int:
    return 3 if interaction == "omitted" else 4


def mlp_parameters(
    fan_in: int, widths: tuple[int, ...], out: int, heads: int, embedder: int
) -> int:
    """Parameters of one actor network: Linear + LayerNorm per hidden layer, `heads`
    output heads and its previous-action embedder (`embedder` parameters)."""
    total, prev = 0, fan_in
    for w in widths:
        total += (prev + 1) * w + 2 * w
        prev = w
    return total + heads * (prev + 1) * out + embedder


def _embedder_parameters(block_dim: int, dim: int) -> int:
    return sum(p.numel() for p in ActionEmbedder(block_dim, dim).parameters())


def _solve_widths(
    target: int,
    copies: int,
    fan_in: int,
    layers: int,
    out: int,
    heads: int,
    embedder: int,
    width: int,
) -> tuple[int, ...]:
    """Hidden widths (w1, w, ..., w) whose `copies` networks together come closest to
    `target` parameters.

    Why two free widths: with one width the count moves in steps of ~0.2% of the total at
    laptop sizes; choosing the first layer's width for every candidate inner width finds a
    combination within a few parameters, so matched variants differ from the shared actor
    in how parameters are spent, not in how many there are."""
    per = target / copies
    best: tuple[float, tuple[int, ...]] = (math.inf, (width,) * layers)
    for inner in range(max(2, width // 4), width + 1):
        rest = (inner,) * (layers - 1)
        # the count is linear in w1: a*w1 + b
        a = mlp_parameters(fan_in, (1, *rest), out, heads, embedder) - mlp_parameters(
            fan_in, (0, *rest), out, heads, embedder
        )
        b = mlp_parameters(fan_in, (0, *rest), out, heads, embedder)
        for w1 in {max(1, math.floor((per - b) / a)), max(1, math.ceil((per - b) / a))}:
            widths = (w1, *rest)
            err = abs(copies * mlp_parameters(fan_in, widths, out, heads, embedder) - target)
            if err < best[0]:
                best = (err, widths)
        if layers == 1:
            break
    return best[1]


def actor_widths(
    sharing: str, dim: int, block_dim: int, width: int, layers: int, interaction: str = "matched"
) -> tuple[int, ...]:
    """The hidden widths each network of a sharing variant uses."""
    fan_in = _slots(interaction) * dim
    emb = _embedder_parameters(block_dim, dim)
    out = 2 * block_dim
    if sharing in ("shared", "independent_double"):
        return (width,) * layers
    if sharing == "condition_token":  # one extra input: +width parameters (0.03%)
        return (width,) * layers
    target = mlp_parameters(fan_in, (width,) * layers, out, 1, emb)
    if sharing == "two_outputs":
        return _solve_widths(target, 1, fan_in, layers, out, 2, emb, width)
    if sharing == "independent_matched":
        return _solve_widths(target, 2, fan_in, layers, out, 1, emb, width)
    raise ValueError(f"unknown actor sharing {sharing!r}; allowed: {', '.join(SHARING)}")


class _ActorNet(nn.Module):
    """Previous-action embedder, LayerNorm-GELU trunk, and one or more Gaussian heads."""

    def __init__(
        self, fan_in: int, block_dim: int, dim: int, widths: tuple[int, ...], heads: int
    ) -> None:
        super().__init__()
        self.prev_action = ActionEmbedder(block_dim, dim)
        mods: list[nn.Module] = []
        prev = fan_in
        for w in widths:
            mods += [nn.Linear(prev, w), nn.LayerNorm(w), nn.GELU()]
            prev = w
        self.trunk = nn.Sequential(*mods)
        self.heads = nn.ModuleList(nn.Linear(prev, 2 * block_dim) for _ in range(heads))

    def embed_prev(self, a_prev: Tensor) -> Tensor:
        return self.prev_action(a_prev.unsqueeze(1)).squeeze(1)

    def forward(self, features: Tensor, head: int = 0) -> tuple[Tensor, Tensor]:
        mean, log_std = self.heads[head](self.trunk(features)).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class IntactPredictor(nn.Module):
    def __init__(
        self,
        dim: int,
        block_dim: int,
        width: int,
        layers: int,
        sharing: str = "shared",
        condition: str = "displacement",
        interaction: str = "matched",
    ) -> None:
        super().__init__()
        if sharing not in SHARING:
            raise ValueError(f"unknown actor sharing {sharing!r}; allowed: {', '.join(SHARING)}")
        if condition not in CONDITIONS:
            raise ValueError(
                f"unknown actor condition {condition!r}; allowed: {', '.join(CONDITIONS)}"
            )
        if interaction not in INTERACTIONS:
            raise ValueError(
                f"unknown actor interaction {interaction!r}; allowed: {', '.join(INTERACTIONS)}"
            )
        self.block_dim = block_dim
        self.sharing, self.condition, self.interaction = sharing, condition, interaction
        widths = actor_widths(sharing, dim, block_dim, width, layers, interaction)
        fan_in = _slots(interaction) * dim + (1 if sharing == "condition_token" else 0)
        heads = 2 if sharing == "two_outputs" else 1
        self.net = _ActorNet(fan_in, block_dim, dim, widths, heads)
        # the local call's own network, for the independent variants only
        independent = sharing.startswith("independent")
        self.local_net = _ActorNet(fan_in, block_dim, dim, widths, 1) if independent else None

    def features(self, z: Tensor, m: Tensor, a_emb: Tensor) -> Tensor:
        """The grammar's typed slots from the current latent and the intended displacement."""
        main = m if self.condition == "displacement" else z + m
        slots = [z, main]
        if self.interaction == "matched":
            slots.append(z * main)
        elif self.interaction == "centred":
            slots.append(z * m)
        slots.append(a_emb)
        return torch.cat(slots, dim=-1)

    def forward(
        self, z: Tensor, m: Tensor, a_prev: Tensor, call: Call = "goal"
    ) -> tuple[Tensor, Tensor]:
        """(B, d), (B, d), (B, block_dim) -> mean, log_std, each (B, block_dim).

        `call` says which call this is: "goal" (what planners deploy) or "local" (the
        physical-successor call of training). Only the non-shared variants use it."""
        net = self.local_net if (call == "local" and self.local_net is not None) else self.net
        x = self.features(z, m, net.embed_prev(a_prev))
        if self.sharing == "condition_token":
            flag = 1.0 if call == "goal" else -1.0
            x = torch.cat([x, x.new_full((*x.shape[:-1], 1), flag)], dim=-1)
        head = 1 if (self.sharing == "two_outputs" and call == "local") else 0
        return net(x, head)


def gaussian_nll(mean: Tensor, log_std: Tensor, target: Tensor) -> Tensor:
    """Mean over batch and action dimensions of the diagonal-Gaussian negative log-likelihood.

    Averaging (not summing) over dimensions keeps the loss weights comparable across tasks
    whose action blocks have different sizes (10 for 2-D actions, 25 for the cube).
    """
    z = (target - mean) * torch.exp(-log_std)
    return (0.5 * z.pow(2) + log_std + 0.5 * math.log(2 * math.pi)).mean()
