"""Action-block embedder A_omega (LeWM): Conv1d(k=1) -> Linear(4d) -> SiLU -> Linear(d)."""

from __future__ import annotations

from torch import Tensor, nn


class ActionEmbedder(nn.Module):
    def __init__(self, block_dim: int, dim: int, mlp_scale: int = 4) -> None:
        super().__init__()
        self.block_dim = block_dim
        self.smooth = nn.Conv1d(block_dim, block_dim, kernel_size=1)
        self.mlp = nn.Sequential(
            nn.Linear(block_dim, mlp_scale * dim), nn.SiLU(), nn.Linear(mlp_scale * dim, dim)
        )

    def forward(self, a: Tensor) -> Tensor:
        """a: (B, T, block_dim) z-scored action blocks -> (B, T, dim)."""
        x = self.smooth(a.transpose(1, 2)).transpose(1, 2)
        return self.mlp(x)
