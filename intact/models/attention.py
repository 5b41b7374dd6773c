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
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        b, n, _ = x.shape
        qkv = self.qkv(x).view(b, n, 3, self.heads, self.dim_head).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        scores = (q @ k.transpose(-2, -1)) / math.sqrt(self.dim_head)
        if mask is not None:
            scores = scores.masked_fill(~mask, float("-inf"))
        attn = self.drop(scores.softmax(dim=-1))
        y = (attn @ v).transpose(1, 2).reshape(b, n, self.heads * self.dim_head)
        return self.drop(self.out(y))


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(dim, hidden),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, dim),
            nn.Dropout(dropout),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.net(x)


def causal_mask(n: int, device: torch.device | None = None) -> Tensor:
    """Lower-triangular boolean mask: token i sees tokens 0..i."""
    return torch.ones(n, n, dtype=torch.bool, device=device).tril()
