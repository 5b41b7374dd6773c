"""Named presets: a model architecture, a training schedule and a dataset size that fit
together.

- `paper`: the paper's single-task configuration (ViT-Tiny/14 at 224, 6-layer predictor,
  1024-wide 3-layer actor, batch 256, lr 5e-4, one epoch). Builds with the paper's
  parameter counts; meant for a GPU.
- `laptop`: chosen by measurement on a 2-core CPU so that data generation plus training of
  one TwoRoom cell takes under five minutes (see README, "Choosing the laptop preset").
- `paper-multitask`, `laptop-multitask`: the same architectures with one encoder shared by
  every task of a matrix and the paper's multitask schedule.
- `smoke`: a tiny model on 24 episodes, 2 x 3 steps: seconds per cell. It learns nothing; it
  checks that a matrix, an executor or a cluster works end to end before real runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from intact.data.config import DataConfig
from intact.models.config import ModelConfig
from intact.train_config import TrainConfig


@dataclass(frozen=True)
class Preset:
    name: str
    model: ModelConfig
    train: TrainConfig
    data: DataConfig = field(default_factory=DataConfig)
    # per-task replacements of `data` fields (episode lengths and collection differ by task)
    task_data: dict[str, dict[str, Any]] = field(default_factory=dict)
    # objective fields this preset changes from the cells' defaults (multitask: SIGReg 0.03)
    objective_defaults: dict[str, Any] = field(default_factory=dict)
    # whether a matrix on this preset trains one shared-encoder model over its tasks
    multitask: bool = False

    def data_for(self, task: str) -> DataConfig:
        over = self.task_data.get(task)
        return replace(self.data, **over) if over else self.data


# The public datasets' sizes (NOTES section 6): TwoRoom 10,000 episodes of at most 100 steps;
# Cube (OGBench's oracle) and Reacher (random policy) 10,000 x 200; PushT 18,685 training
# episodes of ~196 steps on average from an earlier expert set. Our PushT expert ends an
# episode when the T is placed, so its cap is 300 steps (the laptop preset's cap too).
PAPER = Preset(
    name="paper",
    model=ModelConfig(),
    train=TrainConfig(epochs=1, batch_size=256, lr=5e-4, weight_decay=1e-3, precision="bf16"),
    data=DataConfig(episodes=10_000, resolution=224, max_steps=100),
    task_data={
        "cube": {"max_steps": 200},
        "reacher": {"max_steps": 200},
        "pusht": {"episodes": 18_685, "max_steps": 300},
    },
)

# Chosen by measurement on 2 cores (goal_intact, Direct, official, 3 x 50 episodes; the
# README has the table): 32 px frames cut into 16 px patches (4 tokens + CLS) train TwoRoom
# better and 2.2x cheaper than 8 px patches (16 tokens): 88.7% against 73.3% Direct at 8
# epochs (training seed 0), 252 s against ~565 s per cell with two cells sharing the 2
# cores; 7 epochs give 88.0 / 86.0% on training seeds 0 / 42 (the demo's budget). Width 48
# trained as well as 64 and is faster; depth 2 lost ~40 points; batch 32 at the same
# number of steps reached 44%.
LAPTOP = Preset(
    name="laptop",
    model=ModelConfig(
        image_size=32,
        patch=16,
        enc_width=48,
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
        epochs=8,
        batch_size=64,
        lr=1e-3,
        weight_decay=1e-3,
        sigreg_projections=128,
        log_every=20,
    ),
    data=DataConfig(episodes=1000, resolution=32),
    # Sizes: Cube's MuJoCo frames cost ~36 ms a row (oracle step + render), Reacher's ~2 ms,
    # TwoRoom's ~0.1 ms. Cube's episode count is chosen on validation pairs
    # (`benchmarks.preset_probe`, goal_intact, training seed 0, train split, 9 epochs, Direct
    # on 3 x 30 validation pairs): 200 episodes 42.22% against 36.67% with 100 (README,
    # "Choosing the laptop presets on validation pairs").
    task_data={
        "reacher": {"episodes": 1000, "max_steps": 100},
        "cube": {"episodes": 200, "max_steps": 100, "source": {"style": "play"}},
        "pusht": {"episodes": 400, "max_steps": 300},  # the expert needs ~125 rows a task
    },
)

SMOKE = Preset(
    name="smoke",
    model=ModelConfig(
        image_size=32,
        patch=16,
        enc_width=32,
        enc_depth=1,
        enc_heads=2,
        latent_dim=16,
        proj_hidden=32,
        pred_depth=1,
        pred_heads=2,
        pred_dim_head=8,
        pred_mlp=32,
        pred_dropout=0.0,
        actor_width=32,
        actor_layers=2,
    ),
    train=TrainConfig(
        epochs=2,
        batch_size=16,
        lr=1e-3,
        weight_decay=1e-3,
        sigreg_projections=128,
        log_every=1,
        max_steps_per_epoch=3,
    ),
    data=DataConfig(episodes=24, resolution=32, pairs_per_seed=6),
)

# The paper's multitask configuration: ViT-Tiny/14 at 224 shared by the four tasks, batch
# 256 per task, constant lr 5e-4, weight decay 1e-3, SIGReg 0.03, five epochs. Meant for a GPU
# cluster; `benchmarks/train_step.py` measures it on CPU.
PAPER_MULTITASK = replace(
    PAPER,
    name="paper-multitask",
    train=replace(PAPER.train, epochs=5, schedule="constant", warmup_frac=0.0),
    objective_defaults={"sigreg_weight": 0.03},
    multitask=True,
)

# The laptop model shared by four tasks, with the paper's multitask schedule (constant lr,
# SIGReg 0.03). A step takes 32 windows from each task (~0.2 s on 2 threads, ~2x a laptop
# step), so a cell runs 3 capped epochs of 300 steps; Cube's data is the costly part
# (~36 ms a row), so it gets 150 episodes.
LAPTOP_MULTITASK = replace(
    LAPTOP,
    name="laptop-multitask",
    train=replace(
        LAPTOP.train,
        epochs=3,
        batch_size=32,
        schedule="constant",
        warmup_frac=0.0,
        max_steps_per_epoch=300,
    ),
    task_data={**LAPTOP.task_data, "cube": {**LAPTOP.task_data["cube"], "episodes": 150}},
    objective_defaults={"sigreg_weight": 0.03},
    multitask=True,
)

PRESETS: dict[str, Preset] = {
    p.name: p for p in (PAPER, LAPTOP, SMOKE, PAPER_MULTITASK, LAPTOP_MULTITASK)
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; allowed: {sorted(PRESETS)}") from None
