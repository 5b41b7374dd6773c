"""The store decides completion: atomic per-job Parquet files, checkpoints with their hash
sidecar, and a ledger of failures."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from orchestrator.store import Store


def _recs(n: int, seed: int = 0) -> list[dict]:
    return [{"episode": i, "success": i % 2 == 0, "eval_seed": seed} for i in range(n)]


def test_records_land_atomically_with_their_job_id(tmp_path):
    store = Store(tmp_path / "s")
    assert store.done_evals() == set()
    store.write_records("evaluate-a", _recs(5), {"planner": "direct"})
    store.write_records("evaluate-b", _recs(3, seed=1), {"planner": "random"})
    assert store.done_evals() == {"evaluate-a", "evaluate-b"}
    table = store.read_records()
    assert table.num_rows == 8 and set(table.column("job_id").to_pylist()) == {
        "evaluate-a",
        "evaluate-b",
    }
    meta = pq.read_schema(store.records_path("evaluate-a")).metadata[b"intact.job"]
    assert json.loads(meta) == {"job_id": "evaluate-a", "planner": "direct"}


def test_rewriting_a_job_never_duplicates_rows(tmp_path):
    store = Store(tmp_path)
    store.write_records("evaluate-a", _recs(5), {})
    store.write_records("evaluate-a", _recs(5), {})
    assert store.read_records().num_rows == 5


def test_a_crash_mid_write_leaves_nothing_done(tmp_path, monkeypatch):
    store = Store(tmp_path)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(pq, "write_table", crash)
    with pytest.raises(KeyboardInterrupt):
        store.write_records("evaluate-a", _recs(5), {})
    assert store.done_evals() == set()
    monkeypatch.undo()
    store.write_records("evaluate-a", _recs(5), {})
    assert store.done_evals() == {"evaluate-a"} and store.read_records().num_rows == 5


def test_empty_records_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no records"):
        Store(tmp_path).write_records("evaluate-a", [], {})


def test_checkpoint_counts_only_with_its_hash_sidecar(tmp_path):
    import hashlib

    store = Store(tmp_path)
    d = store.local_dir("checkpoints", "train-x")
    (d / "epoch_1.pt").write_bytes(b"weights")
    assert store.checkpoint("train-x", 1) is None
    digest = hashlib.sha256(b"weights").hexdigest()
    (d / "epoch_1.pt.sha256").write_text(f"{digest}  epoch_1.pt\n")
    path, sha = store.checkpoint("train-x", 1)
    assert path.name == "epoch_1.pt" and sha == digest
    assert store.checkpoint("train-x", 2) is None


def test_ledger_counts_attempts_across_restarts(tmp_path):
    store = Store(tmp_path)
    store.record_failure("evaluate-a", "ValueError: x", "Traceback ...")
    Store(tmp_path).record_failure("evaluate-a", "ValueError: y", "Traceback 2")
    f = Store(tmp_path).failure("evaluate-a")
    assert (f.attempts, f.error, f.traceback) == (2, "ValueError: y", "Traceback 2")
    store.clear_failure("evaluate-a")
    assert store.failure("evaluate-a") is None


def test_objstore_alone_tells_a_local_root_from_a_bucket(tmp_path, monkeypatch):
    from orchestrator.store import objstore

    monkeypatch.chdir(tmp_path)
    for root in ("s", str(tmp_path / "s"), f"file://{tmp_path}/s", f"local://{tmp_path}/s"):
        assert objstore.is_local(root) and objstore.local_path(root) == tmp_path / "s"
    for root in ("s3://bucket/prefix?scheme=http", "gs://bucket"):
        assert not objstore.is_local(root) and objstore.local_path(root) is None
        assert objstore.canonical(root) == root
    assert objstore.is_uri(f"file://{tmp_path}/s") and not objstore.is_uri("s")
    assert objstore.canonical("s") == str(tmp_path / "s")
    store = Store(f"file://{tmp_path}/s")  # a file:// root is kept as written, read locally
    assert store.local and store.root == f"file://{tmp_path}/s"
    assert store.base == str(tmp_path / "s")
