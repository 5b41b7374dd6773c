"""Expansion of a matrix into a typed job graph: dataset -> train -> evaluate.

A job's id is a hash of its kind, its canonical resolved config and the ids or hashes of its
inputs, plus the code version. Values equal to their defaults are left out of the config,
so adding an axis value (or spelling out a default) keeps every existing id. An evaluation
rests on a checkpoint's SHA-256, which exists only once training has written it: until then
`EvalSlot` stands for it, keyed by its training job and epoch.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from itertools import product
from typing import Any

import intact.axes as axis_table
from intact.builtin_kinds import DATASET, EVALUATE, TRAIN
from intact.kinds import CHECKPOINT_KINDS
from intact.numerics import planned_class
from intact.provenance import CodeIdentity, kind_identity, modules_identity
from orchestrator.devices import held_device
from orchestrator.matrix.resolve import ResolvedMatrix, resolve
from orchestrator.matrix.spec import LoadedMatrix, MatrixSpec, Resources, keep


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def job_id(
    kind: str, config: dict[str, Any], inputs: dict[str, str], code: str, task: str | None = None
) -> str:
    """`code` is the science code's identity; a job hashes its own kind's part of it, for its
    task where the kind runs task code (`intact.provenance.kind_identity`): a planner edit
    re-runs evaluations only, an edit of Cube's simulator Cube's jobs only."""
    ident = kind_identity(code, kind, task)
    blob = canonical_json({"kind": kind, "config": config, "inputs": inputs, "code": ident})
    return f"{kind}-{hashlib.sha256(blob.encode()).hexdigest()[:20]}"


def torch_threads(res: Resources) -> int:
    """The intra-op threads of a job holding `res`: its whole CPUs, at least one (a
    training job's are part of its config: `intact.builtin_kinds.DEFAULT_THREADS`)."""
    return max(1, int(res.cpus))


@dataclass(frozen=True)
class Job:
    kind: str  # "dataset" | "train" | "evaluate"
    id: str
    config: dict[str, Any]
    inputs: dict[str, str]
    resources: Resources
    axes: dict[str, Any] = field(default_factory=dict)
    block: int = 0  # the matrix block that declared it (its resolved values), not in the id


@dataclass(frozen=True)
class EvalSlot:
    """An evaluation waiting for the checkpoint of `train_id` at `epoch`."""

    train_id: str
    epoch: int
    config: dict[str, Any]
    resources: Resources
    axes: dict[str, Any]
    cost: int = 1  # model calls per replan x episodes, to order jobs (not in the id)
    block: int = 0  # the matrix block that declared it (not in the id)

    def evaluate_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of `intact.jobs.evaluate_job` this slot stands for."""
        return EVALUATE.arguments(self.config)

    def job(self, checkpoint_sha256: str, code: str) -> Job:
        inputs = {"checkpoint_sha256": checkpoint_sha256, "train": self.train_id}
        return Job(
            "evaluate",
            job_id("evaluate", self.config, inputs, code, self.axes["task"]),
            self.config,
            inputs,
            self.resources,
            self.axes,
            self.block,
        )


@dataclass(frozen=True)
class KindSlot:
    """A job of a registered checkpoint kind (`intact.kinds`) waiting for the checkpoint of
    `train_id` at `epoch`; like `EvalSlot`, its id exists once the checkpoint does."""

    kind: str
    train_id: str
    epoch: int
    config: dict[str, Any]
    resources: Resources
    axes: dict[str, Any]
    cost: int = 1
    block: int = 0

    def job(self, checkpoint_sha256: str, code: str) -> Job:
        k = CHECKPOINT_KINDS[self.kind]
        inputs = {"checkpoint_sha256": checkpoint_sha256, "train": self.train_id}
        task = self.axes["task"] if k.task_code else None
        ident = _modules_identity(code, k.code, task)
        return Job(
            self.kind,
            job_id(self.kind, self.config, inputs, ident),
            self.config,
            inputs,
            self.resources,
            self.axes,
            self.block,
        )


def _modules_identity(code: str, modules: tuple[str, ...], task: str | None) -> str:
    """A registered kind's code identity under the science identity `code` (a plain string,
    as tests pass, stands for itself)."""
    return modules_identity(tuple(modules), task) if isinstance(code, CodeIdentity) else code


@dataclass
class JobGraph:
    datasets: list[Job]
    trains: list[Job]
    evals: list[EvalSlot]
    # train id -> its last epoch: what a cell no evaluation reads is trained to (the matrix
    # declares it, so it runs once and is then done, like any other job)
    final_epochs: dict[str, int] = field(default_factory=dict)
    # the jobs of registered checkpoint kinds, beside the evaluations
    slots: list[KindSlot] = field(default_factory=list)

    def counts(self) -> dict[str, int]:
        out = {
            "dataset": len(self.datasets),
            "train": len(self.trains),
            "evaluate": len(self.evals),
        }
        for s in self.slots:
            out[s.kind] = out.get(s.kind, 0) + 1
        return out

    @cached_property
    def _epochs(self) -> dict[str, list[int]]:
        found: dict[str, set[int]] = {}
        for slot in [*self.evals, *self.slots]:
            found.setdefault(slot.train_id, set()).add(slot.epoch)
        return {t: sorted(e) for t, e in found.items()}

    def epochs_of(self, train_id: str) -> list[int]:
        """The epochs of a training job that evaluations need, sorted (indexed once: a
        scan of every slot per training job is quadratic, 37 s at 100k evaluations); its
        last epoch when no evaluation needs any."""
        needed = self._epochs.get(train_id)
        if needed:
            return needed
        final = self.final_epochs.get(train_id)
        return [final] if final is not None else []


def _train_config(m: ResolvedMatrix, objective: str, seed: int) -> dict[str, Any]:
    """A training job's canonical config (`intact.builtin_kinds.TrainKind.config`), with
    the thread count and device the block's resources give it."""
    res = m.spec.train.resources
    return TRAIN.config(
        m.training,
        objective,
        seed,
        threads=torch_threads(res),
        device=held_device(res.gpus) if res.gpus > 0 else None,
        workers=res.workers,
    )


def _dataset_config(m: ResolvedMatrix, task: str) -> dict[str, Any]:
    return DATASET.config(task, m.spec.data.seed, m.data[task])


def expand_matrix(loaded: LoadedMatrix, code: str) -> JobGraph:
    """Every job of a matrix: the union of its blocks' jobs (a job two blocks declare alike
    has one id and runs once, under the first block that declares it)."""
    if len(loaded.blocks) == 1:
        return expand(loaded.blocks[0], code)
    datasets: dict[str, Job] = {}
    trains: dict[str, Job] = {}
    evals: dict[tuple[str, int, str], EvalSlot] = {}
    slots: dict[tuple[str, str, int, str], KindSlot] = {}
    final: dict[str, int] = {}
    for i, m in enumerate(loaded.blocks):
        g = expand(m, code, block=i)
        for t_id, epoch in g.final_epochs.items():
            final.setdefault(t_id, epoch)
        for j in g.datasets:
            datasets.setdefault(j.id, j)
        for j in g.trains:
            trains.setdefault(j.id, j)
        for s in g.evals:
            evals.setdefault((s.train_id, s.epoch, canonical_json(s.config)), s)
        for k in g.slots:
            slots.setdefault((k.kind, k.train_id, k.epoch, canonical_json(k.config)), k)
    return JobGraph(
        list(datasets.values()),
        list(trains.values()),
        list(evals.values()),
        final,
        list(slots.values()),
    )


def expand(matrix: ResolvedMatrix | MatrixSpec, code: str, block: int = 0) -> JobGraph:
    """All jobs of the matrix, with `except`/`only` applied to the evaluation combinations.

    Single-task matrices train one cell per (task, objective, seed) on that task's dataset;
    a multitask matrix trains one shared-encoder cell per (objective, seed) on every task's
    dataset, and evaluates each task's head of the same checkpoint (the eval config then
    names its task, as the checkpoint no longer tells tasks apart). A bare `MatrixSpec` is
    resolved first (library callers and tests)."""
    m = matrix if isinstance(matrix, ResolvedMatrix) else resolve(matrix)
    spec = m.spec
    datasets: list[Job] = []
    for task in spec.tasks:
        d_cfg = _dataset_config(m, task)
        datasets.append(
            Job(
                "dataset",
                job_id("dataset", d_cfg, {}, code, task),
                d_cfg,
                {},
                spec.data.resources,
                {"task": task},
                block,
            )
        )
    trains: list[Job] = []
    evals: list[EvalSlot] = []

    # native numerics: the driver's kernel set is part of every CPU job's id (portable jobs
    # compute the same bytes on any AVX2 or AVX-512 machine and carry nothing)
    planned = planned_class()
    nx: dict[str, Any] = {"numerics_class": planned} if planned else {}

    def add_train(t_cfg: dict[str, Any], inputs: dict[str, str], axes: dict[str, Any]) -> Job:
        t_cfg = {**t_cfg, **nx}
        t_id = job_id("train", t_cfg, inputs, code)  # no task code: its data is an input
        tr = Job("train", t_id, t_cfg, inputs, spec.train.resources, axes, block)
        trains.append(tr)
        return tr

    slots: list[KindSlot] = []
    if m.multitask:
        inputs = {f"dataset:{ds.axes['task']}": ds.id for ds in datasets}
        group = "+".join(spec.tasks)
        for objective, seed in _cells(m):
            t_cfg = {**_train_config(m, objective, seed), "multitask": True}
            tr = add_train(t_cfg, inputs, {"task": group, "objective": objective, "seed": seed})
            for task in spec.tasks:
                axes = {"task": task, "objective": objective, "seed": seed}
                evals += _eval_slots(m, tr, axes, {"task": task, **nx}, block)
                slots += _kind_slots(m, tr, axes, {"task": task, **nx}, block)
    else:
        for ds in datasets:
            task = ds.axes["task"]
            for objective, seed in _cells(m):
                axes = {"task": task, "objective": objective, "seed": seed}
                tr = add_train(_train_config(m, objective, seed), {"dataset": ds.id}, axes)
                evals += _eval_slots(m, tr, axes, dict(nx), block)
                slots += _kind_slots(m, tr, axes, dict(nx), block)
    final = {t.id: m.train.epochs for t in trains}
    return JobGraph(datasets, trains, evals, final, slots)


def _kind_slots(
    m: ResolvedMatrix, tr: Job, axes: dict[str, Any], extra: dict[str, Any], block: int
) -> list[KindSlot]:
    """The jobs of every registered checkpoint kind the block declares, for one trained
    cell (one task of a multitask cell: the config then names its task)."""
    out: list[KindSlot] = []
    has_actor = m.training.objectives[axes["objective"]].objective.has_actor
    for name, rk in m.kinds.items():
        ctx = replace(rk.context, has_actor=has_actor)
        for kj in rk.kind.jobs(rk.block, ctx, axes["task"]):
            for epoch in rk.epochs:
                config = {**extra, **kj.config}
                if rk.resources.gpus > 0:
                    config["device"] = held_device(rk.resources.gpus)
                out.append(
                    KindSlot(
                        name,
                        tr.id,
                        epoch,
                        config,
                        rk.resources,
                        {**axes, **kj.axes, "epoch": epoch},
                        kj.cost,
                        block,
                    )  # fmt: skip
                )
    return out


def combinations(
    axes: list[tuple[str, list[Any]]], zipped: list[list[str]]
) -> list[dict[str, Any]]:
    """The product of the axes, in their order, except that the axes of each `zipped` group
    vary together (their i-th values go together; the resolver checked equal lengths).
    Without groups this is `itertools.product` over the axes."""
    values = dict(axes)
    lead = {group[0]: group for group in zipped}
    follow = {a for group in zipped for a in group[1:]}
    factors: list[list[dict[str, Any]]] = []
    for name, vals in axes:
        if name in follow:
            continue
        if name in lead:
            group = lead[name]
            factors.append([{a: values[a][i] for a in group} for i in range(len(vals))])
        else:
            factors.append([{name: v} for v in vals])
    return [{k: v for part in combo for k, v in part.items()} for combo in product(*factors)]


def _cells(m: ResolvedMatrix) -> list[tuple[str, int]]:
    """(objective, seed) of every training cell, objectives outermost."""
    axes = [("objective", m.values("objective")), ("seed", m.values("seed"))]
    return [(c["objective"], c["seed"]) for c in combinations(axes, m.spec.train.axes.zip)]


def dataset_inputs(train: Job) -> dict[str, str]:
    """task -> dataset job id of a training job (one entry for a single-task cell, keyed by
    its task)."""
    if "dataset" in train.inputs:
        return {train.axes["task"]: train.inputs["dataset"]}
    return {k.split(":", 1)[1]: v for k, v in train.inputs.items() if k.startswith("dataset:")}


def _eval_slots(
    m: ResolvedMatrix, tr: Job, axes: dict[str, Any], extra: dict[str, Any], block: int
) -> list[EvalSlot]:
    """The evaluation slots of one trained cell (for one task of a multitask cell)."""
    spec = m.spec
    evals: list[EvalSlot] = []
    eval_axes = [(a.name, m.values(a.name)) for a in axis_table.of_kind("evaluate")]
    device = held_device(spec.eval.resources.gpus) if spec.eval.resources.gpus > 0 else None
    for c in combinations(eval_axes, spec.eval.zip):
        setting = m.planners[c["planner"]]
        combo = axis_table.job_axes({**axes, **c})
        if not keep(spec, combo):
            continue
        for first, count in shards(spec.eval.episodes, spec.eval.episodes_per_job):
            e_cfg = EVALUATE.config(
                setting, c, episodes=count, device=device, extra=extra, first_episode=first
            )
            cost = setting.model_calls * count
            evals.append(
                EvalSlot(tr.id, c["epoch"], e_cfg, spec.eval.resources, combo, cost, block)
            )
    return evals


def shards(episodes: int, per_job: int | None) -> list[tuple[int, int]]:
    """(first episode, episodes) of each job of an evaluation of `episodes` episodes split
    into jobs of at most `per_job` (one job when None): consecutive, the last the shortest."""
    step = per_job or episodes
    return [(first, min(step, episodes - first)) for first in range(0, episodes, step)]


def eval_core_s(blocks: tuple[ResolvedMatrix, ...]) -> Callable[[EvalSlot], float | None]:
    """The estimated core-seconds of an evaluation job (`intact.costs`), None where no
    estimate exists: it depends on the job's block (its preset), planner setting and
    episodes only, so each of those is estimated once."""
    known: dict[tuple[int, str, int], float | None] = {}

    def cost(slot: EvalSlot) -> float | None:
        key = (slot.block, slot.axes["planner"], int(slot.config["episodes"]))
        if key not in known:
            m = blocks[slot.block]
            setting = m.planners.get(key[1])
            known[key] = EVALUATE.core_s(m.preset, setting, key[2]) if setting else None
        return known[key]

    return cost


def steps_per_epoch(m: ResolvedMatrix, train: Job) -> int:
    """The optimiser steps of one epoch of a training job, from its data sizes: what its
    cost estimate and its place in the queue rest on."""
    return TRAIN.steps_per_epoch(m.train, {t: m.data[t] for t in dataset_inputs(train)})


def longest_first(graph: JobGraph, blocks: tuple[ResolvedMatrix, ...]) -> list[Job]:
    """The training jobs, the longest chain first (stable otherwise): a cell's training and
    the longest evaluation it releases, in estimated core-seconds (`intact.costs`), or the
    most optimiser steps where a cost is not estimated (a GPU preset). Started in this
    order, the cells whose evaluations are long (a CEM baseline's) train first, so that
    their evaluations do not run alone at the end while the cores idle (the critical path;
    each checkpoint's jobs are queued longest first the same way)."""

    def steps(t: Job) -> int:
        m = blocks[t.block]
        return steps_per_epoch(m, t) * m.train.epochs

    cost = eval_core_s(blocks)
    tail: dict[str, float | None] = {}
    for slot in graph.evals:
        c = cost(slot)
        had = tail.get(slot.train_id, 0.0)
        tail[slot.train_id] = None if c is None or had is None else max(had, c)
    chain: dict[str, float] = {}
    for t in graph.trains:
        own = TRAIN.core_s(blocks[t.block].preset.name, steps(t))
        after = tail.get(t.id, 0.0)
        if own is None or after is None:
            return sorted(graph.trains, key=steps, reverse=True)
        chain[t.id] = own + after
    return sorted(graph.trains, key=lambda t: chain[t.id], reverse=True)
