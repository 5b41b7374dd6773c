"""Deterministic training of one cell: seed everything, deterministic algorithms, math
attention, AdamW with linear warmup then cosine decay, gradient clipping, and one
checkpoint per epoch saved with its SHA-256 and its full resolved configuration.

Losses are reported through a callback (the orchestrator forwards them to MLflow); this
module never prints.
"""

from __future__ import annotations

import io
import json
import math
import os
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intact.configs import from_dict
from intact.data.hdf5 import atomic_target
from intact.data.manifest import write_text_atomic
from intact.data.windows import action_stats, build_windows, gather_window
from intact.models.world import ModelConfig, WorldModel
from intact.objectives import Objective, compute_losses
from intact.provenance import code_version, sha256_bytes

CHECKPOINT_FORMAT = "intact-checkpoint/1"

MetricsCallback = Callable[[int, int, dict[str, float]], None]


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

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        return from_dict(cls, d)


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    sha256: str
    epoch: int


@dataclass
class TrainResult:
    checkpoints: list[Checkpoint]
    seconds: float
    steps: int
    final_metrics: dict[str, float] = field(default_factory=dict)


def seed_everything(seed: int) -> None:
    """Seeds every generator the loop touches and forces deterministic kernels."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    if torch.backends.cudnn.is_available():
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


def lr_factor(step: int, total: int, warmup: int, schedule: str) -> float:
    if step < warmup:
        return (step + 1) / warmup
    if schedule == "constant":
        return 1.0
    progress = (step - warmup) / max(1, total - warmup)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def save_checkpoint(path: Path, model: WorldModel, meta: dict[str, Any]) -> str:
    """Writes atomically (temp + rename) and returns the file's SHA-256.

    Metadata is stored as one JSON string so `torch.load(weights_only=True)` can read it."""
    buf = io.BytesIO()
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "state_dict": state,
            "meta": json.dumps(meta, sort_keys=True),
        },
        buf,
    )
    data = buf.getvalue()
    with atomic_target(path) as tmp:
        tmp.write_bytes(data)
    digest = sha256_bytes(data)
    write_text_atomic(path.with_name(path.name + ".sha256"), f"{digest}  {path.name}\n")
    return digest


def load_checkpoint(path: str | Path, device: str = "cpu") -> tuple[WorldModel, dict[str, Any]]:
    """Strict, weights-only load; returns the model in eval mode and its metadata."""
    blob = torch.load(Path(path), map_location=device, weights_only=True)
    if blob.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an {CHECKPOINT_FORMAT} file (format={blob.get('format')!r})")
    meta = json.loads(blob["meta"])
    model = WorldModel(ModelConfig.from_dict(meta["model"]))
    model.load_state_dict(blob["state_dict"], strict=True)
    return model.to(device).eval(), meta


def train(
    *,
    pixels: np.ndarray,
    actions: np.ndarray,
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    train_episodes: np.ndarray,
    model_cfg: ModelConfig,
    train_cfg: TrainConfig,
    objective: Objective,
    seed: int,
    out_dir: str | Path,
    provenance: dict[str, Any] | None = None,
    on_metrics: MetricsCallback | None = None,
    on_checkpoint: Callable[[Checkpoint], None] | None = None,
    device: str = "cpu",
    threads: int | None = None,
) -> TrainResult:
    """Trains one cell from scratch and writes `epoch_{e}.pt` under out_dir for every epoch."""
    t0 = time.perf_counter()
    if threads:
        torch.set_num_threads(threads)
    if model_cfg.has_actor != objective.has_actor:
        model_cfg = ModelConfig.from_dict({**model_cfg.to_dict(), "has_actor": objective.has_actor})
    seed_everything(seed)
    out = Path(out_dir)
    block = model_cfg.action_block
    index = build_windows(
        ep_len, ep_offset, train_episodes, train_cfg.frames, block, train_cfg.window_stride
    )
    train_rows = np.concatenate(
        [np.arange(ep_offset[e], ep_offset[e] + ep_len[e]) for e in train_episodes]
    )
    a_mean, a_std = action_stats(actions, train_rows)

    model = WorldModel(model_cfg).to(device)
    model.set_action_stats(torch.from_numpy(a_mean), torch.from_numpy(a_std))
    model.train()
    opt = torch.optim.AdamW(
        model.parameters(), lr=train_cfg.lr, weight_decay=train_cfg.weight_decay
    )
    sig_gen = torch.Generator(device=device).manual_seed(seed + 1)
    rng = np.random.default_rng(seed)

    n_windows = len(index.starts)
    steps_per_epoch = max(1, n_windows // train_cfg.batch_size)
    if train_cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, train_cfg.max_steps_per_epoch)
    total = steps_per_epoch * train_cfg.epochs
    warmup = max(1, math.ceil(train_cfg.warmup_frac * total))
    autocast = train_cfg.precision == "bf16"

    meta_base = {
        "model": model_cfg.to_dict(),
        "train": train_cfg.to_dict(),
        "objective": objective.to_dict(),
        "seed": seed,
        "code_version": code_version(),
        "torch": torch.__version__,
        "deterministic": True,
        "attention": "math",
        "device": device,
        "action_mean": a_mean.tolist(),
        "action_std": a_std.tolist(),
        "windows": n_windows,
        "steps_per_epoch": steps_per_epoch,
        **(provenance or {}),
    }
    checkpoints: list[Checkpoint] = []
    step = 0
    last: dict[str, float] = {}
    for epoch in range(1, train_cfg.epochs + 1):
        order = rng.permutation(n_windows)
        for i in range(steps_per_epoch):
            which = order[i * train_cfg.batch_size : (i + 1) * train_cfg.batch_size]
            frames, acts, prev = gather_window(
                pixels, actions, index, which, train_cfg.frames, block
            )
            px = torch.from_numpy(frames).to(device)
            a = model.normalize_block(torch.from_numpy(acts).to(device))
            a_prev = model.normalize_block(torch.from_numpy(prev).to(device))
            for g in opt.param_groups:
                g["lr"] = train_cfg.lr * lr_factor(step, total, warmup, train_cfg.schedule)
            with torch.autocast(
                device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=autocast
            ):
                z = model.encode(px)
                losses = compute_losses(
                    model, objective, z.float(), a, a_prev, sig_gen, train_cfg.sigreg_projections
                )
            opt.zero_grad(set_to_none=True)
            losses.total.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), train_cfg.grad_clip)
            opt.step()
            step += 1
            if step % train_cfg.log_every == 0 or i == steps_per_epoch - 1:
                last = {k: float(v.detach()) for k, v in losses.terms.items()}
                last["grad_norm"] = float(grad_norm)
                last["lr"] = opt.param_groups[0]["lr"]
                if on_metrics:
                    on_metrics(step, epoch, last)
        model.eval()
        path = out / f"epoch_{epoch}.pt"
        digest = save_checkpoint(path, model, {**meta_base, "epoch": epoch, "step": step})
        model.train()
        ckpt = Checkpoint(path=path, sha256=digest, epoch=epoch)
        checkpoints.append(ckpt)
        if on_checkpoint:
            on_checkpoint(ckpt)
    return TrainResult(checkpoints, time.perf_counter() - t0, step, last)
