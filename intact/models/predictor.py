"""Forward Predictor F_phi: a causal transformer over the last N latents whose action
blocks enter through AdaLN-zero modulation (modulation weights start at zero, so an
untrained predictor is the identity-plus-MLP of its inputs and actions are learnt in)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from intact.models.attention import Attention, FeedForward, causal_mask, maybe_dropout


def _modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale) + shift


class AdaLNBlock(nn.Module):
    def __init__(self, dim: int, heads: int, dim_head: int, mlp: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn = Attention(dim, heads, dim_head, dropout, qkv_bias=False)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = FeedForward(dim, mlp, dropout)
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        nn.init.zeros_(self.modulation[1].weight)
        nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x: Tensor, c: Tensor, mask: Tensor) -> Tensor:
        return self.forward_modulated(x, self.modulation(c), mask)

    def forward_modulated(
        self, x: Tensor, mod: Tensor, mask: Tensor, last_only: bool = False
    ) -> Tensor:
        """The block given its per-token modulation `mod` (..., 6 * dim).

        The modulation is a per-token function of the action embedding, so a rollout can
        compute it once per action instead of once per window the action appears in. With
        `last_only` only the last position is returned: under the causal mask it needs the
        keys and values of all positions but the query, residual and MLP of one."""
        s1, sc1, g1, s2, sc2, g2 = mod.chunk(6, dim=-1)
        h = _modulate(self.norm1(x), s1, sc1)
        if last_only:
            x, s2, sc2, g1, g2 = x[:, -1:], s2[:, -1:], sc2[:, -1:], g1[:, -1:], g2[:, -1:]
            x = x + g1 * self.attn.last_query(h)
        else:
            x = x + g1 * self.attn(h, mask)
        return x + g2 * self.mlp(_modulate(self.norm2(x), s2, sc2))


class ForwardPredictor(nn.Module):
    """Predicts z_{t+1} at every position of a (B, n <= history) window of latents."""

    def __init__(
        self,
        dim: int,
        history: int,
        depth: int,
        heads: int,
        dim_head: int,
        mlp: int,
        dropout: float,
    ) -> None:
        super().__init__()
        self.history = history
        self.pos = nn.Parameter(torch.zeros(1, history, dim))
        nn.init.trunc_normal_(self.pos, std=0.02)
        self.drop = maybe_dropout(dropout)
        self.register_buffer("mask", causal_mask(history), persistent=False)
        self.blocks = nn.ModuleList(
            AdaLNBlock(dim, heads, dim_head, mlp, dropout) for _ in range(depth)
        )
        self.norm = nn.LayerNorm(dim, eps=1e-6)

    def forward(self, z: Tensor, a_emb: Tensor) -> Tensor:
        """z, a_emb: (B, n, dim) with n <= history -> (B, n, dim) next-latent features."""
        n = z.shape[1]
        if n > self.history:
            raise ValueError(f"window of {n} latents exceeds the predictor history {self.history}")
        x = self.drop(z + self.pos[:, :n])
        mask = self.mask[:n, :n]
        for block in self.blocks:
            x = block(x, a_emb, mask)
        return self.norm(x)

    def modulations(self, a_emb: Tensor) -> list[Tensor]:
        """Every block's AdaLN modulation of (..., dim) action embeddings: (..., 6 * dim)."""
        return [block.modulation(a_emb) for block in self.blocks]

    def forward_last(self, z: Tensor, mods: list[Tensor]) -> Tensor:
        """Features of the last position only: z (N, n, dim) and per-block modulations
        (N, n, 6 * dim) -> (N, dim). Equal to `forward(...)[:, -1]` (the causal mask means
        the last position sees everything), with the work of the other outputs skipped."""
        n = z.shape[1]
        if n > self.history:
            raise ValueError(f"window of {n} latents exceeds the predictor history {self.history}")
        x = self.drop(z + self.pos[:, :n])
        mask = self.mask[:n, :n]
        last = len(self.blocks) - 1
        for i, (block, mod) in enumerate(zip(self.blocks, mods, strict=True)):
            x = block.forward_modulated(x, mod, mask, last_only=i == last)
        return self.norm(x[:, -1])
