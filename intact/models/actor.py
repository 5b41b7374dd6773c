"""INTACT Predictor G_eta: one conditional action operator used for both the local
(physical successor) and the goal (deployable) call.

Its input is the four typed slots [z; m; z*m; A(a_prev)]; the product slot lets the same
displacement mean different actions in different states. It outputs a diagonal Gaussian
over one action block with log-std clamped to [-5, 2].

The actor owns its previous-action embedder (same architecture as A_omega) so that a
single module holds everything the two calls share; with the paper's widths this gives
3.07M parameters against the paper's 3.11M (within the 2% the reproduction allows).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from intact.models.action import ActionEmbedder

LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0


class IntactPredictor(nn.Module):
    def __init__(self, dim: int, block_dim: int, width: int, layers: int) -> None:
        super().__init__()
        self.block_dim = block_dim
        self.prev_action = ActionEmbedder(block_dim, dim)
        mods: list[nn.Module] = []
        fan_in = 4 * dim
        for _ in range(layers):
            mods += [nn.Linear(fan_in, width), nn.LayerNorm(width), nn.GELU()]
            fan_in = width
        self.trunk = nn.Sequential(*mods)
        self.head = nn.Linear(fan_in, 2 * block_dim)

    def features(self, z: Tensor, m: Tensor, a_prev: Tensor) -> Tensor:
        a = self.prev_action(a_prev.unsqueeze(1)).squeeze(1)
        return torch.cat([z, m, z * m, a], dim=-1)

    def forward(self, z: Tensor, m: Tensor, a_prev: Tensor) -> tuple[Tensor, Tensor]:
        """(B, d), (B, d), (B, block_dim) -> mean, log_std, each (B, block_dim)."""
        out = self.head(self.trunk(self.features(z, m, a_prev)))
        mean, log_std = out.chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


def gaussian_nll(mean: Tensor, log_std: Tensor, target: Tensor) -> Tensor:
    """Mean over batch and action dimensions of the diagonal-Gaussian negative log-likelihood.

    Averaging (not summing) over dimensions keeps the loss weights comparable across tasks
    whose action blocks have different sizes (10 for 2-D actions, 25 for the cube).
    """
    z = (target - mean) * torch.exp(-log_std)
    return (0.5 * z.pow(2) + log_std + 0.5 * math.log(2 * math.pi)).mean()
