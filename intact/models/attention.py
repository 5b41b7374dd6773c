"""Transformer pieces shared by the encoder and the Forward Predictor.

Attention is written out as the math formula (softmax(QK^T / sqrt(d)) V) instead of calling
a fused SDPA kernel: this *is* the "math SDPA" backend the paper forces, so results do not
depend on which fused kernel a torch build or a GPU would pick.
"""

from __future__ import annotations

import math

import torch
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
        b, n, _ = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, self.dim_head).permute(2, 0, 3, 1, 4)
        scores = (q[:, :, -1:] @ k.transpose(-2, -1)) * (1.0 / math.sqrt(self.dim_head))
        attn = self.drop(scores.softmax(dim=-1))
        y = (attn @ v).transpose(1, 2).reshape(b, 1, self.heads * self.dim_head)
        return self.drop(self.out(y))


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float = 0.0) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Linear(dim, hidden), nn.GELU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        layers.append(nn.Linear(hidden, dim))
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


def maybe_dropout(p: float) -> nn.Module:
    """Dropout, or a no-op module when p == 0 (saves a call per layer on the planning path)."""
    return nn.Dropout(p) if p > 0 else nn.Identity()


def causal_mask(n: int, device: torch.device | None = None) -> Tensor:
    """Lower-triangular boolean mask: token i sees tokens 0..i."""
    return torch.ones(n, n, dtype=torch.bool, device=device).tril()
