"""The built-in job kinds, dataset -> train -> evaluate, each as one object the orchestrator
calls: it validates its part of a matrix, resolves it to canonical values (defaults filled,
nothing left to look up later), builds the config a job's id hashes, runs a job from that
config and its inputs, and estimates its cost.

The orchestrator imports this interface (through `intact.kinds`) and none of the registries
behind it: the presets, cells, planners, tasks and protocols are looked up here and only
here. A job's `run` rebuilds every value it needs from its config, so what a worker does
is exactly what the id says (`tests/test_builtin_kinds.py` checks, for every shipped matrix,
that the rebuilt values equal the resolved ones).

Every problem goes to `fail(path, problem, allowed)` with its full matrix path, so the
orchestrator reports all of them at once with file, line and key.

This module is an interface module (`intact.provenance.INTERFACE_MODULES`): it resolves and
delegates, and a job's id rests on the run module it delegates to (`intact.jobs.*`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

from intact.kinds import Fail, Path_, each_once

if TYPE_CHECKING:
    from intact.cells import Objective
    from intact.data.collect import GeneratedDataset
    from intact.data.config import DataConfig
    from intact.distributed import TaskRanks
    from intact.presets import Preset
    from intact.train import MetricsCallback, TrainConfig, TrainResult


def non_default(values: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """Only the entries that differ from their defaults (unknown keys are kept)."""
    return {k: v for k, v in sorted(values.items()) if k not in defaults or defaults[k] != v}


def resolved_values(value: Any) -> dict[str, Any]:
    """A resolved config dataclass as the values that differ from the class's own defaults:
    what an id hashes, so a field added with a default that keeps today's behaviour keeps
    every id, and two presets that resolve alike share their jobs."""
    return non_default(value.to_dict(), type(value)().to_dict())


SEED_MAX = 2**32 - 1  # numpy's and torch's seeds are unsigned 32-bit


def seed_range(path: Path_, seeds: list[int], fail: Fail, item: bool = True) -> None:
    for i, s in enumerate(seeds):
        if not 0 <= s <= SEED_MAX:
            fail(path + ((i,) if item else ()), f"seed {s} is out of range", f"0 to {SEED_MAX}")


# -- dataset ------------------------------------------------------------------------------------
class DatasetKind:
    """One task's expert data from a resolved `DataConfig`. Its config is the task, the data
    seed and the `DataConfig` values that differ from the class's defaults, never a preset's
    name: widening a preset's model keeps every dataset."""

    name = "dataset"

    def validate(self, tasks: list[str], data_seed: int, fail: Fail) -> None:
        from intact.tasks import TASKS

        each_once(fail, ("tasks",), tasks, TASKS)
        seed_range(("data", "seed"), [data_seed], fail, item=False)

    def resolve(self, preset: Preset, tasks: list[str], episodes: int | None) -> dict[str, Any]:
        """task -> its `DataConfig`: the preset's for that task, `episodes` replaced."""
        from dataclasses import replace

        data = {t: preset.data_for(t) for t in tasks}
        if episodes is not None:
            data = {t: replace(d, episodes=episodes) for t, d in data.items()}
        return data

    def config(self, task: str, seed: int, data: DataConfig) -> dict[str, Any]:
        return {"task": task, "seed": seed, "data": resolved_values(data)}

    def data(self, config: dict[str, Any]) -> DataConfig:
        """The `DataConfig` a config stands for."""
        from intact.data.config import DataConfig

        values = dict(config.get("data", {}))
        if "split" in values:
            values["split"] = tuple(values["split"])
        return DataConfig(**values)

    def run(
        self,
        config: dict[str, Any],
        out_dir: str | Path,
        *,
        workers: int = 1,
        progress: Callable[[int, int], None] | None = None,
    ) -> GeneratedDataset:
        from intact.jobs import dataset

        return dataset.run(
            out_dir, task=config["task"], data=self.data(config), seed=config["seed"],
            workers=workers, progress=progress,
        )  # fmt: skip

    def core_s(self, config: dict[str, Any]) -> float | None:
        from intact import costs

        d = self.data(config)
        return costs.dataset_cost(config["task"], d.episodes, d.max_steps, d.resolution).core_s


def _same_class_as_committed(out_dir: Path, here: str) -> None:
    """A cell never continues on another numerics class: the epochs it has committed say
    which class computed them (their metadata), and a process of another class is refused
    before it trains a step (a fresh start would mix the two under one id)."""
    import json
    import re

    import torch

    from intact.numerics import NumericsMismatch

    named = re.compile(r"epoch_\d+\.pt")
    found = (
        sorted(p for p in out_dir.iterdir() if named.fullmatch(p.name)) if out_dir.is_dir() else []
    )
    for path in found:
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            cls = json.loads(blob["meta"]).get("numerics_class")
        except Exception:  # noqa: BLE001 - a damaged file is the resume logic's to judge
            continue
        if cls is not None and cls != here:
            raise NumericsMismatch(
                f"{path}: computed with numerics {cls}; this process computes with {here}. "
                f"A cell never continues on another class: run it where the class is {cls}, "
                "or remove its checkpoints to train it again from scratch"
            )
        return


# -- train --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObjectiveSetting:
    """One objective-axis value: its cell, the options that differ from the cell's defaults
    (preset defaults, variant options and `objective_overrides` applied), and the resolved
    objective training runs."""

    name: str
    base: str
    options: dict[str, Any]
    objective: Objective


@dataclass(frozen=True)
class Training:
    """A matrix's training block, resolved: the preset, its schedule with the matrix's
    overrides (and those that differ from the preset), every objective on the axis, and
    whether the cells share one encoder over the tasks."""

    preset: Preset
    train: TrainConfig
    train_overrides: dict[str, Any]
    objectives: dict[str, ObjectiveSetting]
    multitask: bool


# What each training override may hold. The types are `intact.train.TrainConfig`'s; the
# ranges and choices are what its loop accepts (lr_factor's schedules, the autocast
# precisions): a wrong value is refused here, before a job fails on it or, worse, runs.
_POSITIVE_INT = ("epochs", "batch_size", "window_stride", "sigreg_projections", "log_every",
                 "diag_windows", "max_steps_per_epoch")  # fmt: skip
_CHOICES = {"schedule": ("cosine", "constant"), "precision": ("fp32", "bf16")}
# TrainConfig fields a training block sets by a key of its own, never by `train.overrides`
# (nor by a search's `train.<override>` dimension)
_OWN_KEYS = {"split": ("the training split is a key of its own", "train.split: all | train")}


def check_train_overrides(overrides: dict[str, Any], fail: Fail) -> None:
    """Types, ranges and choices of `train.overrides` (unknown keys are TrainConfig's)."""
    from intact.train_config import TrainConfig

    types = {f.name: str(f.type) for f in fields(TrainConfig)}
    for key, v in overrides.items():
        path = ("train", "overrides", key)
        kind = types.get(key)
        if key in _OWN_KEYS:
            fail(path, *_OWN_KEYS[key])
            continue
        if kind is None:
            continue  # TrainConfig.from_dict names the allowed keys
        if v is None and "None" not in kind:
            fail(path, "may not be null", kind)
            continue
        if v is None:
            continue
        if kind.startswith("int") and (isinstance(v, bool) or not isinstance(v, int)):
            fail(path, f"expected an integer, got {v!r}", "an integer")
        elif kind == "float" and (isinstance(v, bool) or not isinstance(v, int | float)):
            fail(path, f"expected a number, got {v!r}", "a number")
        elif kind == "bool" and not isinstance(v, bool):
            fail(path, f"expected true or false, got {v!r}", "true, false")
        elif kind == "str" and not isinstance(v, str):
            fail(path, f"expected a string, got {v!r}", ", ".join(_CHOICES.get(key, ())))
        elif key in _CHOICES and v not in _CHOICES[key]:
            fail(path, f"unknown {key} {v!r}", ", ".join(_CHOICES[key]))
        elif key in _POSITIVE_INT and v < 1:
            fail(path, f"must be >= 1, got {v}", ">= 1")
        elif key == "frames" and v < 2:
            fail(path, f"a window needs at least 2 frames, got {v}", ">= 2")
        elif key in ("lr", "grad_clip") and not v > 0:
            fail(path, f"must be > 0, got {v}", "> 0")
        elif key == "weight_decay" and v < 0:
            fail(path, f"must be >= 0, got {v}", ">= 0")
        elif key == "warmup_frac" and not 0 <= v < 1:
            fail(path, f"must be in [0, 1), got {v}", "0 <= warmup_frac < 1")


# The architecture a matrix may size per block (`train.model`), as the laptop matrices tune
# PushT's patch: the image size and action shapes follow the data, the actor's sharing and
# conditioning are objective options.
MODEL_OVERRIDES: tuple[str, ...] = (
    "patch", "enc_width", "enc_depth", "enc_heads", "latent_dim", "proj_hidden", "pred_depth",
    "pred_heads", "pred_dim_head", "pred_mlp", "pred_dropout", "actor_width", "actor_layers",
)  # fmt: skip


def _model_overrides(preset: Preset, model: dict[str, Any], fail: Fail) -> Preset:
    """The preset with `train.model`'s architecture values (checked: known keys, their
    types, whole patches); its name stays, the model values are in every job's config."""
    from dataclasses import fields, replace

    from intact.models.config import ModelConfig

    if not model:
        return preset
    types = {f.name: str(f.type) for f in fields(ModelConfig)}
    good: dict[str, Any] = {}
    for key, v in model.items():
        path = ("train", "model", key)
        if key not in MODEL_OVERRIDES:
            fail(path, "unknown or fixed model key", ", ".join(MODEL_OVERRIDES))
        elif types[key] == "int" and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            fail(path, f"expected a positive integer, got {v!r}", "an integer >= 1")
        elif types[key] == "float" and (isinstance(v, bool) or not isinstance(v, int | float)
                                        or not 0 <= v < 1):  # fmt: skip
            fail(path, f"expected a rate in [0, 1), got {v!r}", "0 <= value < 1")
        else:
            good[key] = v
    size = preset.model.image_size
    patch = good.get("patch", preset.model.patch)
    if size % patch:
        fail(("train", "model", "patch"), f"{patch} does not divide the {size} px frames",
             f"a divisor of {size}")  # fmt: skip
        good.pop("patch", None)
    return replace(preset, model=replace(preset.model, **good))


# torch's intra-op thread count changes the order of float reductions (MKL GEMM, ATen
# kernels split their work by thread), so a training job's checkpoint bytes depend on it:
# it is part of the job's config, and both executors train with exactly that many threads.
# The default stays out of the config (and so out of the id).
DEFAULT_THREADS = 1


class TrainKind:
    """One cell (or one shared-encoder cell over several tasks) from a resolved model,
    schedule and objective."""

    name = "train"

    def preset(self, name: str, fail: Fail) -> Preset | None:
        """The preset named `train.preset`; None (and a problem) if there is none."""
        from intact.presets import PRESETS

        if name not in PRESETS:
            fail(("train", "preset"), f"unknown preset {name!r}", ", ".join(sorted(PRESETS)))
            return None
        return PRESETS[name]

    def resolve(
        self,
        preset: Preset,
        *,
        seeds: list[int],
        objectives: list[str],
        overrides: dict[str, Any],
        variants: dict[str, dict[str, Any]],
        objective_overrides: dict[str, dict[str, Any]],
        multitask: bool | None,
        fail: Fail,
        model: dict[str, Any] | None = None,
        split: str = "all",
    ) -> Training:
        """`split`: the episodes the cells train on (`intact.axes.TRAIN_SPLITS`), the
        block's `train.split`."""
        from intact.train_config import TrainConfig

        preset = _model_overrides(preset, model or {}, fail)
        each_once(fail, ("train", "axes", "seed"), seeds, None)
        seed_range(("train", "axes", "seed"), seeds, fail)
        check_train_overrides(overrides, fail)
        try:
            train = TrainConfig.from_dict({**preset.train.to_dict(), **overrides, "split": split})
        except (TypeError, ValueError) as exc:
            fail(("train", "overrides"), str(exc))
            train = preset.train
        settings = _objectives(preset, objectives, variants, objective_overrides, fail)
        shared = multitask if multitask is not None else preset.multitask
        return Training(
            preset=preset,
            train=train,
            train_overrides=non_default(dict(overrides), preset.train.to_dict()),
            objectives=settings,
            multitask=bool(shared),
        )

    def config(
        self,
        training: Training,
        objective: str,
        seed: int,
        *,
        threads: int,
        device: str | None,
        workers: int = 1,
    ) -> dict[str, Any]:
        """A training job's canonical config, from resolved values: the model and the
        schedule (as they differ from the config classes' defaults), the objective's cell,
        name and options, the seed, torch's thread count unless it is the default one, the
        device when it is a GPU, and the workers when more than one trains it (sums over
        ranks change float order, so the bytes: `intact.distributed`). The preset's name
        stays because the checkpoint records it (it is part of its bytes)."""
        o = training.objectives[objective]
        cfg: dict[str, Any] = {
            "preset": training.preset.name,
            "model": resolved_values(training.preset.model),
            "train": resolved_values(training.train),
            "objective": objective,
            "seed": seed,
        }
        if o.base != objective:
            cfg["objective_base"] = o.base
        if o.options:
            cfg["objective_overrides"] = o.options
        if threads != DEFAULT_THREADS:
            cfg["threads"] = threads
        if device is not None:  # a GPU's checkpoint has other bytes than a CPU's
            cfg["device"] = device
        if workers != 1:
            cfg["workers"] = workers
        return cfg

    def threads(self, config: dict[str, Any]) -> int:
        """The torch threads a training config trains with (per worker)."""
        return int(config.get("threads", DEFAULT_THREADS))

    def workers(self, config: dict[str, Any]) -> int:
        """The ranks a training config trains on (`intact.distributed`)."""
        return int(config.get("workers", 1))

    def override_keys(self) -> list[str]:
        """What `train.overrides` may set: the schedule's fields."""
        from intact.train_config import TrainConfig

        return [f.name for f in fields(TrainConfig) if f.name not in _OWN_KEYS]

    def cells(self) -> list[str]:
        """The objective cells a variant may take as its base."""
        from intact.cells import CELLS

        return list(CELLS)

    def ranks(self, rank: int, world: int) -> TaskRanks:
        """This process's place in a cell's group of `world` ranks, for `run`."""
        from intact.distributed import TaskRanks

        return TaskRanks(rank, world)

    def arguments(self, config: dict[str, Any]) -> dict[str, Any]:
        """The resolved values a config stands for: `intact.jobs.train.run`'s arguments."""
        from intact.cells import resolve_objective
        from intact.models.config import ModelConfig
        from intact.train_config import TrainConfig

        name = config["objective"]
        base = config.get("objective_base", name)
        return {
            "model": ModelConfig.from_dict(config.get("model", {})),
            "train_cfg": TrainConfig.from_dict(config.get("train", {})),
            "objective": resolve_objective(base, name, config.get("objective_overrides")),
            "preset": config["preset"],
            "seed": config["seed"],
            "threads": self.threads(config),
        }

    def run(
        self,
        config: dict[str, Any],
        *,
        out_dir: str | Path,
        dataset_dirs: dict[str, str | Path],
        on_metrics: MetricsCallback | None = None,
        device: str = "cpu",
        ranks: TaskRanks | None = None,
    ) -> TrainResult:
        """Trains the cell on its datasets (task -> directory; one entry for a single-task
        cell), resuming from what `out_dir` holds; `ranks`: this process's place in the
        group of `workers` ranks the config declares."""
        from intact import numerics
        from intact.jobs import train

        here = numerics.check(config, device)
        _same_class_as_committed(Path(out_dir), here.numerics_class)
        world = ranks.world if ranks is not None else 1
        if world != self.workers(config):
            raise ValueError(
                f"the job is declared for {self.workers(config)} workers, run on {world}"
            )
        kw = self.arguments(config)
        if ranks is not None:
            kw["ranks"] = ranks
        if config.get("multitask"):
            kw["dataset_dirs"] = dataset_dirs
        else:
            (kw["dataset_dir"],) = dataset_dirs.values()
        return train.run(out_dir=out_dir, on_metrics=on_metrics, device=device, **kw)

    def steps_per_epoch(self, train: TrainConfig, data: dict[str, DataConfig]) -> int:
        """The optimiser steps of one epoch on these datasets (task -> data), from their
        sizes (`intact.costs`): what a cell's cost estimate and place in the queue rest on."""
        from intact import costs

        rows = [costs.rows(t, d.episodes, d.max_steps) for t, d in data.items()]
        share = [d.split[0] for d in data.values()] if train.split == "train" else [1.0]
        return costs.steps_per_epoch(
            rows, [d.episodes for d in data.values()], train.frames, train.batch_size,
            train.max_steps_per_epoch, fraction=min(share),
        )  # fmt: skip

    def core_s(self, preset: str, steps: int) -> float | None:
        from intact import costs

        return costs.train_cost(preset, steps).core_s

    def objective_class(self) -> type:
        """The dataclass every objective is (its fields are a record column's struct)."""
        from intact.cells import Objective

        return Objective


def _objectives(
    preset: Preset,
    axis: list[str],
    variants: dict[str, dict[str, Any]],
    objective_overrides: dict[str, dict[str, Any]],
    fail: Fail,
) -> dict[str, ObjectiveSetting]:
    """Every objective on the axis as cell + options + resolved objective: the cells, the
    named variants and `objective_overrides`, checked."""
    from intact.cells import CELLS, resolve_objective

    for name, variant in variants.items():
        path = ("train", "variants", name)
        if name in CELLS:
            fail(path, f"a variant may not reuse the cell name {name!r}")
        base = variant.get("base")
        if base is None:
            fail(path, "a variant needs a 'base' cell", ", ".join(sorted(CELLS)))
        elif base not in CELLS:
            fail(path + ("base",), f"unknown cell {base!r}", ", ".join(sorted(CELLS)))
    broken = {n for n, v in variants.items() if n in CELLS or v.get("base") not in CELLS}
    known = {**CELLS, **{n: v for n, v in variants.items() if n not in broken}}
    each_once(fail, ("train", "axes", "objective"), [o for o in axis if o not in broken], known)
    for obj in objective_overrides:
        if obj not in known:
            allowed = ", ".join(sorted(known))
            fail(("train", "objective_overrides", obj), "unknown objective", allowed)

    def options_of(name: str) -> tuple[str, dict[str, Any]]:
        """(cell, options): the preset's objective defaults, then the variant's options,
        then `objective_overrides`."""
        variant = dict(variants.get(name, {}))
        base = str(variant.pop("base", name))
        options = {**preset.objective_defaults, **variant}
        return base, {**options, **objective_overrides.get(name, {})}

    invalid: set[str] = set()
    for obj in known:
        base, options = options_of(obj)
        path = ("train", "variants" if obj in variants else "objective_overrides", obj)
        try:
            resolve_objective(base, obj, options)
        except (TypeError, ValueError) as exc:
            fail(path, str(exc))
            invalid.add(obj)
    out: dict[str, ObjectiveSetting] = {}
    trains_the_same: dict[str, str] = {}
    for i, obj in enumerate(axis):
        if obj not in known or obj in invalid or obj in out:
            continue  # reported above
        base, options = options_of(obj)
        key = repr(sorted(resolve_objective(base, base, options).to_dict().items()))
        if key in trains_the_same:
            fail(
                ("train", "axes", "objective", i),
                f"{obj!r} trains exactly what {trains_the_same[key]!r} trains (same cell and "
                "options)",
            )
        trains_the_same[key] = obj
        changed = non_default(options, CELLS[base].to_dict())
        out[obj] = ObjectiveSetting(obj, base, changed, resolve_objective(base, obj, options))
    return out


# -- evaluate -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlannerSetting:
    """One `eval.planners` entry: the axis value `name`, the planner class, every parameter
    of the constructed planner, and those that differ from the class defaults (what a job
    id hashes, so spelling out a default keeps the id)."""

    name: str
    cls: str
    params: dict[str, Any]
    non_default: dict[str, Any]
    execute_blocks: int = 1  # action blocks carried out per solve before planning again

    @property
    def model_calls(self) -> int:
        """Model calls per replan: samples x iterations for sampling planners, else 1."""
        return int(self.params.get("samples", 1)) * int(self.params.get("iterations", 1))


BUDGET_STEPS = 50  # every protocol's episode budget (NOTES section 5)


class EvaluateKind:
    """One checkpoint, one planner setting, protocol, pair source and evaluation seed: one
    record per episode."""

    name = "evaluate"

    def planners(self, entries: dict[str, dict[str, Any]], fail: Fail) -> dict[str, PlannerSetting]:
        """Every planner setting as name + class + full parameters (and the non-default
        ones), in matrix order."""
        from intact.planners import CLASS_KEY, PLANNERS, make_planner, resolve_setting

        out: dict[str, PlannerSetting] = {}
        for name, entry in entries.items():
            cls_name = entry.get(CLASS_KEY, name)
            if cls_name not in PLANNERS:
                path = ("eval", "planners", name) + ((CLASS_KEY,) if CLASS_KEY in entry else ())
                fail(path, f"unknown planner {cls_name!r}", ", ".join(sorted(PLANNERS)))
                continue
            try:
                cls_name, params = resolve_setting(name, entry)
                planner = make_planner(cls_name, **params)
                full = planner.params()
            except ValueError as exc:
                fail(("eval", "planners", name), str(exc))
                continue
            defaults = make_planner(cls_name).params()
            execute = int(getattr(planner, "execute_blocks", 1))
            out[name] = PlannerSetting(name, cls_name, full, non_default(full, defaults), execute)
        return out

    def validate(
        self,
        preset: Preset,
        tasks: list[str],
        values: Mapping[str, list[Any]],
        *,
        episodes: int,
        fail: Fail,
    ) -> None:
        """The evaluation axes' values (by axis name, `intact.axes`) and the episode count
        against the preset and tasks: each value once, evaluation seeds and protocols
        known, the history within the model's, each task's protocols its own."""
        import intact.axes as axis_table
        from intact.data.collect import OFFICIAL_EVAL_SEEDS
        from intact.protocols import EVALUATOR_VERSIONS
        from intact.tasks import TASKS

        known = {"eval_seed": {s: s for s in OFFICIAL_EVAL_SEEDS}, "protocol": EVALUATOR_VERSIONS}
        for name, vals in values.items():
            each_once(fail, axis_table.axis(name).path, vals, known.get(name))
        pairs = preset.data.pairs_per_seed
        if episodes > pairs:
            fail(
                ("eval", "episodes"),
                f"{episodes} episodes but preset {preset.name!r} datasets hold {pairs} pairs "
                "per evaluation seed",
                f"1 to {pairs}",
            )
        most = preset.model.history
        histories = values.get("history", [None])
        for i, history in enumerate(histories):
            if history is not None and history > most:
                fail(
                    ("eval", "history") if len(histories) == 1 else ("eval", "history", i),
                    f"history {history} exceeds preset {preset.name!r}'s model history {most}",
                    f"1 to {most}",
                )
        protocols = values.get("protocol", [])
        for t in (t for t in tasks if t in TASKS):
            supported = getattr(TASKS[t], "PROTOCOLS", ("official",))
            for i, protocol in enumerate(protocols):
                if protocol in EVALUATOR_VERSIONS and protocol not in supported:
                    fail(
                        ("eval", "protocol", i),
                        f"task {t!r} has no {protocol!r} evaluator",
                        ", ".join(supported),
                    )

    def config(
        self,
        setting: PlannerSetting,
        values: Mapping[str, Any],
        *,
        episodes: int,
        device: str | None,
        extra: dict[str, Any],
        first_episode: int = 0,
    ) -> dict[str, Any]:
        """An evaluation's canonical config: the planner setting, the evaluation axes'
        values by their config keys (`intact.axes`: an axis's default is left out, as are
        the planner class's own parameters and the CPU), so adding an axis value or
        spelling out a default keeps every id. A shard's `first_episode` is left out at 0,
        so a first shard of n episodes is the evaluation of n episodes."""
        import intact.axes as axis_table

        cfg: dict[str, Any] = {
            **extra,
            "planner": setting.cls,
            **axis_table.config_entries(values, "evaluate"),
            "episodes": episodes,
        }
        if first_episode:
            cfg["first_episode"] = first_episode
        if setting.non_default:
            cfg["planner_params"] = setting.non_default
        if device is not None:
            cfg["device"] = device
        if setting.cls != setting.name:
            cfg["setting"] = setting.name
        return cfg

    def arguments(self, config: dict[str, Any]) -> dict[str, Any]:
        """The evaluation settings a config stands for (`intact.evaluation.EvalSettings`),
        as `intact.jobs.evaluate_job`'s keyword arguments."""
        from intact.evaluation import EvalSettings

        return asdict(EvalSettings.from_config(config))

    def run(
        self,
        config: dict[str, Any],
        *,
        checkpoint: str | Path,
        dataset_dir: str | Path,
        threads: int,
        device: str = "cpu",
    ) -> list[dict[str, Any]]:
        from intact import numerics
        from intact.evaluation import EvalSettings
        from intact.jobs import evaluate

        numerics.check(config, device)
        return numerics.evaluated(lambda: evaluate.run(
            EvalSettings.from_config(config), checkpoint=checkpoint, dataset_dir=dataset_dir,
            device=device, threads=threads,
        ), device)  # fmt: skip

    def summarize(self, records: list[dict[str, Any]]) -> dict[str, float]:
        from intact.evaluation import summarize

        return summarize(records)

    def core_s(self, preset: Preset, setting: PlannerSetting, episodes: int) -> float | None:
        """Episodes x solves x per-solve cost: the budget's steps over the action blocks a
        solve carries out."""
        from intact import costs

        solves = -(-BUDGET_STEPS // (preset.model.action_block * setting.execute_blocks))
        return costs.evaluate_cost(preset.name, episodes, solves, setting.model_calls).core_s

    def planner_classes(self) -> dict[str, type]:
        """Every registered planner class by name (their parameters are a record column's
        struct)."""
        from intact.planners import PLANNERS

        return dict(PLANNERS)


DATASET = DatasetKind()
TRAIN = TrainKind()
EVALUATE = EvaluateKind()
