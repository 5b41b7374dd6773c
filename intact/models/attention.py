"""Transformer pieces shared by the encoder and the Forward Predictor.

Attention is written out as the math formula (softmax(QK^T / sqrt(d)) V) instead of calling
a fused SDPA kernel: this *is* the "math SDPA" backend the paper forces, so results do not
depend on which fused kernel a torch build or a GPU would pick.

Dropout is `KeyedDropout`: inside `dropout_keyed` its masks come from a generator seeded by
a key (training uses seed, step and task), so a task's masks are the same whichever process
computes that task's forward pass, and whatever else drew random numbers before it.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class Attention(nn.Module):
    """Multi-head self-attention with an optional boolean mask (True = may attend)."""

    def __init__(
        self, dim: int, heads: int, dim_head: int, dropout: float = 0.0, qkv_bias: bool = True
    ) -> None:
        super().__init__()
        inner = heads * dim_head
        self.heads = heads
        self.dim_head = dim_head
        self.qkv = nn.Linear(dim, inner * 3, bias=qkv_bias)
        self.out = nn.Linear(inner, dim)
        self.drop = maybe_dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        b, n, _ = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, self.dim_head).permute(2, 0, 3, 1, 4)
        scores = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(self.dim_head))
        if mask is not None:
            scores = scores.masked_fill(~mask, float("-inf"))
        attn = self.drop(scores.softmax(dim=-1))
        y = (attn @ v).transpose(1, 2).reshape(b, n, self.heads * self.dim_head)
        return self.drop(self.out(y))

    def last_query(self, x: Tensor) -> Tensor:
        """Attention output of the last position only, (B, n, dim) -> (B, 1, dim).

        Under a causal mask the last query may attend to every key, so no mask is needed."""
        return self.one_query(x, -1)

    def one_query(self, x: Tensor, position: int) -> Tensor:
        """Attention output of one position that may attend to every key (the last under a
        causal mask, any without one), (B, n, dim) -> (B, 1, dim)."""
        b, n, _ = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, self.dim_head).permute(2, 0, 3, 1, 4)
        q = q.narrow(2, position % n, 1)
        scores = (q @ k.transpose(-2, -1)) * (1.0 / math.sqrt(self.dim_head))
        attn = self.drop(scores.softmax(dim=-1))
        y = (attn @ v).transpose(1, 2).reshape(b, 1, self.heads * self.dim_head)
        return self.drop(self.out(y))


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float = 0.0) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Linear(dim, hidden), nn.GELU()]
        if dropout > 0:
            layers.append(KeyedDropout(dropout))
        layers.append(nn.Linear(hidden, dim))
        if dropout > 0:
            layers.append(KeyedDropout(dropout))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


class KeyedDropout(nn.Module):
    """`nn.Dropout` that draws its masks from `generator` when one is set (`dropout_keyed`
    sets it for one forward pass), else from torch's global generator as `nn.Dropout` does.

    Why: the global generator's state at a task's forward pass depends on every draw before
    it, and a rank of a task-per-rank group skips the other ranks' tasks (`intact.distributed`),
    so only a generator keyed by the task's own step gives every rank one process's masks.
    No parameters or buffers: a state dict is the same as with `nn.Dropout`."""

    def __init__(self, p: float) -> None:
        super().__init__()
        if not 0.0 <= p < 1.0:
            raise ValueError(f"dropout probability must be in [0, 1), got {p!r}")
        self.p = p
        self.generator: torch.Generator | None = None

    def forward(self, x: Tensor) -> Tensor:
        if not self.training or self.p == 0.0:
            return x
        if self.generator is None:
            return F.dropout(x, self.p, training=True)
        keep = 1.0 - self.p
        mask = torch.empty_like(x).bernoulli_(keep, generator=self.generator)
        return x * mask * (1.0 / keep)

    def extra_repr(self) -> str:
        return f"p={self.p}"


def dropout_seed(key: Sequence[int]) -> int:
    """A 64-bit seed from a tuple of integers, well mixed (SHA-256), so neighbouring keys
    (step s and s + 1, task k and k + 1) seed unrelated streams."""
    text = ",".join(str(int(v)) for v in key)
    return int.from_bytes(hashlib.sha256(text.encode("ascii")).digest()[:8], "little")


@contextmanager
def dropout_keyed(
    model: nn.Module, key: Sequence[int], device: str | torch.device
) -> Iterator[None]:
    """Within the block every `KeyedDropout` of `model` draws from one generator on `device`
    seeded by `key`, in the order the forward pass calls them; afterwards they return to the
    global generator. A model without dropout makes no generator and draws nothing, so its
    training is unchanged."""
    drops = [m for m in model.modules() if isinstance(m, KeyedDropout) and m.p > 0]
    if not drops:
        yield
        return
    gen = torch.Generator(device=device).manual_seed(dropout_seed(key))
    for m in drops:
        m.generator = gen
    try:
        yield
    finally:
        for m in drops:
            m.generator = None


def maybe_dropout(p: float) -> nn.Module:
    """Dropout, or a no-op module when p == 0 (saves a call per layer on the planning path)."""
    return KeyedDropout(p) if p > 0 else nn.Identity()


def causal_mask(n: int, device: torch.device | None = None) -> Tensor:
    """Lower-triangular boolean mask: token i sees tokens 0..i."""
    return torch.ones(n, n, dtype=torch.bool, device=device).tril()
