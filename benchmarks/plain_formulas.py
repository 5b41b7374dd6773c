"""The training step's plain formulas, as first written, to patch back in for a comparison.

The training code computes some steps a quicker way with the same bytes: the pixel
normalisation with the channels outermost, SIGReg's characteristic means with their own
backward, AdamW and gradient clipping as list operations. `plain_formulas()` puts the plain
versions back for the length of a block: `tests/test_step_bytes.py` checks that both give
the same weights bit for bit, and `python -m benchmarks.train_step --against-plain 6` times
one against the other, taking turns in one process."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import Any
from unittest import mock

import torch
from torch import Tensor

from intact.models.encoder import ViTEncoder
from intact.models.sigreg import _knots_and_weights


def normalize(enc: ViTEncoder, pixels: Tensor) -> Tensor:
    """The normalisation on the permuted (channels-last) view itself."""
    x = pixels.permute(0, 3, 1, 2).float().div(255.0)
    return (x - enc.mean) / enc.std


def sigreg(
    z: Tensor, num_projections: int = 1024, generator: torch.Generator | None = None
) -> Tensor:
    """SIGReg with autograd's own backward of the characteristic means."""
    if z.dim() == 2:
        z = z.unsqueeze(0)
    z = z.float()
    _, b, d = z.shape
    a = torch.randn(d, num_projections, generator=generator, device=z.device, dtype=torch.float32)
    a = a / a.norm(dim=0, keepdim=True)
    t, w = _knots_and_weights(z.device)
    th = (z @ a).unsqueeze(-1) * t
    cos_mean, sin_mean = torch.cos(th).mean(dim=1), torch.sin(th).mean(dim=1)
    err = (cos_mean - torch.exp(-0.5 * t.pow(2))).pow(2) + sin_mean.pow(2)
    return (b * (err * w).sum(dim=-1)).mean()


def _per_parameter(fn: Any) -> Any:
    """`fn` (AdamW, clip_grad_norm_) with torch's default loop over the parameters."""

    def call(*args: Any, foreach: bool | None = None, **kwargs: Any) -> Any:
        return fn(*args, foreach=None, **kwargs)

    return call


@contextmanager
def plain_formulas() -> Iterator[None]:
    """Within the block the training step computes with the plain formulas."""
    with ExitStack() as stack:
        stack.enter_context(mock.patch.object(ViTEncoder, "normalize", normalize))
        stack.enter_context(mock.patch("intact.models.sigreg.sigreg", sigreg))
        stack.enter_context(mock.patch("intact.objectives.sigreg", sigreg))
        stack.enter_context(
            mock.patch.object(torch.optim, "AdamW", _per_parameter(torch.optim.AdamW))
        )
        clip = torch.nn.utils.clip_grad_norm_
        stack.enter_context(
            mock.patch.object(torch.nn.utils, "clip_grad_norm_", _per_parameter(clip))
        )
        yield
