"""The training step's plain formulas, as first written, to patch back in for a comparison.

The training code computes some steps a quicker way with the same bytes: the pixel
normalisation by table lookup, attention's batched matmuls on contiguous heads, SIGReg's
characteristic means with their own backward, AdamW and gradient clipping as list
operations. `plain_formulas()` puts the plain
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

from intact.models.attention import Attention
from intact.models.encoder import ViTEncoder
from intact.models.sigreg import _CharacteristicMeans
from intact.models.sigreg import sigreg as quick_sigreg


def normalize(enc: ViTEncoder, pixels: Tensor) -> Tensor:
    """The normalisation on the permuted (channels-last) view itself."""
    x = pixels.permute(0, 3, 1, 2).float().div(255.0)
    return (x - enc.mean) / enc.std


def heads_of(attn: Attention, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Queries, keys and values as the permuted views of the projection."""
    b, n, _ = x.shape
    qkv = attn.qkv(x).view(b, n, 3, attn.heads, attn.dim_head).permute(2, 0, 3, 1, 4)
    q, k, v = qkv.unbind(0)
    return q, k, v


def characteristic_means(h: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
    """SIGReg's (cos(h t).mean(1), sin(h t).mean(1)) left to autograd's own backward."""
    th = h.unsqueeze(-1) * t
    return torch.cos(th).mean(dim=1), torch.sin(th).mean(dim=1)


def _autograd_means() -> Any:
    return mock.patch.object(_CharacteristicMeans, "apply", characteristic_means)


def sigreg(
    z: Tensor, num_projections: int = 1024, generator: torch.Generator | None = None
) -> Tensor:
    """SIGReg with autograd's own backward of the characteristic means."""
    with _autograd_means():
        return quick_sigreg(z, num_projections, generator)


def _per_parameter(fn: Any) -> Any:
    """`fn` (AdamW, clip_grad_norm_) with torch's default loop over the parameters."""

    def call(*args: Any, foreach: bool | None = None, **kwargs: Any) -> Any:
        return fn(*args, foreach=None, **kwargs)

    return call


@contextmanager
def plain_formulas(heads: bool = True) -> Iterator[None]:
    """Within the block the training step computes with the plain formulas; `heads=False`
    keeps attention's contiguous heads, which give the bytes of the permuted views only where
    ATen's own small-matrix loop computes the batched matmuls (contraction x rows x
    columns < 400: the laptop presets' shapes); a BLAS kernel reads each layout with
    another order of sums."""
    with ExitStack() as stack:
        stack.enter_context(mock.patch.object(ViTEncoder, "normalize", normalize))
        if heads:
            stack.enter_context(mock.patch.object(Attention, "heads_of", heads_of))
        stack.enter_context(_autograd_means())
        stack.enter_context(
            mock.patch.object(torch.optim, "AdamW", _per_parameter(torch.optim.AdamW))
        )
        clip = torch.nn.utils.clip_grad_norm_
        stack.enter_context(
            mock.patch.object(torch.nn.utils, "clip_grad_norm_", _per_parameter(clip))
        )
        yield
