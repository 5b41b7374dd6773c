"""The shared multitask world model: one encoder + projector, one head set per task.

Each task keeps its own Forward Predictor, action embedder, prediction projector and INTACT
Predictor, at its own action dimension: heterogeneous actions are never zero-padded into
one space. A head is a complete `WorldModel` whose encoder and projector are the shared
modules, so planners and the evaluator use a task's head exactly as a single-task model,
and a head's keys (`heads.<task>.*`) with the shared `encoder.*` and `projector.*` load
into a plain `WorldModel` (see `head_state_dict` and `intact.train.load_checkpoint`).

The shared projector's BatchNorm is the one place where sharing the weights is not enough:
training calls the projector once per task per step, so each task trains under its own
batch statistics, and a single running average blended over the tasks would normalise
every task wrongly in eval mode (measured on TwoRoom + Reacher at smoke size: eval latents
more than 100x their norm away from the train-mode ones). So the affine weight and bias
and both Linear layers are shared, and each head keeps its own running statistics
(`TaskProjector`), updated only by its own task's batches.
"""

from __future__ import annotations

from dataclasses import replace

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from intact.models.encoder import Projector, ViTEncoder
from intact.models.world import ModelConfig, WorldModel

# The fields every task must agree on: they define the shared encoder and latent.
SHARED_FIELDS = ("image_size", "patch", "enc_width", "enc_depth", "enc_heads", "latent_dim")

# A head's own BatchNorm buffers, named as in `nn.BatchNorm1d`.
BN_STATS = ("running_mean", "running_var", "num_batches_tracked")


class TaskProjector(nn.Module):
    """One task's view of the shared `Projector`: the shared Linear layers and BatchNorm
    weight and bias, with this task's own BatchNorm running statistics.

    It computes exactly what `nn.BatchNorm1d` computes, with its own buffers: train mode
    normalises with the batch's statistics and moves the running ones by the shared
    BatchNorm's momentum (counting `num_batches_tracked`), eval mode normalises with the
    running ones. A plain `WorldModel`'s `projector.bn.*` buffers therefore take this
    module's buffers unchanged, and the head evaluates identically there.

    The shared projector is a reference, not a submodule (as the shared encoder is in a
    head), so its parameters appear once, under the multitask model's `projector.*`; this
    module registers only its three buffers (`heads.<task>.projector.<buffer>`)."""

    def __init__(self, shared: Projector) -> None:
        super().__init__()
        bn = shared.bn
        if bn.track_running_stats:
            raise ValueError("the shared projector must be built with track_running_stats=False")
        self.__dict__["shared"] = shared  # a reference, not a submodule
        w = bn.weight
        self.register_buffer("running_mean", torch.zeros(bn.num_features, device=w.device))
        self.register_buffer("running_var", torch.ones(bn.num_features, device=w.device))
        self.register_buffer("num_batches_tracked", torch.tensor(0, device=w.device))

    def parameters(self, recurse: bool = True):  # type: ignore[override]
        """The shared projector's parameters, the ones this module computes with (so a
        head's `backbone_parameters` still counts them). A parent's `parameters()` never
        calls this: it walks registered submodules' own parameters, and this module has
        none, so the multitask model lists each shared parameter once."""
        return self.shared.parameters(recurse)

    def _norm(self, x: Tensor) -> Tensor:
        bn = self.shared.bn
        factor = 0.0 if bn.momentum is None else bn.momentum
        if self.training:
            self.num_batches_tracked.add_(1)
            if bn.momentum is None:  # a cumulative average, as nn.BatchNorm1d does
                factor = 1.0 / float(self.num_batches_tracked)
        return F.batch_norm(
            x,
            self.running_mean,
            self.running_var,
            bn.weight,
            bn.bias,
            self.training,
            factor,
            bn.eps,
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.shared.project(x, self._norm)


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
        self.projector = Projector(
            first.enc_width, first.proj_hidden, first.latent_dim, track_running_stats=False
        )
        heads = {}
        for t in tasks:
            head = WorldModel(cfgs[t], self.encoder, self.projector)
            # The head holds the shared projector as a bare reference; put its own
            # TaskProjector there instead, registered, so the head's BatchNorm statistics
            # are in its state_dict and follow `.to()` and `.train()` / `.eval()`.
            del head.__dict__["projector"]
            head.projector = TaskProjector(self.projector)
            heads[t] = head
        self.heads = nn.ModuleDict(heads)

    def head(self, task: str) -> WorldModel:
        try:
            return self.heads[task]  # type: ignore[return-value]
        except KeyError:
            raise ValueError(f"no head for task {task!r}; this model has {self.tasks}") from None

    def shared_parameters(self) -> list[nn.Parameter]:
        return [*self.encoder.parameters(), *self.projector.parameters()]

    def task_parameters(self, task: str) -> list[nn.Parameter]:
        """A head's own parameters (a head does not register the shared modules, and its
        `TaskProjector` holds buffers only)."""
        return list(self.head(task).parameters())

    def encode(self, pixels: Tensor, task: str | None = None) -> Tensor:
        """Latents through `task`'s head (the first task's by default): in eval mode they
        depend on the task, whose BatchNorm running statistics normalise them."""
        return self.head(self.tasks[0] if task is None else task).encode(pixels)


def head_state_dict(state: dict[str, Tensor], task: str) -> dict[str, Tensor]:
    """The state dict of a plain `WorldModel` for `task`'s head of a multitask state dict.

    The shared `encoder.*` and `projector.*` keys are kept, the head's `heads.<task>.*`
    keys lose their prefix, and the head's own BatchNorm statistics
    (`heads.<task>.projector.running_mean`, ...) become `projector.bn.running_mean`, ...,
    so the plain model normalises as the head does. A checkpoint written before the heads
    had their own statistics has `projector.bn.*` buffers instead, which are kept as they
    are (the blended statistics its evaluations used)."""
    prefix = f"heads.{task}."
    out = {k: v for k, v in state.items() if k.startswith(("encoder.", "projector."))}
    for k, v in state.items():
        if k.startswith(prefix):
            out[k[len(prefix) :]] = v
    for name in BN_STATS:
        own = out.pop(f"projector.{name}", None)
        if own is not None:
            out[f"projector.bn.{name}"] = own
    return out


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
