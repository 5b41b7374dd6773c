"""Deterministic training of one cell: seed everything, deterministic algorithms, math
attention, AdamW with linear warmup then cosine decay, gradient clipping, and one
checkpoint per epoch saved with its SHA-256 and its full resolved configuration.

Training resumes: beside every `epoch_{e}.pt` goes an `epoch_{e}.state.pt` holding what the
checkpoint deliberately leaves out (optimizer state, global step, every random generator),
so a process killed mid-run (a Ray task sent again) continues from its last completed epoch
and writes byte-identical checkpoints. The optimizer state stays out of the checkpoint
because evaluation ids hash the checkpoint bytes; a checkpoint must not change when only
the ability to resume is added.

Losses are reported through a callback (the orchestrator forwards them to MLflow) and
appended to `metrics.jsonl` in out_dir (one JSON row per report, for a tailing process);
this module never prints.
"""

from __future__ import annotations

import io
import json
import math
import os
import random
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any, TypedDict, Unpack

import numpy as np
import torch

from intact import numerics
from intact.contract import DIAG_PREFIX, METRICS_FILE, SHA256_SUFFIX, checkpoint_name, state_name
from intact.data.hdf5 import atomic_target
from intact.data.manifest import sha256_file, write_text_atomic
from intact.data.windows import action_stats, build_windows, gather_window
from intact.diagnostics import actor_diagnostics
from intact.distributed import TaskRanks
from intact.heap import keep_freed_memory
from intact.models.attention import dropout_keyed
from intact.models.multitask import MultiTaskWorldModel, head_config, head_state_dict
from intact.models.world import ModelConfig, WorldModel
from intact.objectives import Objective, compute_losses, skip_draws
from intact.provenance import code_identity, sha256_bytes
from intact.train_config import TrainConfig

CHECKPOINT_FORMAT = "intact-checkpoint/1"
STATE_FORMAT = "intact-train-state/1"
_STATE_NAME = re.compile(r"^epoch_(\d+)\.state\.pt$")

MetricsCallback = Callable[[int, int, dict[str, float]], None]


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    sha256: str
    epoch: int


@dataclass
class TrainResult:
    checkpoints: list[Checkpoint]
    seconds: float
    steps: int  # the global step reached, counted from the run's start even when resumed
    final_metrics: dict[str, float] = field(default_factory=dict)
    resumed_from: int = 0  # the epoch whose state the run continued from; 0 from scratch


def seed_everything(seed: int) -> None:
    """Seeds every generator the loop touches and forces deterministic kernels."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    numerics.deterministic_kernels()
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


def checkpoint_bytes(model: WorldModel, meta: dict[str, Any]) -> bytes:
    """The checkpoint file's exact bytes.

    Metadata is stored as one JSON string so `torch.load(weights_only=True)` can read it.
    Separate from writing so the training loop knows the digest before the file exists and
    can bind the training state (written first) to it."""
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
    return buf.getvalue()


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + SHA256_SUFFIX)


def write_checkpoint_bytes(path: Path, data: bytes) -> str:
    """Writes the file, then its `.sha256` sidecar, both atomically; returns the digest.

    The sidecar comes last, so a present, matching sidecar means the file is complete."""
    with atomic_target(path) as tmp:
        tmp.write_bytes(data)
    digest = sha256_bytes(data)
    write_text_atomic(_sidecar(path), f"{digest}  {path.name}\n")
    return digest


def save_checkpoint(path: Path, model: WorldModel, meta: dict[str, Any]) -> str:
    """Writes atomically (temp + rename) and returns the file's SHA-256."""
    return write_checkpoint_bytes(path, checkpoint_bytes(model, meta))


def load_checkpoint(
    path: str | Path, device: str = "cpu", task: str | None = None
) -> tuple[WorldModel, dict[str, Any]]:
    """Strict, weights-only load; returns the model in eval mode and its metadata.

    `task` picks the head of a multitask checkpoint (single-task ones ignore it)."""
    blob = torch.load(Path(path), map_location=device, weights_only=True)
    if blob.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an {CHECKPOINT_FORMAT} file (format={blob.get('format')!r})")
    meta = json.loads(blob["meta"])
    state = blob["state_dict"]
    if meta.get("multitask"):
        if task is None:
            raise ValueError(
                f"{path}: a multitask checkpoint needs a task ({sorted(meta['tasks'])})"
            )
        cfg = head_config({t: v["model"] for t, v in meta["tasks"].items()}, task)
        # the shared weights, the head's own, and the head's BatchNorm statistics as the
        # plain model's `projector.bn.*` (each task normalises with its own)
        state = head_state_dict(state, task)
        meta = {**meta, **meta["tasks"][task], "task": task}
    else:
        cfg = ModelConfig.from_dict(meta["model"])
    model = WorldModel(cfg)
    model.load_state_dict(state, strict=True)
    model.set_goal_intent(*trained_goal_intent(meta))
    return model.to(device).eval(), meta


def trained_goal_intent(meta: dict[str, Any]) -> tuple[str, int]:
    """(goal intent kind, H) of a checkpoint: its objective's coordinate and the number of
    transitions of its training windows, which the deployed waypoint divides by."""
    return str(meta["objective"]["goal_intent"]), int(meta["train"]["frames"]) - 1


def run_fingerprint(meta_base: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of everything a checkpoint's metadata holds besides
    epoch and step: model, train config, objective, seed, window count, action statistics,
    device, code and torch versions, dataset provenance.

    Why all of it, not only the configs: a resumed run must write the bytes an uninterrupted
    run would, and any difference in these fields would show up in the checkpoint (or in
    its weights), so a state file from any other run must never be picked up."""
    # meta_base records the science code's identity, not the commit: a commit of docs or
    # tests between a kill and the restart must not throw the finished epochs away.
    text = json.dumps(meta_base, sort_keys=True, separators=(",", ":"))
    return sha256_bytes(text.encode("utf-8"))


def state_path(out_dir: str | Path, epoch: int) -> Path:
    return Path(out_dir) / state_name(epoch)


def save_train_state(
    path: Path,
    *,
    epoch: int,
    step: int,
    fingerprint: str,
    checkpoints: dict[int, str],
    final_metrics: dict[str, float],
    opt: torch.optim.Optimizer,
    rng: np.random.Generator,
    sig_gen: torch.Generator,
    device: str,
) -> None:
    """Writes what resuming after `epoch` needs, atomically.

    Everything is a tensor, a plain container or a JSON string, so `torch.load` with
    `weights_only=True` reads it (no pickled objects to trust). `checkpoints` maps every
    epoch so far to its checkpoint digest; it binds this state to exactly those files."""
    blob: dict[str, Any] = {
        "format": STATE_FORMAT,
        "epoch": epoch,
        "step": step,
        "fingerprint": fingerprint,
        "checkpoints": json.dumps({str(e): d for e, d in sorted(checkpoints.items())}),
        "final_metrics": json.dumps(final_metrics, sort_keys=True),
        "optimizer": opt.state_dict(),
        "numpy_rng": json.dumps(rng.bit_generator.state, sort_keys=True),
        "sigreg_rng": sig_gen.get_state(),
        "torch_rng": torch.get_rng_state(),
        "python_random": json.dumps(random.getstate()),
    }
    if device.startswith("cuda"):
        blob["cuda_rng"] = torch.cuda.get_rng_state(device)
    buf = io.BytesIO()
    torch.save(blob, buf)
    with atomic_target(path) as tmp:
        tmp.write_bytes(buf.getvalue())


@dataclass
class _ResumePoint:
    epoch: int
    step: int
    checkpoints: dict[int, str]
    final_metrics: dict[str, float]
    model_state: dict[str, torch.Tensor]
    state: dict[str, Any]


def _read_sidecar(path: Path) -> str | None:
    try:
        return _sidecar(path).read_text(encoding="utf-8").split()[0]
    except (OSError, UnicodeDecodeError, IndexError):
        return None


def _read_resume_point(out: Path, epoch: int, fingerprint: str) -> _ResumePoint:
    """Reads and checks the state and checkpoints of `epoch`; raises if anything is off.

    Checked: the state's format, fingerprint and epoch; every checkpoint 1..epoch hashes to
    the digest the state recorded and to its sidecar (so the returned list is usable by
    callers); the latest checkpoint's format, epoch and step. Nothing is mutated here."""
    state = torch.load(state_path(out, epoch), map_location="cpu", weights_only=True)
    if state.get("format") != STATE_FORMAT or state.get("fingerprint") != fingerprint:
        raise ValueError("other format or other run")
    if int(state["epoch"]) != epoch:
        raise ValueError("epoch mismatch")
    digests = {int(e): str(d) for e, d in json.loads(state["checkpoints"]).items()}
    if sorted(digests) != list(range(1, epoch + 1)):
        raise ValueError("incomplete checkpoint list")
    for e in range(1, epoch):
        path = out / checkpoint_name(e)
        if not (sha256_file(path) == digests[e] == _read_sidecar(path)):
            raise ValueError(f"{path.name} does not match")
    path = out / checkpoint_name(epoch)
    data = path.read_bytes()
    if not (sha256_bytes(data) == digests[epoch] == _read_sidecar(path)):
        raise ValueError(f"{path.name} does not match")
    blob = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    meta = json.loads(blob["meta"])
    if blob.get("format") != CHECKPOINT_FORMAT or meta.get("epoch") != epoch:
        raise ValueError(f"{path.name}: not this epoch's checkpoint")
    if meta.get("step") != int(state["step"]):
        raise ValueError(f"{path.name}: step mismatch")
    return _ResumePoint(
        epoch=epoch,
        step=int(state["step"]),
        checkpoints=digests,
        final_metrics=json.loads(state["final_metrics"]),
        model_state=blob["state_dict"],
        state=state,
    )


def _restore(
    point: _ResumePoint,
    model: WorldModel,
    opt: torch.optim.Optimizer,
    rng: np.random.Generator,
    sig_gen: torch.Generator,
    device: str,
) -> None:
    """Puts weights, optimizer and all generators where they were after `point.epoch`."""
    st = point.state
    model.load_state_dict(point.model_state, strict=True)
    opt.load_state_dict(st["optimizer"])
    rng.bit_generator.state = json.loads(st["numpy_rng"])
    sig_gen.set_state(st["sigreg_rng"])
    torch.set_rng_state(st["torch_rng"])
    if device.startswith("cuda"):
        torch.cuda.set_rng_state(st["cuda_rng"], device)
    version, internal, gauss = json.loads(st["python_random"])
    random.setstate((version, tuple(internal), gauss))


def _state_epochs(out: Path, max_epoch: int) -> list[int]:
    """Epochs with a state file, newest first; temp files of atomic writes do not match."""
    if not out.is_dir():
        return []
    found = (_STATE_NAME.match(p.name) for p in out.iterdir())
    return sorted((int(m[1]) for m in found if m and 1 <= int(m[1]) <= max_epoch), reverse=True)


_Parts = tuple[torch.nn.Module, torch.optim.Optimizer, np.random.Generator, torch.Generator]


def _resume(
    out: Path, fingerprint: str, epochs: int, fresh: Callable[[], _Parts], device: str
) -> tuple[_ResumePoint | None, _Parts]:
    """The newest usable resume point with model, optimizer and generators restored to it,
    or (None, a fresh start).

    Each try starts from `fresh()` (which reseeds), so a restore that fails half-way leaves
    nothing behind. Any exception while reading or restoring only means "not this epoch":
    a killed process can leave any kind of garbage, and the fallback is always correct."""
    for epoch in _state_epochs(out, epochs):
        parts = fresh()
        try:
            point = _read_resume_point(out, epoch, fingerprint)
            _restore(point, *parts, device)
        except Exception:  # noqa: BLE001
            continue
        return point, parts
    return None, fresh()


def trim_metrics(path: Path, max_step: int) -> None:
    """Keeps only the rows of `path` with step <= max_step, rewriting it atomically.

    Why: rows a killed attempt logged after its last checkpoint are logged again by the
    resumed run; a half-written last line of a killed process is dropped the same way.
    From scratch (max_step 0) this empties the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        text = ""
    except (OSError, UnicodeDecodeError):
        text = None  # unreadable: rewrite from nothing
    kept = []
    for line in (text or "").splitlines():
        try:
            row = json.loads(line)
            keep = isinstance(row, dict) and int(row["step"]) <= max_step
        except (ValueError, KeyError, TypeError):
            keep = False
        if keep:
            kept.append(line + "\n")
    new = "".join(kept)
    if new != text:
        write_text_atomic(path, new)


@dataclass(frozen=True)
class TaskData:
    """One task's training data: the dataset arrays and the episodes of its train split."""

    name: str
    pixels: np.ndarray
    actions: np.ndarray
    ep_len: np.ndarray
    ep_offset: np.ndarray
    train_episodes: np.ndarray
    provenance: dict[str, Any] = field(default_factory=dict)


class _TrainInputs(TypedDict):
    model_cfg: ModelConfig
    train_cfg: TrainConfig
    objective: Objective
    seed: int
    out_dir: str | Path


class TrainArgs(_TrainInputs, total=False):
    """The keywords `train` and `train_multitask` share: the model, schedule and objective,
    the seed and where the checkpoints go (required), the provenance they record, who hears
    of metrics and checkpoints, the device and the CPU threads."""

    provenance: dict[str, Any] | None
    on_metrics: MetricsCallback | None
    on_checkpoint: Callable[[Checkpoint], None] | None
    device: str
    threads: int | None


def _check_args(args: TrainArgs) -> None:
    """A missing or unknown keyword is refused, as a spelled-out signature would."""
    missing = sorted(TrainArgs.__required_keys__ - set(args))
    unknown = sorted(set(args) - TrainArgs.__required_keys__ - TrainArgs.__optional_keys__)
    if missing or unknown:
        raise TypeError(f"training keywords: missing {missing}, unknown {unknown}")


def train(
    *,
    pixels: np.ndarray,
    actions: np.ndarray,
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    train_episodes: np.ndarray,
    **args: Unpack[TrainArgs],
) -> TrainResult:
    """Trains one single-task cell and writes `epoch_{e}.pt` (+ `.sha256`, + `.state.pt`)
    for every epoch.

    Resumes from the newest epoch in out_dir whose checkpoint, sidecar and state file are
    intact and belong to this very run (see `run_fingerprint`); anything else there is
    ignored, falling back to an older epoch or to scratch. Checkpoints of epochs already
    done are returned too, but `on_checkpoint` hears only of new ones. The result is the
    same, byte for byte, as one uninterrupted run."""
    data = TaskData("", pixels, actions, ep_len, ep_offset, train_episodes)
    return _train([data], False, args)


def train_multitask(
    *, tasks: list[TaskData], ranks: TaskRanks | None = None, **args: Unpack[TrainArgs]
) -> TrainResult:
    """Trains one shared-encoder cell over several tasks (see `MultiTaskWorldModel`).

    Every step takes one batch of `batch_size` windows from every task; the loss is the mean
    of the tasks' objectives. An epoch runs as many steps as the longest task's loader,
    shorter ones cycling through fresh permutations. The shared encoder + projector and each
    task's head are clipped separately. Each task keeps its own action dimension and action
    statistics; the checkpoint holds one evaluable head per task. Resumes like `train`.

    With `ranks`, this process is one rank of a task-per-rank group (`intact.distributed`):
    it trains its own tasks' heads, the shared gradients are summed over the group, and rank
    0 alone writes."""
    names = [t.name for t in tasks]
    if len(set(names)) != len(names) or not all(names):
        raise ValueError(f"multitask training needs distinct task names, got {names}")
    if ranks is not None:
        ranks.check(len(tasks))
    return _train(sorted(tasks, key=lambda t: t.name), True, args, ranks)


def _agree_start(
    ranks: TaskRanks, point: _ResumePoint | None, model: Any, opt: Any, rng: Any, sig_gen: Any
) -> _ResumePoint | None:
    """Rank 0's start (its resume point, model, optimizer and generators) on every rank."""
    mine = None
    if ranks.writer:
        mine = {
            "point": point,
            "model": {n: t.detach().cpu() for n, t in model.state_dict().items()},
            "opt": opt.state_dict(),
            "rng": rng.bit_generator.state,
            "sig_gen": sig_gen.get_state(),
        }
    got = ranks.from_writer(mine)
    if not ranks.writer:
        model.load_state_dict(got["model"])
        opt.load_state_dict(got["opt"])
        rng.bit_generator.state = got["rng"]
        sig_gen.set_state(got["sig_gen"])
    return got["point"]


def _merged(ranks: TaskRanks, last: dict[str, float]) -> dict[str, float]:
    """Every rank's logged terms in one row: the tasks' own, and the sum of the ranks'
    shares of the total loss (each rank's is its tasks' part)."""
    rows = ranks.gather(last)
    out: dict[str, float] = {}
    for row in rows:
        for k, v in row.items():
            if k == "total":
                out[k] = out.get(k, 0.0) + v
            else:
                out.setdefault(k, v)
    return out


@dataclass
class _Stream:
    """One task's batches for the epoch: a permutation of its windows, redrawn when spent."""

    index: Any
    n: int
    order: np.ndarray
    pos: int = 0

    def take(self, size: int, rng: np.random.Generator) -> np.ndarray:
        if self.pos + size > len(self.order):
            self.order, self.pos = rng.permutation(self.n), 0
        which = self.order[self.pos : self.pos + size]
        self.pos += size
        return which


def _diag_windows(n: int, count: int, seed: int) -> np.ndarray:
    """The fixed windows the end-of-epoch diagnostics measure, from their own generator
    (the training generator is never touched, so measuring changes no checkpoint)."""
    return np.sort(np.random.default_rng(seed).choice(n, size=min(n, count), replace=False))


@dataclass(frozen=True)
class _Run:
    """What stays fixed over one run: its inputs, each task's windows and action statistics,
    the model configs (each task keeps its own action dimension) and the schedule."""

    datas: list[TaskData]
    multitask: bool
    model_cfg: ModelConfig
    cfgs: dict[str, ModelConfig]
    train_cfg: TrainConfig
    objective: Objective
    seed: int
    out: Path
    device: str
    ranks: TaskRanks | None
    indexes: list[Any]
    stats: list[tuple[np.ndarray, np.ndarray]]
    n_windows: list[int]
    steps_per_epoch: int
    total: int
    warmup: int

    @property
    def writer(self) -> bool:
        """Whether this process writes (the only one, or rank 0 of a group)."""
        return self.ranks is None or self.ranks.writer

    def mine(self, k: int) -> bool:
        """Whether this process trains task k (every task, unless one rank of a group)."""
        return self.ranks is None or self.ranks.owns(k)


@dataclass
class _Loop:
    """What the loop advances: the model, optimizer and generators, the logging layout, and
    the checkpoints, step and last logged row so far."""

    model: torch.nn.Module
    opt: torch.optim.Optimizer
    rng: np.random.Generator
    sig_gen: torch.Generator
    heads: list[WorldModel]
    groups: list[list[torch.nn.Parameter]]
    prefixes: list[str]
    diag_rows: list[np.ndarray]
    digests: dict[int, str]
    checkpoints: list[Checkpoint]
    step: int
    last: dict[str, float]
    resumed_from: int


def _train(
    datas: list[TaskData], multitask: bool, args: TrainArgs, ranks: TaskRanks | None = None
) -> TrainResult:
    """The loop of `train` and `train_multitask`: set up, resume, then one epoch and one
    commit (checkpoint and state) per epoch still to run."""
    _check_args(args)
    t0 = time.perf_counter()
    threads = args.get("threads")
    if threads:
        torch.set_num_threads(threads)
    keep_freed_memory()
    run = _set_up(datas, multitask, args, ranks)
    meta_base = _meta_base(run, args.get("provenance"))
    fingerprint = run_fingerprint(meta_base)
    loop = _start(run, fingerprint)
    run.out.mkdir(parents=True, exist_ok=True)
    metrics_path = run.out / METRICS_FILE
    if run.writer:
        trim_metrics(metrics_path, loop.step)
    if loop.resumed_from >= run.train_cfg.epochs:
        return TrainResult(
            loop.checkpoints, time.perf_counter() - t0, loop.step, loop.last, loop.resumed_from
        )
    on_metrics, on_checkpoint = args.get("on_metrics"), args.get("on_checkpoint")
    with open(metrics_path if run.writer else os.devnull, "a", encoding="utf-8") as metrics_file:
        for epoch in range(loop.resumed_from + 1, run.train_cfg.epochs + 1):
            _epoch(run, loop, epoch, metrics_file, on_metrics)
            if run.writer:
                _commit(run, loop, epoch, meta_base, fingerprint, on_checkpoint)
    return TrainResult(
        loop.checkpoints, time.perf_counter() - t0, loop.step, loop.last, loop.resumed_from
    )


def _set_up(
    datas: list[TaskData], multitask: bool, args: TrainArgs, ranks: TaskRanks | None
) -> _Run:
    """Each task's training windows and action statistics, the model configs and the
    schedule's length."""
    train_cfg, objective = args["train_cfg"], args["objective"]
    # the objective fixes whether there is an actor, and the actor's ablation options
    model_cfg = ModelConfig.from_dict(
        {
            **args["model_cfg"].to_dict(),
            "has_actor": objective.has_actor,
            **objective.model_options(),
        }
    )
    cfgs: dict[str, ModelConfig] = {}
    indexes, stats = [], []
    for d in datas:
        indexes.append(
            build_windows(
                d.ep_len,
                d.ep_offset,
                d.train_episodes,
                train_cfg.frames,
                model_cfg.action_block,
                train_cfg.window_stride,
            )
        )
        rows = np.concatenate(
            [np.arange(d.ep_offset[e], d.ep_offset[e] + d.ep_len[e]) for e in d.train_episodes]
        )
        stats.append(action_stats(d.actions, rows))
        cfgs[d.name] = replace(model_cfg, action_dim=int(d.actions.shape[1]))
    if not multitask:  # each task keeps its own action dimension
        model_cfg = cfgs[datas[0].name]
    n_windows = [len(ix.starts) for ix in indexes]
    steps_per_epoch = max(1, max(n // train_cfg.batch_size for n in n_windows))
    if train_cfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, train_cfg.max_steps_per_epoch)
    total = steps_per_epoch * train_cfg.epochs
    return _Run(
        datas=datas,
        multitask=multitask,
        model_cfg=model_cfg,
        cfgs=cfgs,
        train_cfg=train_cfg,
        objective=objective,
        seed=args["seed"],
        out=Path(args["out_dir"]),
        device=args.get("device", "cpu"),
        ranks=ranks,
        indexes=indexes,
        stats=stats,
        n_windows=n_windows,
        steps_per_epoch=steps_per_epoch,
        total=total,
        warmup=max(1, math.ceil(train_cfg.warmup_frac * total)),
    )


def _fresh(run: _Run) -> _Parts:
    """A from-scratch start; reseeds first, so a failed restore leaves no trace."""
    seed_everything(run.seed)
    model: torch.nn.Module
    if run.multitask:
        model = MultiTaskWorldModel(run.cfgs)
        heads = [model.head(d.name) for d in run.datas]
    else:
        model = WorldModel(run.model_cfg)
        heads = [model]
    model = model.to(run.device)
    for head, (mean, std) in zip(heads, run.stats, strict=True):
        head.set_action_stats(torch.from_numpy(mean), torch.from_numpy(std))
    model.train()
    # `foreach`: the same per-tensor kernels as the default loop on a CPU (so the same
    # bytes), called from one list operation instead of ~10 Python calls per parameter
    opt = torch.optim.AdamW(
        model.parameters(),
        lr=run.train_cfg.lr,
        weight_decay=run.train_cfg.weight_decay,
        foreach=True,
    )
    sig_gen = torch.Generator(device=run.device).manual_seed(run.seed + 1)
    return model, opt, np.random.default_rng(run.seed), sig_gen


def _meta_base(run: _Run, provenance: dict[str, Any] | None) -> dict[str, Any]:
    """Everything a checkpoint's metadata holds besides epoch and step."""
    meta_base: dict[str, Any] = {
        "train": run.train_cfg.to_dict(),
        "objective": run.objective.to_dict(),
        "seed": run.seed,
        # the identity of the science code the checkpoint rests on (the job id hashes the
        # same), not the commit: a docs or orchestrator commit must not change the bytes
        # of a checkpoint whose id it leaves unchanged
        "code_version": code_identity().kinds["train"],
        "torch": torch.__version__,
        # the kernel set the weights were computed with (`intact.numerics`): in the run's
        # fingerprint, so no resume continues another class's state
        "numerics_class": numerics.current(run.device).numerics_class,
        "deterministic": True,
        "attention": "math",
        "device": run.device,
        "steps_per_epoch": run.steps_per_epoch,
    }
    if run.multitask:
        meta_base |= {
            "multitask": True,
            "tasks": {
                d.name: {
                    "model": run.cfgs[d.name].to_dict(),
                    "action_mean": st[0].tolist(),
                    "action_std": st[1].tolist(),
                    "windows": n,
                    **d.provenance,
                }
                for d, st, n in zip(run.datas, run.stats, run.n_windows, strict=True)
            },
        }
    else:
        meta_base |= {
            "model": run.model_cfg.to_dict(),
            "action_mean": run.stats[0][0].tolist(),
            "action_std": run.stats[0][1].tolist(),
            "windows": run.n_windows[0],
        }
    meta_base |= provenance or {}
    return meta_base


def _start(run: _Run, fingerprint: str) -> _Loop:
    """The loop's start: resumed from the newest usable epoch or fresh (on every rank of a
    group, rank 0's), with the heads deploying what the checkpoints will."""
    point, (model, opt, rng, sig_gen) = _resume(
        run.out, fingerprint, run.train_cfg.epochs, lambda: _fresh(run), run.device
    )
    if run.ranks is not None:  # every rank continues from rank 0's start, fresh or resumed
        point = _agree_start(run.ranks, point, model, opt, rng, sig_gen)
    digests = dict(point.checkpoints) if point else {}
    datas = run.datas
    heads: list[WorldModel] = (
        [model.head(d.name) for d in datas] if run.multitask else [model]  # type: ignore[attr-defined,list-item]
    )
    for head in heads:  # the in-memory model deploys what the checkpoint will
        head.set_goal_intent(run.objective.goal_intent, run.train_cfg.frames - 1)
    groups = (
        [model.shared_parameters(), *(model.task_parameters(d.name) for d in datas)]  # type: ignore[attr-defined]
        if run.multitask
        else [list(model.parameters())]
    )
    return _Loop(
        model=model,
        opt=opt,
        rng=rng,
        sig_gen=sig_gen,
        heads=heads,
        groups=groups,
        prefixes=[f"{d.name}/" for d in datas] if run.multitask else [""],
        diag_rows=[
            _diag_windows(n, run.train_cfg.diag_windows, run.seed + 7919 * (k + 1))
            for k, n in enumerate(run.n_windows)
        ],
        digests=digests,
        checkpoints=[
            Checkpoint(run.out / checkpoint_name(e), d, e) for e, d in sorted(digests.items())
        ],
        step=point.step if point else 0,
        last=dict(point.final_metrics) if point else {},
        resumed_from=point.epoch if point else 0,
    )


def _epoch(
    run: _Run,
    loop: _Loop,
    epoch: int,
    metrics_file: IO[str],
    on_metrics: MetricsCallback | None,
) -> None:
    """One epoch's optimiser steps, logging every `log_every` steps and at its end (with
    the diagnostics); a group's ranks agree on the shared weights at its end."""
    train_cfg = run.train_cfg
    shared = [loop.model.encoder, loop.model.projector] if run.ranks is not None else []  # type: ignore[union-attr]
    streams = [
        _Stream(ix, n, loop.rng.permutation(n))
        for ix, n in zip(run.indexes, run.n_windows, strict=True)
    ]
    for i in range(run.steps_per_epoch):
        terms, norms = _step(run, loop, streams)
        end = i == run.steps_per_epoch - 1
        if run.ranks is not None and end:
            run.ranks.check_shared(shared, epoch)
            run.ranks.average_buffers(shared)
            run.ranks.share_heads(loop.heads, loop.opt)
        if loop.step % train_cfg.log_every == 0 or end:
            loop.last = _logged(run, loop, terms, norms, end)
            row = {**loop.last, "step": loop.step, "epoch": epoch, "total_steps": run.total}
            metrics_file.write(json.dumps(row, sort_keys=True) + "\n")
            metrics_file.flush()
            if on_metrics and run.writer:
                on_metrics(loop.step, epoch, loop.last)


def _step(
    run: _Run, loop: _Loop, streams: list[_Stream]
) -> tuple[dict[str, torch.Tensor], list[torch.Tensor]]:
    """One optimiser step on one batch of every task; returns the loss terms and the
    gradient norms of the parameter groups (before clipping)."""
    train_cfg, opt = run.train_cfg, loop.opt
    for g in opt.param_groups:
        g["lr"] = train_cfg.lr * lr_factor(loop.step, run.total, run.warmup, train_cfg.schedule)
    loss, terms = _batch_loss(run, loop, streams)
    if run.multitask:
        terms["total"] = loss
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if run.ranks is not None:
        run.ranks.sum_grads(loop.groups[0])
    norms = [
        torch.nn.utils.clip_grad_norm_(ps, train_cfg.grad_clip, foreach=True) for ps in loop.groups
    ]
    opt.step()
    loop.step += 1
    return terms, norms


def _batch_loss(
    run: _Run, loop: _Loop, streams: list[_Stream]
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The mean of the tasks' objectives on their next batch, and every task's terms; a task
    another rank trains only makes its draws."""
    train_cfg, device = run.train_cfg, run.device
    terms: dict[str, torch.Tensor] = {}
    loss = torch.zeros((), device=device)
    for k, (d, stream, head, pre) in enumerate(
        zip(run.datas, streams, loop.heads, loop.prefixes, strict=True)
    ):
        which = stream.take(train_cfg.batch_size, loop.rng)
        if not run.mine(k):  # another rank's task: its draws, none of its work
            shape = (len(which), train_cfg.frames, run.cfgs[d.name].latent_dim)
            skip_draws(run.objective, shape, loop.sig_gen, train_cfg.sigreg_projections, device)
            continue
        frames, acts, prev = gather_window(
            d.pixels, d.actions, stream.index, which, train_cfg.frames, run.model_cfg.action_block
        )
        px = torch.from_numpy(frames).to(device)
        a = head.normalize_block(torch.from_numpy(acts).to(device))
        a_prev = head.normalize_block(torch.from_numpy(prev).to(device))
        with (
            torch.autocast(
                device_type=device.split(":")[0],
                dtype=torch.bfloat16,
                enabled=train_cfg.precision == "bf16",
            ),
            # the task's dropout masks from its own key: the same on whichever rank trains it
            dropout_keyed(head, (run.seed, loop.step, k), device),
        ):
            z = head.encode(px)
            losses = compute_losses(
                head,
                run.objective,
                z.float(),
                a,
                a_prev,
                loop.sig_gen,
                train_cfg.sigreg_projections,
            )
        loss = loss + losses.total / len(run.datas)
        terms |= {pre + k: v for k, v in losses.terms.items()}
    return loss, terms


def _logged(
    run: _Run,
    loop: _Loop,
    terms: dict[str, torch.Tensor],
    norms: list[torch.Tensor],
    end: bool,
) -> dict[str, float]:
    """The row a step logs: its terms, gradient norms and learning rate (a group's merged
    over its ranks), with the diagnostics at an epoch's end."""
    last = {k: float(v.detach()) for k, v in terms.items()}
    last["grad_norm"] = float(norms[0])
    multitask = run.multitask
    mine = [run.mine(k) for k in range(len(run.datas))]
    for pre, n_, m in zip(
        loop.prefixes if multitask else [], norms[1:], mine if multitask else [], strict=True
    ):
        if m:
            last[f"{pre}grad_norm"] = float(n_)
    if run.ranks is not None:
        last = _merged(run.ranks, last)
    last["lr"] = loop.opt.param_groups[0]["lr"]
    if end and run.writer:
        last |= _diagnostics(run, loop)
    return last


def _diagnostics(run: _Run, loop: _Loop) -> dict[str, float]:
    """The sharing diagnostics of every task head on its fixed windows."""
    out_d: dict[str, float] = {}
    train_cfg, objective, device = run.train_cfg, run.objective, run.device
    if not (train_cfg.diagnostics and objective.has_actor):
        return out_d
    loop.model.eval()
    for d, ix, head, rows_, pre in zip(
        run.datas, run.indexes, loop.heads, loop.diag_rows, loop.prefixes, strict=True
    ):
        frames, acts, prev = gather_window(
            d.pixels, d.actions, ix, rows_, train_cfg.frames, run.model_cfg.action_block
        )
        with torch.no_grad():
            z = head.encode(torch.from_numpy(frames).to(device)).float()
        a = head.normalize_block(torch.from_numpy(acts).to(device))
        a_prev = head.normalize_block(torch.from_numpy(prev).to(device))
        for k, v in actor_diagnostics(head, objective, z, a, a_prev).items():
            out_d[f"{DIAG_PREFIX}{pre}{k}"] = v
    loop.model.train()
    return out_d


def _commit(
    run: _Run,
    loop: _Loop,
    epoch: int,
    meta_base: dict[str, Any],
    fingerprint: str,
    on_checkpoint: Callable[[Checkpoint], None] | None,
) -> None:
    """Writes the epoch's state, then its checkpoint (so a checkpoint on disk always has
    its state beside it), and tells `on_checkpoint`."""
    model = loop.model
    model.eval()
    path = run.out / checkpoint_name(epoch)
    data = checkpoint_bytes(model, {**meta_base, "epoch": epoch, "step": loop.step})  # type: ignore[arg-type]
    model.train()
    loop.digests[epoch] = sha256_bytes(data)
    save_train_state(
        state_path(run.out, epoch),
        epoch=epoch,
        step=loop.step,
        fingerprint=fingerprint,
        checkpoints=loop.digests,
        final_metrics=loop.last,
        opt=loop.opt,
        rng=loop.rng,
        sig_gen=loop.sig_gen,
        device=run.device,
    )
    ckpt = Checkpoint(path=path, sha256=write_checkpoint_bytes(path, data), epoch=epoch)
    loop.checkpoints.append(ckpt)
    if on_checkpoint:
        on_checkpoint(ckpt)
