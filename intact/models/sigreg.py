"""SIGReg: the Epps-Pulley characteristic-function test of embeddings against N(0, 1) on
random one-dimensional projections (LeWM's anti-collapse regulariser)."""

from __future__ import annotations

import torch
from torch import Tensor

KNOTS = 17
T_MAX = 3.0


def _knots_and_weights(device: torch.device) -> tuple[Tensor, Tensor]:
    t = torch.linspace(0.0, T_MAX, KNOTS, device=device, dtype=torch.float32)
    dt = T_MAX / (KNOTS - 1)
    w = torch.full((KNOTS,), 2 * dt, device=device, dtype=torch.float32)
    w[0] = dt
    w[-1] = dt
    return t, w * torch.exp(-0.5 * t.pow(2))


def sigreg(
    z: Tensor, num_projections: int = 1024, generator: torch.Generator | None = None
) -> Tensor:
    """z: (T, B, D) or (B, D) embeddings -> scalar statistic, averaged over projections and T.

    The statistic is B * sum_k w_k |phi_B(t_k) - exp(-t_k^2 / 2)|^2, so it stays O(1) for
    Gaussian embeddings whatever the batch size and grows with B when they are not Gaussian.
    Computed in fp32 whatever the autocast context.
    """
    if z.dim() == 2:
        z = z.unsqueeze(0)
    z = z.float()
    _, b, d = z.shape
    a = torch.randn(d, num_projections, generator=generator, device=z.device, dtype=torch.float32)
    a = a / a.norm(dim=0, keepdim=True)
    t, w = _knots_and_weights(z.device)
    h = z @ a  # (T, B, M)
    th = h.unsqueeze(-1) * t  # (T, B, M, K)
    cos_mean = torch.cos(th).mean(dim=1)
    sin_mean = torch.sin(th).mean(dim=1)
    err = (cos_mean - torch.exp(-0.5 * t.pow(2))).pow(2) + sin_mean.pow(2)  # (T, M, K)
    return (b * (err * w).sum(dim=-1)).mean()
