"""`DataConfig`: everything a dataset's bytes depend on besides its task, seed and code.

It lives beside the data code rather than in `intact.presets` because a dataset job's
identity is what its run function imports (`intact.provenance`): the presets module also
names models and training schedules, and widening a preset's model must not re-run a single
dataset."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from intact.data.manifest import SPLIT_FRACTIONS


@dataclass(frozen=True)
class DataConfig:
    episodes: int = 10_000
    resolution: int = 224
    max_steps: int = 100
    noise_std: float | None = None  # None: the expert's default
    pairs_per_seed: int = 100
    source: dict[str, Any] = field(default_factory=dict)  # the task's data-source options
    split: tuple[float, float, float] = SPLIT_FRACTIONS

    def source_kwargs(self) -> dict[str, Any]:
        kw = dict(self.source)
        if self.noise_std is not None:
            kw.setdefault("noise_std", self.noise_std)
        return kw

    def to_dict(self) -> dict[str, Any]:
        """Plain values (the split as a list), as a job config and MLflow carry them."""
        return {
            "episodes": self.episodes,
            "resolution": self.resolution,
            "max_steps": self.max_steps,
            "noise_std": self.noise_std,
            "pairs_per_seed": self.pairs_per_seed,
            "source": dict(self.source),
            "split": list(self.split),
        }
