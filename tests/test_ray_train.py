"""A multitask cell that spans two Ray Train workers (issue 17) on a real local Ray: it trains
what one process trains, a killed worker resumes from the last epoch, and the evaluations fan
out per epoch as its checkpoints land."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import ray
import ray.train.torch  # noqa: F401  (a dependency: its absence fails, never skips)

from intact.builtin_kinds import TRAIN
from orchestrator.executors.ray_executor import run_matrix_ray
from orchestrator.matrix.graph import dataset_inputs, expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.store import Store

MATRIX = """\
name: group
tasks: [pusht, tworoom]
store: {store}
executor: {{ray: {{num_cpus: 2}}}}
train:
  preset: smoke
  multitask: true
  overrides: {{epochs: 2, max_steps_per_epoch: 30}}
  axes: {{seed: [0], objective: [goal_intact]}}
  resources: {{workers: 2, cpus: 1}}
eval:
  epochs: all
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
"""
# Every logged loss of the group within this of one process's. Two tasks on two ranks sum
# each shared gradient in the one-process order, so the parameters come out bit-equal; the
# logged total is the sum of the ranks' shares in float64 against float32 in one process.
REL_TOL = 1e-6


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_a_two_worker_cell_trains_as_one_process_and_resumes_a_killed_worker(
    tmp_path, monkeypatch, killer
):
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    # Ray Train looks at its workers every 0.5 s instead of 2 s: the restart waits less, idle
    monkeypatch.setenv("RAY_TRAIN_HEALTH_CHECK_INTERVAL_S", "0.5")
    path = tmp_path / "m.yaml"
    path.write_text(MATRIX.format(store=tmp_path / "store"))
    loaded, store = load_matrix(path), Store(tmp_path / "store")
    (train,) = expand_matrix(loaded, "c0").trains
    assert TRAIN.workers(train.config) == 2  # it trains on two ranks, and its id says so
    ck_root = tmp_path / "store" / "checkpoints"
    rules = [("RayTrainWorker", lambda: any(ck_root.glob("*/epoch_1.pt")))]
    try:
        with killer(rules) as (killed,):
            rep = run_matrix_ray(loaded, store, code="c0")
    finally:
        ray.shutdown()
    assert killed, "no Ray Train worker was killed"
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran["train"] == 1 and rep.ran["evaluate"] == 2 * 2  # every epoch x task
    out = ck_root / train.id
    group = _rows(out / "metrics.jsonl")
    steps = [r["step"] for r in group]
    assert steps == sorted(set(steps)) and steps[-1] == 2 * 30  # resumed, no step twice
    # the same cell in one process: the same checkpoints, the same losses
    config = {k: v for k, v in train.config.items() if k != "workers"}
    dirs = {t: store.dataset_input(i) for t, i in dataset_inputs(train).items()}
    one = TRAIN.run(config, out_dir=tmp_path / "one", dataset_dirs=dirs)
    assert [c.epoch for c in one.checkpoints] == [1, 2]
    for ck in one.checkpoints:
        assert (out / ck.path.name).read_bytes() == ck.path.read_bytes(), ck.path.name
    alone = _rows(tmp_path / "one" / "metrics.jsonl")
    assert [r["step"] for r in alone] == steps
    for a, b in zip(alone, group, strict=True):
        assert set(a) == set(b)
        for k, v in a.items():
            assert b[k] == pytest.approx(v, rel=REL_TOL, abs=1e-9), (a["step"], k)
