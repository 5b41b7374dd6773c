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
from dataclasses import dataclass, field, replace
from itertools import product
from typing import Any

from orchestrator.spec import MatrixSpec, Resources, keep


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def job_id(kind: str, config: dict[str, Any], inputs: dict[str, str], code: str) -> str:
    blob = canonical_json({"kind": kind, "config": config, "inputs": inputs, "code": code})
    return f"{kind}-{hashlib.sha256(blob.encode()).hexdigest()[:20]}"


def non_default(values: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """Only the entries that differ from their defaults (unknown keys are kept)."""
    return {k: v for k, v in sorted(values.items()) if k not in defaults or defaults[k] != v}


@dataclass(frozen=True)
class Job:
    kind: str  # "dataset" | "train" | "evaluate"
    id: str
    config: dict[str, Any]
    inputs: dict[str, str]
    resources: Resources
    axes: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EvalSlot:
    """An evaluation waiting for the checkpoint of `train_id` at `epoch`."""

    train_id: str
    epoch: int
    config: dict[str, Any]
    resources: Resources
    axes: dict[str, Any]

    def evaluate_kwargs(self) -> dict[str, Any]:
        """The keyword arguments of `intact.jobs.evaluate_job` this slot stands for."""
        c = self.config
        return {
            "planner": c["planner"],
            "planner_params": c.get("planner_params"),
            "protocol": c["protocol"],
            "eval_seed": c["eval_seed"],
            "episodes": c["episodes"],
            "pair_source": c.get("pair_source", "all"),
        }

    def job(self, checkpoint_sha256: str, code: str) -> Job:
        inputs = {"checkpoint_sha256": checkpoint_sha256, "train": self.train_id}
        return Job(
            "evaluate",
            job_id("evaluate", self.config, inputs, code),
            self.config,
            inputs,
            self.resources,
            self.axes,
        )


@dataclass
class JobGraph:
    datasets: list[Job]
    trains: list[Job]
    evals: list[EvalSlot]

    def counts(self) -> dict[str, int]:
        return {
            "dataset": len(self.datasets),
            "train": len(self.trains),
            "evaluate": len(self.evals),
        }


def _epochs(spec: MatrixSpec, total: int) -> list[int]:
    e = spec.eval.epochs
    if e == "last":
        return [total]
    if e == "all":
        return list(range(1, total + 1))
    return sorted(e)


def expand(spec: MatrixSpec, code: str) -> JobGraph:
    """All jobs of the matrix, with `except`/`only` applied to the evaluation combinations."""
    from intact.objectives import CELLS
    from intact.planners import make_planner
    from intact.presets import get_preset

    preset = get_preset(spec.train.preset)
    train_cfg = (
        replace(preset.train, **spec.train.overrides) if spec.train.overrides else preset.train
    )
    datasets, trains, evals = [], [], []
    for task in spec.tasks:
        d_cfg = {"task": task, "preset": preset.name, "seed": spec.data.seed}
        if spec.data.episodes is not None:
            d_cfg["episodes"] = spec.data.episodes
        ds = Job(
            "dataset",
            job_id("dataset", d_cfg, {}, code),
            d_cfg,
            {},
            spec.data.resources,
            {"task": task},
        )
        datasets.append(ds)
        for objective in spec.train.axes.objective:
            cell = CELLS[objective]
            weights = non_default(spec.train.objective_overrides.get(objective, {}), cell.to_dict())
            overrides = non_default(dict(spec.train.overrides), preset.train.to_dict())
            for seed in spec.train.axes.seed:
                t_cfg: dict[str, Any] = {
                    "preset": preset.name,
                    "objective": objective,
                    "seed": seed,
                }
                if weights:
                    t_cfg["objective_overrides"] = weights
                if overrides:
                    t_cfg["train_overrides"] = overrides
                axes = {"task": task, "objective": objective, "seed": seed}
                tr = Job(
                    "train",
                    job_id("train", t_cfg, {"dataset": ds.id}, code),
                    t_cfg,
                    {"dataset": ds.id},
                    spec.train.resources,
                    axes,
                )
                trains.append(tr)
                for epoch in _epochs(spec, train_cfg.epochs):
                    for planner, params in spec.eval.planners.items():
                        defaults = make_planner(planner).params()
                        p = non_default(make_planner(planner, **params).params(), defaults)
                        for protocol, source, es in product(
                            spec.eval.protocol, spec.eval.pair_source, spec.eval.eval_seed
                        ):
                            combo = {
                                **axes,
                                "epoch": epoch,
                                "planner": planner,
                                "protocol": protocol,
                                "pair_source": source,
                                "eval_seed": es,
                            }
                            if not keep(spec, combo):
                                continue
                            e_cfg: dict[str, Any] = {
                                "planner": planner,
                                "protocol": protocol,
                                "eval_seed": es,
                                "episodes": spec.eval.episodes,
                            }
                            if source != "all":  # the default stays out of the id
                                e_cfg["pair_source"] = source
                            if p:
                                e_cfg["planner_params"] = p
                            evals.append(EvalSlot(tr.id, epoch, e_cfg, spec.eval.resources, combo))
    return JobGraph(datasets, trains, evals)
