"""The training step's plain formulas, as first written, to patch back in for a comparison.

The training code computes some steps a quicker way. Three give the same bytes: SIGReg's
characteristic means with their own backward, AdamW and gradient clipping as list
operations. The encoder computes the same function in another order of float sums: its
patch convolution as one matmul of the normalised patches, and only the CLS token through
its last block. `plain_formulas()` puts the plain versions back for the length of a block:
`tests/test_step_bytes.py` checks that the exact ones give the same weights bit for bit
(`plain_formulas(encoder=False)`) and the encoder's output and gradients within float
tolerance, and `python -m benchmarks.train_step --against-plain 6` times one against the
other, taking turns in one process."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from typing import Any
from unittest import mock

import torch
from torch import Tensor

from intact.models.encoder import ViTEncoder
from intact.models.sigreg import _CharacteristicMeans
from intact.models.sigreg import sigreg as quick_sigreg


def normalize(enc: ViTEncoder, pixels: Tensor) -> Tensor:
    """The normalisation on the permuted (channels-last) view itself."""
    x = pixels.permute(0, 3, 1, 2).float().div(255.0)
    return (x - enc.mean) / enc.std


def encoder_forward(enc: ViTEncoder, pixels: Tensor) -> Tensor:
    """The encoder as a ViT is written: the patch convolution over the normalised frame,
    every token through every block, then the CLS token."""
    x = enc.patch_embed(normalize(enc, pixels)).flatten(2).transpose(1, 2)
    x = torch.cat([enc.cls.expand(x.shape[0], -1, -1), x], dim=1) + enc.pos
    for block in enc.blocks:
        x = block(x)
    return enc.norm(x[:, 0])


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
def plain_formulas(encoder: bool = True) -> Iterator[None]:
    """Within the block the training step computes with the plain formulas; with
    `encoder=False` only the exact ones (the encoder stays as the training code has it)."""
    with ExitStack() as stack:
        if encoder:
            stack.enter_context(mock.patch.object(ViTEncoder, "forward", encoder_forward))
        stack.enter_context(_autograd_means())
        stack.enter_context(
            mock.patch.object(torch.optim, "AdamW", _per_parameter(torch.optim.AdamW))
        )
        clip = torch.nn.utils.clip_grad_norm_
        stack.enter_context(
            mock.patch.object(torch.nn.utils, "clip_grad_norm_", _per_parameter(clip))
        )
        yield
