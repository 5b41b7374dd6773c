"""The Ray executor on a real local Ray (127.0.0.1): the toy matrix end to end, resume with
zero jobs, and a two-node cluster."""

from __future__ import annotations

import os

import pytest

ray = pytest.importorskip("ray")

from orchestrator.ray_exec import run_matrix_ray  # noqa: E402
from orchestrator.spec import load_matrix  # noqa: E402
from orchestrator.store import Store  # noqa: E402

MATRIX = """\
name: toy
tasks: [tworoom]
executor: {ray: {num_cpus: 2}}
train:
  preset: toy
  axes: {seed: [0, 42], objective: [goal_intact]}
  resources: {cpus: 1}
eval:
  epochs: all
  eval_seed: [0, 1]
  episodes: 3
  planners: {direct: {}, random: {}}
  resources: {cpus: 1}
"""


@pytest.fixture
def toy(tmp_path, toy_preset, monkeypatch):
    from intact.presets import PRESETS

    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    path = tmp_path / "toy.yaml"
    path.write_text(MATRIX)
    yield load_matrix(path), Store(tmp_path / "store")
    ray.shutdown()


def test_ray_runs_the_matrix_and_resumes_with_zero_jobs(toy):
    loaded, store = toy
    rep = run_matrix_ray(loaded, store, code="c0")
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran == {"dataset": 1, "train": 2, "evaluate": 2 * 2 * 2 * 2}
    rows = store.read_records().to_pylist()
    assert len(rows) == 16 * 3 and len({(r["job_id"], r["episode"]) for r in rows}) == 48
    node_ips = {n["NodeManagerAddress"] for n in ray.nodes()}
    assert node_ips == {"127.0.0.1"}
    again = run_matrix_ray(loaded, store, code="c0")
    assert sum(again.ran.values()) == 0 and again.skipped["evaluate"] == 16
    assert store.read_records().num_rows == 48


def test_two_node_cluster(toy):
    from ray.cluster_utils import Cluster

    loaded, store = toy
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1", "include_dashboard": False},
    )
    cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        alive = [n for n in ray.nodes() if n["Alive"]]
        assert len(alive) == 2 and {n["NodeManagerAddress"] for n in alive} == {"127.0.0.1"}
        rep = run_matrix_ray(loaded, store, code="c0")
        assert not rep.failed and rep.ran["evaluate"] == 16
        assert store.read_records().num_rows == 48
    finally:
        ray.shutdown()
        cluster.shutdown()
        os.environ.pop("RAY_ADDRESS", None)
