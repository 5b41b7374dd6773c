"""SIGReg: the Epps-Pulley characteristic-function test of embeddings against N(0, 1) on
random one-dimensional projections (LeWM's anti-collapse regulariser)."""

from __future__ import annotations

from typing import Any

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


class _CharacteristicMeans(torch.autograd.Function):
    """(cos(h t).mean(1), sin(h t).mean(1)) for h (T, B, M) and knots t (K,), each (T, M, K).

    Autograd's own backward of these two means evaluates sin and cos of the (T, B, M, K)
    products again and negates one of them; this one keeps the forward's and writes the
    product rule out, g_s cos - g_c sin, with the same operations on each element (a - b
    is a + (-b) in IEEE arithmetic), so the gradient has the same bytes for half the work."""

    @staticmethod
    def forward(ctx: Any, h: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:  # noqa: D102
        th = h.unsqueeze(-1) * t
        cos, sin = torch.cos(th), torch.sin(th)
        ctx.save_for_backward(cos, sin, t)
        return cos.mean(dim=1), sin.mean(dim=1)

    @staticmethod
    def backward(ctx: Any, g_cos: Tensor, g_sin: Tensor) -> tuple[Tensor, None]:  # noqa: D102
        cos, sin, t = ctx.saved_tensors
        b = cos.shape[1]
        g_th = (g_sin / b).unsqueeze(1) * cos - (g_cos / b).unsqueeze(1) * sin
        return (g_th * t).sum(dim=-1), None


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
    cos_mean, sin_mean = _CharacteristicMeans.apply(h, t)  # (T, M, K) each
    err = (cos_mean - torch.exp(-0.5 * t.pow(2))).pow(2) + sin_mean.pow(2)  # (T, M, K)
    return (b * (err * w).sum(dim=-1)).mean()
