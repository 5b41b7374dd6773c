"""`TrainConfig`: a cell's training schedule, apart from the training loop so that a preset
or a matrix can be resolved without importing torch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from intact.axes import TRAIN_SPLITS
from intact.configs import from_dict


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 1
    batch_size: int = 256
    lr: float = 5e-4
    weight_decay: float = 1e-3
    warmup_frac: float = 0.01
    schedule: str = "cosine"  # or "constant" (multitask)
    grad_clip: float = 1.0
    frames: int = 6  # window of H + 1 frames (paper H = 5)
    window_stride: int = 1
    sigreg_projections: int = 1024
    precision: str = "fp32"  # or "bf16" autocast
    log_every: int = 10
    max_steps_per_epoch: int | None = None
    # sharing diagnostics (intact.diagnostics) on this many fixed windows per epoch end
    diagnostics: bool = True
    diag_windows: int = 64
    split: str = "all"  # one of TRAIN_SPLITS

    def __post_init__(self) -> None:
        if self.split not in TRAIN_SPLITS:
            raise ValueError(f"split must be one of {list(TRAIN_SPLITS)}, got {self.split!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        return from_dict(cls, d)
