"""The serial executor and the Ray executor write the same checkpoint bytes for the same
training job id, so evaluation ids (which hash the checkpoint) agree and a store can be
resumed by either executor.

torch's intra-op thread count changes the numbers (MKL GEMM and ATen kernels split their
reductions by thread), so it is part of a training job's identity: derived from
`train.resources.cpus`, named in the job's config (when not the default 1) and used by both
executors whatever the process they run in was set to."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
torch = pytest.importorskip("torch")

from orchestrator.executors.ray_executor import run_matrix_ray  # noqa: E402
from orchestrator.executors.serial import run_matrix  # noqa: E402
from orchestrator.matrix.graph import expand  # noqa: E402
from orchestrator.matrix.load import load_matrix  # noqa: E402
from orchestrator.store import Store  # noqa: E402

MATRIX = """\
name: determinism
tasks: [tworoom]
executor: {{ray: {{num_cpus: 2}}}}
tracking: {{enabled: false}}
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
  resources: {{cpus: {cpus}}}
eval:
  epochs: last
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
  resources: {{cpus: 1}}
"""


def _matrix(tmp_path, cpus: int):
    path = tmp_path / f"cpus{cpus}.yaml"
    path.write_text(MATRIX.format(cpus=cpus))
    return load_matrix(path)


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray (127.0.0.1, 2 CPUs) for the module: `run_matrix_ray` joins it."""
    from orchestrator.executors.ray_executor import start_ray

    ray.shutdown()
    start_ray(num_cpus=2)
    yield
    ray.shutdown()


def _meta(path) -> dict:
    return json.loads(torch.load(path, weights_only=True)["meta"])


@pytest.mark.parametrize("cpus", [1, 2])
def test_local_and_ray_write_the_same_checkpoint_bytes(tmp_path, ray_session, cpus):
    from intact.provenance import code_version

    loaded = _matrix(tmp_path, cpus)
    code = "c0"
    local, remote = Store(tmp_path / "local"), Store(tmp_path / "ray")
    # This process's torch threads differ from the job's CPUs (as `intact run --local` on a
    # machine with more cores than the job declares): the job must not inherit them.
    before = torch.get_num_threads()
    torch.set_num_threads(3 - cpus)
    code_version.cache_clear()  # both runs record the working tree as it is now
    try:
        rep_local = run_matrix(loaded, local, code=code)
    finally:
        torch.set_num_threads(before)
    rep_ray = run_matrix_ray(loaded, remote, code=code)
    for rep, store in ((rep_local, local), (rep_ray, remote)):
        assert not rep.failed, [store.failure(f) for f in rep.failed]
        assert rep.ran == {"dataset": 1, "train": 1, "evaluate": 1}
    # both executors time the same jobs for the makespan's lower bound
    assert set(rep_local.schedule.seconds) == set(rep_ray.schedule.seconds)
    assert len(rep_ray.schedule.seconds) == 3 and rep_ray.schedule.untimed == 0

    graph = expand(loaded.spec, code)
    (train,) = graph.trains
    ck_local, ck_ray = local.checkpoint(train.id, 2), remote.checkpoint(train.id, 2)
    for root in (local.root, remote.root):  # the one training id, in both stores
        assert [d.name for d in (Path(root) / "checkpoints").iterdir()] == [train.id]
    meta_local, meta_ray = _meta(ck_local[0]), _meta(ck_ray[0])
    assert meta_local == meta_ray, {
        k: (meta_local.get(k), meta_ray.get(k))
        for k in meta_local.keys() | meta_ray.keys()
        if meta_local.get(k) != meta_ray.get(k)
    }
    for epoch in (1, 2):
        assert local.checkpoint(train.id, epoch)[1] == remote.checkpoint(train.id, epoch)[1]
    (slot,) = graph.evals
    eval_id = slot.job(ck_local[1], code).id
    assert local.done_evals() == remote.done_evals() == {eval_id}
    assert train.config.get("threads", 1) == cpus  # the thread count is part of the id


def test_the_thread_count_is_in_the_training_id_only_when_not_the_default(tmp_path):
    one, two = (expand(_matrix(tmp_path, c).spec, "c0").trains[0] for c in (1, 2))
    assert "threads" not in one.config  # existing ids (cpus: 1) are kept
    assert two.config["threads"] == 2 and two.id != one.id
    assert two.inputs == one.inputs
