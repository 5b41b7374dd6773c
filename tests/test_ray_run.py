"""The Ray executor on a real local Ray (127.0.0.1): the toy matrix end to end, resume with
zero jobs, and a two-node cluster."""

from __future__ import annotations

import os

import pytest

ray = pytest.importorskip("ray")

from orchestrator.executors.ray_executor import run_matrix_ray  # noqa: E402
from orchestrator.matrix.load import load_matrix  # noqa: E402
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
    sch = rep.schedule  # every job timed where it ran, for the makespan's lower bound
    assert sch is not None and sch.cores == 2 and sch.untimed == 0
    assert len(sch.seconds) == 1 + 2 + 16 and set(sch.work) == {"dataset", "train", "evaluate"}
    assert sch.spread_s == pytest.approx(sum(sch.work.values()) / 2)
    assert sch.chain_s <= sch.bound_s <= sch.makespan_s
    assert "lower bound" in sch.summary()
    ray.shutdown()
    again = run_matrix_ray(loaded, store, code="c0")
    assert sum(again.ran.values()) == 0 and again.skipped["evaluate"] == 16
    assert again.schedule is None  # nothing ran: nothing to hold against a bound
    assert dict(again.skipped) == {"dataset": 1, "train": 2, "evaluate": 16}
    assert not ray.is_initialized()  # nothing to run: no Ray was started for it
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


def test_mlflow_mirrors_the_matrix_without_duplicates(toy):
    """Driver-side tracking on a real Ray run: one run per cell with params, loss history and
    checkpoint hashes; one child run per evaluation; a re-run adds nothing."""
    from mlflow.tracking import MlflowClient

    from orchestrator.tracking import JOB_TAG, KIND_TAG, PARENT_TAG, Tracker

    loaded, store = toy
    tracker = Tracker(store.root, "toy")
    rep = run_matrix_ray(loaded, store, code="c0", tracker=tracker)
    assert not rep.failed
    client = MlflowClient(tracking_uri=tracker.uri)
    exp = client.get_experiment_by_name("toy")

    def runs(kind: str) -> list:
        return client.search_runs([exp.experiment_id], f"tags.`{KIND_TAG}` = '{kind}'")

    cells, evals = runs("train"), runs("evaluate")
    assert len(cells) == 2 and len(evals) == 16
    for cell in cells:
        assert cell.info.status == "FINISHED"
        assert cell.data.params["objective"] == "goal_intact"
        for epoch in (1, 2):
            ck = store.checkpoint(cell.data.tags[JOB_TAG], epoch)
            assert cell.data.tags[f"checkpoint.epoch_{epoch}.sha256"] == ck[1]
        history = client.get_metric_history(cell.info.run_id, "forward")
        steps = [m.step for m in history]
        assert steps == sorted(set(steps)) and steps[-1] == 6  # smoke: 2 epochs x 3 steps
    parents = {c.info.run_id for c in cells}
    assert {e.data.tags[PARENT_TAG] for e in evals} == parents
    assert all("success" in e.data.metrics for e in evals)

    again = run_matrix_ray(loaded, store, code="c0", tracker=Tracker(store.root, "toy"))
    assert sum(again.ran.values()) == 0
    assert len(runs("train")) == 2 and len(runs("evaluate")) == 16


def test_a_run_with_work_fills_the_evaluation_runs_mlflow_lost(toy, tmp_path):
    """A driver killed before its queued evaluation runs reached MLflow (here: the queue
    dropped instead of written): the next run that has work logs them from the store's
    records, once, beside its own."""
    from mlflow.tracking import MlflowClient

    from orchestrator import tracking
    from orchestrator.tracking import KIND_TAG, Tracker

    loaded, store = toy
    tracker = Tracker(store.root, "toy")
    with pytest.MonkeyPatch.context() as killed:
        killed.setattr(tracking.Tracker, "_flush", lambda self: self._batch and self._batch.take())
        assert not run_matrix_ray(loaded, store, code="c0", tracker=tracker).failed
    client = MlflowClient(tracking_uri=tracker.uri)
    exp = client.get_experiment_by_name("toy")

    def evals() -> list[str]:
        found = client.search_runs([exp.experiment_id], f"tags.`{KIND_TAG}` = 'evaluate'")
        return sorted(r.data.tags["intact.job_id"] for r in found)

    assert evals() == []  # lost with the driver
    more = tmp_path / "more.yaml"  # the same matrix with one more evaluation seed
    more.write_text(MATRIX.replace("eval_seed: [0, 1]", "eval_seed: [0, 1, 42]"))
    said: list[str] = []
    ray.shutdown()
    rep = run_matrix_ray(load_matrix(more), store, code="c0", tracker=Tracker(store.root, "toy"),
                         log=said.append)  # fmt: skip
    assert rep.ran == {"evaluate": 8} and rep.skipped["evaluate"] == 16
    assert len(evals()) == len(set(evals())) == 24
    assert any("MLflow lacked 16 evaluation run(s)" in line for line in said), said
    assert sorted(store.done_evals()) == evals()


def test_gpu_jobs_land_on_gpu_nodes_and_never_fall_back_to_the_cpu(toy, tmp_path):
    """On a cluster whose second node declares a GPU (none is real here): a fractional-GPU
    task is placed there and handed `cuda`; a matrix whose cells hold a GPU has `device`
    in their ids, and on a node without CUDA each cell fails saying so instead of training
    on the CPU."""
    import torch
    from ray.cluster_utils import Cluster

    from orchestrator.devices import held_device
    from orchestrator.matrix.graph import expand_matrix

    _, store = toy
    gpu_matrix = tmp_path / "gpu.yaml"
    gpu_matrix.write_text(
        MATRIX.replace("  resources: {cpus: 1}\neval:", "  resources: {cpus: 1, gpus: 1}\neval:")
    )
    loaded = load_matrix(gpu_matrix)
    graph = expand_matrix(loaded, "c0")
    assert all(t.config["device"] == "cuda" for t in graph.trains)
    assert all("device" not in s.config for s in graph.evals)  # the CPU default stays out

    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 2, "node_ip_address": "127.0.0.1", "include_dashboard": False},
    )
    cluster.add_node(num_cpus=2, num_gpus=1, node_ip_address="127.0.0.1")
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        gpu_nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"] and n["Resources"].get("GPU")}
        assert len(gpu_nodes) == 1

        @ray.remote(num_gpus=0.5)
        def probe() -> tuple[str, str, list]:
            return held_device(0.5), ray.get_runtime_context().get_node_id(), ray.get_gpu_ids()

        device, node, ids = ray.get(probe.remote())
        assert device == "cuda" and node in gpu_nodes and len(ids) == 1

        rep = run_matrix_ray(loaded, store, code="c0")
        if torch.cuda.is_available():  # a real GPU machine: the cells train on it
            assert not rep.failed
            return
        assert sorted(rep.failed) == sorted(t.id for t in graph.trains)
        for job_id in rep.failed:
            assert "sees no CUDA device" in store.failure(job_id).error
        assert rep.ran.get("train", 0) == 0 and rep.blocked == len(graph.evals)
    finally:
        ray.shutdown()
        cluster.shutdown()
        os.environ.pop("RAY_ADDRESS", None)


def test_a_local_run_never_attaches_to_another_cluster_on_the_machine():
    """Another process's cluster registered on this machine (a test's, a `ray start`): a
    run without an address still starts a Ray of its own (it used to attach and fail)."""
    import subprocess
    import sys

    from ray.cluster_utils import Cluster

    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1", "include_dashboard": False},
    )
    code = (
        "import ray\nfrom orchestrator.executors.ray_executor import start_ray\n"
        "start_ray(num_cpus=1)\n"
        "print(ray.get_runtime_context().gcs_address)\nray.shutdown()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    try:
        res = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=180
        )
        assert res.returncode == 0, res.stderr[-2000:]
        assert res.stdout.strip().splitlines()[-1] != cluster.address
    finally:
        cluster.shutdown()
