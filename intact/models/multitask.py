"""The shared multitask world model: one encoder + projector, one head set per task.

Each task keeps its own Forward Predictor, action embedder, prediction projector and INTACT
Predictor, at its own action dimension: heterogeneous actions are never zero-padded into
one space. A head is a complete `WorldModel` whose encoder and projector are the shared
modules, so planners and the evaluator use a task's head exactly as a single-task model,
and a head's keys (`heads.<task>.*`) with the shared `encoder.*` and `projector.*` load
into a plain `WorldModel` (see `intact.train.load_checkpoint`).
"""

from __future__ import annotations

from dataclasses import replace

from torch import Tensor, nn

from intact.models.encoder import Projector, ViTEncoder
from intact.models.world import ModelConfig, WorldModel

# The fields every task must agree on: they define the shared encoder and latent.
SHARED_FIELDS = ("image_size", "patch", "enc_width", "enc_depth", "enc_heads", "latent_dim")


class MultiTaskWorldModel(nn.Module):
    def __init__(self, cfgs: dict[str, ModelConfig]) -> None:
        super().__init__()
        if not cfgs:
            raise ValueError("a multitask model needs at least one task")
        tasks = sorted(cfgs)
        first = cfgs[tasks[0]]
        for t in tasks[1:]:
            diff = [f for f in SHARED_FIELDS if getattr(cfgs[t], f) != getattr(first, f)]
            if diff:
                raise ValueError(f"task {t!r} differs from {tasks[0]!r} in shared fields {diff}")
        self.tasks = tasks
        self.encoder = ViTEncoder(
            first.image_size, first.patch, first.enc_width, first.enc_depth, first.enc_heads
        )
        self.projector = Projector(first.enc_width, first.proj_hidden, first.latent_dim)
        self.heads = nn.ModuleDict(
            {t: WorldModel(cfgs[t], self.encoder, self.projector) for t in tasks}
        )

    def head(self, task: str) -> WorldModel:
        try:
            return self.heads[task]  # type: ignore[return-value]
        except KeyError:
            raise ValueError(f"no head for task {task!r}; this model has {self.tasks}") from None

    def shared_parameters(self) -> list[nn.Parameter]:
        return [*self.encoder.parameters(), *self.projector.parameters()]

    def task_parameters(self, task: str) -> list[nn.Parameter]:
        """A head's own parameters (a head does not register the shared modules)."""
        return list(self.head(task).parameters())

    def encode(self, pixels: Tensor) -> Tensor:
        return self.head(self.tasks[0]).encode(pixels)


def head_config(cfgs: dict[str, dict], task: str) -> ModelConfig:
    """A task head's model configuration from a multitask checkpoint's metadata."""
    try:
        return ModelConfig.from_dict(cfgs[task])
    except KeyError:
        raise ValueError(
            f"this multitask checkpoint has no head for task {task!r}; it has {sorted(cfgs)}"
        ) from None


def task_configs(base: ModelConfig, action_dims: dict[str, int]) -> dict[str, ModelConfig]:
    return {t: replace(base, action_dim=int(d)) for t, d in sorted(action_dims.items())}
