"""Named presets: a model architecture, a training schedule and a dataset size that fit
together.

- `paper`: the paper's single-task configuration (ViT-Tiny/14 at 224, 6-layer predictor,
  1024-wide 3-layer actor, batch 256, lr 5e-4, one epoch). Builds with the paper's
  parameter counts; meant for a GPU.
- `laptop`: chosen by measurement on a 2-core CPU so that data generation plus training of
  one TwoRoom cell takes under five minutes (see README, "Choosing the laptop preset").
"""

from __future__ import annotations

from dataclasses import dataclass, field

from intact.models.world import ModelConfig
from intact.train import TrainConfig


@dataclass(frozen=True)
class DataConfig:
    episodes: int = 10_000
    resolution: int = 224
    max_steps: int = 100
    noise_std: float | None = None  # None: the expert's default
    pairs_per_seed: int = 100


@dataclass(frozen=True)
class Preset:
    name: str
    model: ModelConfig
    train: TrainConfig
    data: DataConfig = field(default_factory=DataConfig)


PAPER = Preset(
    name="paper",
    model=ModelConfig(),
    train=TrainConfig(epochs=1, batch_size=256, lr=5e-4, weight_decay=1e-3, precision="bf16"),
    data=DataConfig(episodes=10_000, resolution=224),
)

LAPTOP = Preset(
    name="laptop",
    model=ModelConfig(
        image_size=64,
        patch=16,
        enc_width=64,
        enc_depth=3,
        enc_heads=4,
        latent_dim=64,
        proj_hidden=256,
        pred_depth=2,
        pred_heads=4,
        pred_dim_head=16,
        pred_mlp=256,
        pred_dropout=0.0,
        actor_width=256,
        actor_layers=3,
    ),
    train=TrainConfig(
        epochs=2,
        batch_size=64,
        lr=1e-3,
        weight_decay=1e-3,
        sigreg_projections=128,
        log_every=20,
    ),
    data=DataConfig(episodes=300, resolution=64),
)

PRESETS: dict[str, Preset] = {p.name: p for p in (PAPER, LAPTOP)}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; allowed: {sorted(PRESETS)}") from None
