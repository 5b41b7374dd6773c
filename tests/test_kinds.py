"""A job kind added from a test alone (issue 13): registered in `intact.kinds`, declared in
a matrix under its own key, expanded, validated, run by both executors from every checkpoint,
stored with its hash, resumed, and counted by `plan`, without an edit to the graph, the
executors or the store."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import pytest
import torch

from intact.kinds import CheckpointKind, KindContext, KindJob, register, unregister
from orchestrator.executors.serial import run_matrix
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError
from orchestrator.store import Store


class ParamNorm(CheckpointKind):
    """The toy: the L2 norm of a checkpoint's weights times a scale, one row per job."""

    name = "toy"
    key = "toy"
    code = ("intact.train",)  # what its rows rest on: the checkpoint loader

    def validate(self, block: dict[str, Any], ctx: KindContext, fail: Any) -> None:
        for key in block:
            if key != "scale":
                fail((key,), "unknown key", "epochs, resources, scale")
        scales = block.get("scale", [1.0])
        if not isinstance(scales, list) or not scales:
            fail(("scale",), f"expected a list of numbers, got {scales!r}", "numbers")
            return
        for i, v in enumerate(scales):
            if isinstance(v, bool) or not isinstance(v, int | float):
                fail(("scale", i), f"expected a number, got {v!r}", "a number")

    def jobs(self, block: dict[str, Any], ctx: KindContext, task: str) -> list[KindJob]:
        return [KindJob({"scale": float(v)}, {"scale": float(v)}) for v in block.get("scale", [1])]

    def run(self, config, *, checkpoint, dataset_dir, threads, device) -> list[dict[str, Any]]:
        from intact.train import load_checkpoint

        model, meta = load_checkpoint(checkpoint, device="cpu")
        norm = torch.sqrt(sum((p.double() ** 2).sum() for p in model.parameters())).item()
        assert Path(dataset_dir, "manifest.json").is_file()
        return [{"task": meta["task"], "epoch": meta["epoch"], "metric": "param_norm",
                 "value": norm * config["scale"]}]  # fmt: skip

    def summarize(self, rows: list[dict[str, Any]]) -> dict[str, float]:
        return {"value": float(rows[0]["value"])}


@pytest.fixture
def toy():
    kind = register(ParamNorm())
    yield kind
    unregister(kind.name)


MATRIX = """\
name: toy
store: {store}
tasks: [tworoom]
executor: {{ray: {{num_cpus: 2}}}}
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
"""


def _matrix(tmp_path: Path, extra: str = "") -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(MATRIX.format(store=tmp_path / "store") + textwrap.dedent(extra))
    return p


TOY = """\
toy:
  epochs: all
  scale: [1, 2]
"""


def test_a_registered_kind_expands_beside_the_evaluations_and_keeps_their_ids(tmp_path, toy):
    plain = expand_matrix(load_matrix(_matrix(tmp_path)), "c0")
    g = expand_matrix(load_matrix(_matrix(tmp_path, TOY)), "c0")
    assert g.counts() == {"dataset": 1, "train": 1, "evaluate": 1, "toy": 4}  # 2 epochs x 2
    assert [j.id for j in g.datasets + g.trains] == [j.id for j in plain.datasets + plain.trains]
    assert [s.config for s in g.evals] == [s.config for s in plain.evals]
    assert g.epochs_of(g.trains[0].id) == [1, 2]  # the toy asks for epoch 1 too
    ids = {s.job(f"sha-of-epoch-{s.epoch}", "c0").id for s in g.slots}  # as checkpoints differ
    assert len(ids) == 4 and all(i.startswith("toy-") for i in ids)


def test_a_bad_kind_block_is_refused_at_its_own_lines(tmp_path, toy):
    bad = "toy:\n  epochs: [1, 9]\n  scale: [fast]\n  nope: 1\n"
    with pytest.raises(MatrixError) as err:
        load_matrix(_matrix(tmp_path, bad))
    text = str(err.value)
    assert "m.yaml:13: toy.epochs[1]: epoch 9 is never trained" in text
    assert "m.yaml:14: toy.scale[0]: expected a number, got 'fast'" in text
    assert "m.yaml:15: toy.nope: unknown key" in text
    unregister("toy")
    with pytest.raises(MatrixError, match=r"m.yaml:12: toy: unknown key"):
        load_matrix(_matrix(tmp_path, TOY))


def test_the_serial_executor_runs_stores_and_resumes_a_registered_kind(tmp_path, toy):
    loaded = load_matrix(_matrix(tmp_path, TOY))
    store = Store(tmp_path / "store")
    rep = run_matrix(loaded, store, code="c0")
    assert rep.ran["toy"] == 4 and not rep.failed
    rows = store.read_rows("toy").to_pylist()
    assert {r["task"] for r in rows} == {"tworoom"} and len({r["job_id"] for r in rows}) == 4
    by_epoch: dict[int, list[float]] = {}
    for r in rows:
        by_epoch.setdefault(r["epoch"], []).append(r["value"])
    assert sorted(by_epoch) == [1, 2]
    for values in by_epoch.values():
        assert max(values) == pytest.approx(2 * min(values))  # scales 1 and 2 of one norm
    again = run_matrix(loaded, store, code="c0")
    assert not again.ran and again.skipped["toy"] == 4
    victim = sorted((tmp_path / "store" / "rows" / "toy").glob("*.parquet"))[0]
    victim.write_bytes(victim.read_bytes()[:-8])  # truncated: detected by its hash
    fixed = run_matrix(loaded, store, code="c0")
    assert fixed.ran == {"toy": 1} and len(store.done_rows("toy")) == 4


def test_ray_runs_a_registered_kind_from_every_checkpoint(tmp_path, toy, monkeypatch):
    import sys

    import ray
    import ray.cloudpickle

    from orchestrator.executors.ray_executor import run_matrix_ray

    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the toy lives here
    loaded = load_matrix(_matrix(tmp_path, TOY))
    store = Store(tmp_path / "store")
    try:
        rep = run_matrix_ray(loaded, store, code="c0")
    finally:
        ray.shutdown()
    assert rep.ran["toy"] == 4 and not rep.failed, [store.failure(f) for f in rep.failed]
    serial = Store(tmp_path / "serial")
    run_matrix(load_matrix(_matrix(tmp_path, TOY)), serial, code="c0")
    assert sorted(r["value"] for r in store.read_rows("toy").to_pylist()) == sorted(
        r["value"] for r in serial.read_rows("toy").to_pylist()
    )
