"""A matrix whose store is a bucket (moto's S3 server on 127.0.0.1): no file of the run is
read from or written to a shared disk, and the records are those of the same matrix on a
local store (same rows, successes and checkpoint hashes); a resume after an epoch's object
is deleted trains that epoch only; a wrong endpoint or bucket is one line and exit 2."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pyarrow.fs as pafs
import pytest
from typer.testing import CliRunner

from cli.main import app
from intact.presets import PRESETS
from orchestrator.executors.serial import run_matrix
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import LoadedMatrix
from orchestrator.store import DAMAGED_DIR, Store
from orchestrator.store.staging import ATTEMPTS_DIR, COMMIT_FILE, read_commit

MATRIX = """\
name: toy-s3
tasks: [tworoom]
train:
  preset: toy
  axes: {seed: [0], objective: [goal_intact]}
  resources: {cpus: 1}
eval:
  epochs: all
  eval_seed: [0]
  episodes: 3
  planners: {direct: {}, random: {}}
  resources: {cpus: 1}
"""
RAN = {"dataset": 1, "train": 1, "evaluate": 4}  # 2 epochs x 2 planners
TIMING = ("planning_ms",)  # the one column a rerun may change
runner = CliRunner()


def _matrix(folder: Path, store: str | None = None) -> LoadedMatrix:
    path = folder / "toy-s3.yaml"
    path.write_text(MATRIX + (f"store: {store}\n" if store else ""))
    return load_matrix(path)


def _rows(store: Store) -> list[dict[str, Any]]:
    rows = [
        {k: v for k, v in r.items() if k not in TIMING} for r in store.read_records().to_pylist()
    ]
    return sorted(rows, key=lambda r: (r["job_id"], r["episode"]))


def _hashes(store: Store, loaded: LoadedMatrix) -> dict[tuple[str, int], str | None]:
    graph = expand_matrix(loaded, "c0")
    out = {}
    for t in graph.trains:
        for e in graph.epochs_of(t.id):
            ck = store.checkpoint(t.id, e)
            out[(t.id, e)] = ck[1] if ck else None
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory, toy_preset):
    """The matrix on a local store: what the bucket's run must equal."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(PRESETS, "toy", toy_preset)
        root = tmp_path_factory.mktemp("local")
        loaded = _matrix(root)
        store = Store(root / "store")
        rep = run_matrix(loaded, store, code="c0")
        assert not rep.failed and rep.ran == RAN
        return _rows(store), _hashes(store, loaded)


def _keys(fs: pafs.FileSystem, prefix: str) -> set[str]:
    sel = pafs.FileSelector(prefix, recursive=True, allow_not_found=True)
    return {
        i.path[len(prefix) + 1 :] for i in fs.get_file_info(sel) if i.type == pafs.FileType.File
    }


def test_the_serial_executor_on_a_bucket_writes_what_a_local_store_holds(aws, reference, tmp_path):
    fs, bucket = aws
    uri = f"s3://{bucket}/stores/toy"
    loaded = _matrix(tmp_path, uri)
    store = Store(loaded.spec.store_path)
    assert not store.local
    rep = run_matrix(loaded, store, code="c0")
    assert not rep.failed, [store.failure(f) for f in rep.failed]
    assert rep.ran == RAN
    ref_rows, ref_hashes = reference
    assert _hashes(store, loaded) == ref_hashes and None not in ref_hashes.values()
    assert _rows(store) == ref_rows and len(ref_rows) == 4 * 3
    assert {r["checkpoint_sha256"] for r in ref_rows} == set(ref_hashes.values())

    # every artefact is a commit in the bucket; nothing of the store is on a local disk
    keys = _keys(fs, f"{bucket}/stores/toy")
    (train,) = expand_matrix(loaded, "c0").trains
    for folder in (f"checkpoints/{train.id}/epoch_1", f"checkpoints/{train.id}/epoch_2"):
        commit = read_commit(fs, f"{bucket}/stores/toy/{folder}")
        assert commit is not None and set(commit.files) == {
            f"{folder[-7:]}.pt",
            f"{folder[-7:]}.pt.sha256",
            f"{folder[-7:]}.state.pt",
            "metrics.jsonl",
        }
        assert f"{folder}/{COMMIT_FILE}" in keys
    assert sum(k.startswith("records/") and k.endswith(".parquet") for k in keys) == 4
    assert any(k.startswith("datasets/") and k.endswith("/manifest.json") for k in keys)
    assert not any(p.name.startswith("s3") for p in tmp_path.iterdir())
    nodes = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert nodes == ["node-local"]  # the serial "node"; the driver's lease is in the bucket
    assert fs.get_file_info(f"{bucket}/stores/toy/.lease").type == pafs.FileType.NotFound
    assert not any((tmp_path / "cache" / "node-local" / "work").iterdir())  # cleaned up

    again = run_matrix(loaded, Store(uri), code="c0")
    assert sum(again.ran.values()) == 0 and again.skipped == RAN


@pytest.fixture
def finished(aws, tmp_path):
    """A bucket holding the finished matrix, run by the console script (`store:` in the
    matrix), which ends with the matrix's table read from the bucket."""
    fs, bucket = aws
    uri = f"s3://{bucket}/stores/toy"
    loaded = _matrix(tmp_path, uri)
    res = runner.invoke(app, ["run", str(loaded.path), "--local", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert f"ran {RAN}, already done {{}}, failed 0" in res.stdout
    assert "direct" in res.stdout and "random" in res.stdout  # the table's planners
    return fs, bucket, uri, loaded


def test_a_deleted_epoch_object_retrains_that_epoch_only(finished, monkeypatch):
    import intact.train
    from intact.provenance import code_identity

    fs, bucket, uri, loaded = finished
    (train,) = expand_matrix(loaded, code_identity()).trains
    base = f"{bucket}/stores/toy/checkpoints/{train.id}"
    first = read_commit(fs, f"{base}/epoch_1")
    second = read_commit(fs, f"{base}/epoch_2")
    fs.delete_file(f"{base}/epoch_2/{ATTEMPTS_DIR}/{second.attempt}/epoch_2.pt")

    # a read-only look sees the damage without repairing it
    looking = Store(uri, create=False)
    assert looking.checkpoint(train.id, 2) is None and looking.damaged
    assert read_commit(fs, f"{base}/epoch_2") == second

    saved: list[int] = []
    real = intact.train.save_train_state

    def spy(path: Path, **kw: Any) -> None:
        saved.append(kw["epoch"])
        real(path, **kw)

    monkeypatch.setattr(intact.train, "save_train_state", spy)
    store = Store(uri)
    rep = run_matrix(loaded, store, code=code_identity())
    assert not rep.failed and rep.ran == {"train": 1}
    assert rep.skipped == {"dataset": 1, "evaluate": 4}  # the same bytes: the same evaluations
    assert saved == [2]  # resumed from epoch 1's state, fetched from the bucket
    assert read_commit(fs, f"{base}/epoch_1") == first  # not published again
    again = read_commit(fs, f"{base}/epoch_2")
    assert again.attempt != second.attempt
    assert again.files["epoch_2.pt"] == second.files["epoch_2.pt"]
    assert any(k.startswith(f"{DAMAGED_DIR}/") for k in _keys(fs, f"{bucket}/stores/toy"))


def test_plan_and_status_read_the_bucket(finished, tmp_path):
    fs, bucket, uri, loaded = finished
    path = str(loaded.path)
    res = runner.invoke(app, ["status", path])
    assert res.exit_code == 0, res.output
    assert f"store {uri}" in res.stdout
    assert "goal_intact" in res.stdout and "2/2" in res.stdout and "6/6" in res.stdout
    assert "not started" not in res.stdout
    res = runner.invoke(app, ["plan", path])
    assert res.exit_code == 0, res.output
    assert "│ evaluate │    4 │    4 │      0 │      0 │" in res.stdout
    # the same matrix pointed at an empty prefix of the bucket by --store: all to run
    res = runner.invoke(app, ["plan", path, "--store", f"s3://{bucket}/elsewhere"])
    assert res.exit_code == 0, res.output
    assert "│ evaluate │    4 │    0 │      0 │      4 │" in res.stdout
    assert f"store s3://{bucket}/elsewhere" in res.stdout
    # the results room reads the bucket through the matrix, --store a URI too
    for extra in ([], ["--store", uri]):
        res = runner.invoke(app, ["results", "table", path, "--format", "csv", *extra])
        assert res.exit_code == 0, res.output
        assert "goal_intact,direct" in res.stdout.replace(" ", ""), res.stdout
    assert not any(p.name.startswith("s3") for p in tmp_path.iterdir())


def test_the_results_commands_read_a_bucket_store_by_its_uri(finished, tmp_path):
    """A bare `s3://` store is a SOURCE like a store folder: no matrix file needed."""
    fs, bucket, uri, loaded = finished
    res = runner.invoke(app, ["results", "table", uri, "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert "goal_intact,direct" in res.stdout.replace(" ", ""), res.stdout
    res = runner.invoke(app, ["results", "report", uri, "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "Results: toy" in (tmp_path / "rep" / "report.md").read_text()
    empty = runner.invoke(app, ["results", "table", f"s3://{bucket}/nothing/here"])
    assert empty.exit_code == 0 and "no records in" in empty.stdout, empty.output
    both = runner.invoke(app, ["results", "table", uri, "--store", uri])
    assert both.exit_code == 2 and "--store: only with a matrix YAML" in both.output
    assert not any(p.name.startswith("s3") for p in tmp_path.iterdir())


def test_an_unreachable_endpoint_or_a_missing_bucket_is_one_line_exit_2(aws, tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]
    loaded = _matrix(tmp_path)
    cases = [
        (f"s3://{aws[1]}-missing/p", "bucket", "does not exist"),
        (f"s3://x/p?endpoint_override=127.0.0.1:{closed}&scheme=http", "cannot reach", "x/p"),
        ("s3://x/p?nope=1", "unknown option 'nope'", "endpoint_override"),
    ]
    for command in ("plan", "status", "run"):
        for uri, *said in cases:
            t0 = time.monotonic()
            local = ["--local"] if command == "run" else []
            res = runner.invoke(app, [command, str(loaded.path), "--store", uri, *local])
            assert time.monotonic() - t0 < 20, (command, uri)
            assert res.exit_code == 2, (command, uri, res.output)
            assert res.stdout == "" and len(res.stderr.strip().splitlines()) == 1, res.stderr
            assert all(s in res.stderr for s in said), res.stderr
    assert not any(p.name.startswith("s3") for p in tmp_path.iterdir())


def test_a_crashed_training_job_resumes_from_the_bucket_alone(
    aws, reference, tmp_path, monkeypatch
):
    """A training job that dies after epoch 1 was published, then runs again on another
    machine (a fresh node cache, no work folder): it fetches epoch 1 from the bucket and
    trains epoch 2 only, and the matrix ends with the local store's records."""
    import intact.train

    fs, bucket = aws
    uri = f"s3://{bucket}/stores/toy"
    loaded = _matrix(tmp_path, uri)
    real = intact.train.save_train_state
    saved: list[int] = []

    def dies_in_epoch_2(path: Path, **kw: Any) -> None:
        if kw["epoch"] == 2:
            raise RuntimeError("the worker died")
        real(path, **kw)

    monkeypatch.setattr(intact.train, "save_train_state", dies_in_epoch_2)
    first = run_matrix(loaded, Store(uri), code="c0")
    (train,) = expand_matrix(loaded, "c0").trains
    assert first.failed == [train.id] and first.ran == {"dataset": 1, "evaluate": 2}
    assert read_commit(fs, f"{bucket}/stores/toy/checkpoints/{train.id}/epoch_2") is None

    def spy(path: Path, **kw: Any) -> None:
        saved.append(kw["epoch"])
        real(path, **kw)

    monkeypatch.setattr(intact.train, "save_train_state", spy)
    monkeypatch.setenv("INTACT_CACHE", str(tmp_path / "another-machine"))
    second = run_matrix(loaded, Store(uri), code="c0")
    assert not second.failed and second.ran == {"train": 1, "evaluate": 2}
    assert saved == [2]
    ref_rows, ref_hashes = reference
    store = Store(uri)
    assert _hashes(store, loaded) == ref_hashes and _rows(store) == ref_rows


def test_a_two_node_ray_cluster_on_a_bucket_writes_what_a_local_store_holds(
    aws, reference, tmp_path, monkeypatch, s3_endpoint
):
    """Two Ray nodes on 127.0.0.1 sharing nothing but the bucket, whose endpoint this time
    travels in the store URI (the workers read the credentials from their environment)."""
    import os

    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    from orchestrator.executors.ray_executor import run_matrix_ray

    fs, bucket = aws
    monkeypatch.delenv("AWS_ENDPOINT_URL")
    host = s3_endpoint.split("://", 1)[1]
    uri = f"s3://{bucket}/stores/toy?endpoint_override={host}&scheme=http"
    loaded = _matrix(tmp_path, uri)
    assert loaded.spec.store_path == uri
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "node_ip_address": "127.0.0.1", "include_dashboard": False},
    )
    cluster.add_node(num_cpus=1, node_ip_address="127.0.0.1")
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
        assert len(nodes) == 2
        store = Store(uri)
        rep = run_matrix_ray(loaded, store, code="c0")
        assert not rep.failed, [store.failure(f) for f in rep.failed]
        assert rep.ran == RAN
        ref_rows, ref_hashes = reference
        assert _hashes(store, loaded) == ref_hashes and _rows(store) == ref_rows
        used = {p.name[len("node-") :] for p in (tmp_path / "cache").glob("node-*")}
        assert used and used <= nodes  # each worker's cache is its own node's
        again = run_matrix_ray(loaded, Store(uri), code="c0")
        assert sum(again.ran.values()) == 0 and again.skipped == RAN
    finally:
        ray.shutdown()
        cluster.shutdown()
        os.environ.pop("RAY_ADDRESS", None)


def test_a_second_driver_on_the_same_bucket_prefix_is_refused(aws):
    """The lock of a remote store: a local file keyed by its URI (one machine's drivers)."""
    from orchestrator.store import StoreError

    _, bucket = aws
    uri = f"s3://{bucket}/stores/toy"
    with Store(uri).lock():
        with pytest.raises(StoreError, match="in use by another run"), Store(uri).lock():
            pass
        with Store(f"s3://{bucket}/stores/other").lock():
            pass  # another prefix is another store
    with Store(uri).lock():
        pass  # released with its holder
