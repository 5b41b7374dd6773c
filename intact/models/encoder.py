"""Image encoder (a plain ViT with a CLS token) and the BatchNorm MLP projector of LeWM."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from intact.models.attention import Attention, FeedForward

# ImageNet statistics: the paper normalises images with them even though the encoder is
# trained from scratch, so the same constants are used at every scale.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class ViTBlock(nn.Module):
    def __init__(self, dim: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, heads, dim // heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = FeedForward(dim, int(dim * mlp_ratio))

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))

    def first_token(self, x: Tensor) -> Tensor:
        """`forward(x)[:, :1]`: the first token's output, which needs every token's keys and
        values but the query, residual and MLP of one."""
        c = x[:, :1] + self.attn.one_query(self.norm1(x), 0)
        return c + self.mlp(self.norm2(c))


class ViTEncoder(nn.Module):
    """ViT whose embedding is the final CLS token (ViT-Tiny/14 in the paper preset)."""

    def __init__(
        self,
        image_size: int,
        patch: int,
        width: int,
        depth: int,
        heads: int,
        mlp_ratio: float = 4.0,
    ) -> None:
        super().__init__()
        if image_size % patch:
            raise ValueError(f"image_size {image_size} is not a multiple of patch {patch}")
        if depth < 1:
            raise ValueError(f"an encoder needs at least one block, got depth {depth}")
        self.image_size = image_size
        n_patches = (image_size // patch) ** 2
        self.patch_embed = nn.Conv2d(3, width, kernel_size=patch, stride=patch)
        self.cls = nn.Parameter(torch.zeros(1, 1, width))
        self.pos = nn.Parameter(torch.zeros(1, n_patches + 1, width))
        self.blocks = nn.ModuleList(ViTBlock(width, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(width, eps=1e-6)
        nn.init.trunc_normal_(self.pos, std=0.02)
        nn.init.trunc_normal_(self.cls, std=0.02)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def patches(self, pixels: Tensor) -> Tensor:
        """uint8 (B, H, W, 3) -> ((p / 255) - mean) / std of every patch, (B, patches,
        3 * patch * patch) in the order of the patch convolution's weight (channel, row,
        column), patches row by row as the convolution's output flattens.

        The bytes are rearranged before they become floats (a quarter of the memory), and
        each channel's constants then cover patch * patch contiguous values."""
        b, h, w, c = pixels.shape
        p = self.patch_embed.kernel_size[0]
        x = pixels.reshape(b, h // p, p, w // p, p, c).permute(0, 1, 3, 5, 2, 4)
        x = x.reshape(b, (h // p) * (w // p), c, p * p).float().div(255.0)
        x = (x - self.mean.view(1, 1, c, 1)) / self.std.view(1, 1, c, 1)
        return x.reshape(b, (h // p) * (w // p), c * p * p)

    def forward(self, pixels: Tensor) -> Tensor:
        """pixels: uint8 (B, H, W, 3) -> CLS embedding (B, width).

        The patch convolution (kernel = stride) is the matmul of each patch with its weight,
        computed as one; the last block computes the CLS token only, the one the embedding
        reads. The same functions as a convolution and a full last block, in another order
        of float sums."""
        conv = self.patch_embed
        x = F.linear(self.patches(pixels), conv.weight.reshape(conv.out_channels, -1), conv.bias)
        x = torch.cat([self.cls.expand(x.shape[0], -1, -1), x], dim=1) + self.pos
        *first, last = self.blocks
        for block in first:
            x = block(x)
        return self.norm(last.first_token(x)[:, 0])


class Projector(nn.Module):
    """MLP in -> hidden (BatchNorm1d, GELU) -> out, applied to any leading shape.

    `track_running_stats=False` is for a projector shared by several task heads (see
    `intact.models.multitask.TaskProjector`): its BatchNorm then keeps only the shared
    affine weight and bias, and each head brings its own running statistics through
    `project`, because one running average over every task's batches matches none of
    the per-task batch statistics the projector trains under."""

    def __init__(
        self, dim_in: int, hidden: int, dim_out: int, track_running_stats: bool = True
    ) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim_in, hidden)
        self.bn = nn.BatchNorm1d(hidden, track_running_stats=track_running_stats)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim_out)

    def forward(self, x: Tensor) -> Tensor:
        return self.project(x, self.bn)

    def project(self, x: Tensor, norm: Callable[[Tensor], Tensor]) -> Tensor:
        """The projector with `norm` in place of its BatchNorm (`self.bn` in `forward`)."""
        lead = x.shape[:-1]
        h = self.act(norm(self.fc1(x.reshape(-1, x.shape[-1]))))
        return self.fc2(h).reshape(*lead, -1)
