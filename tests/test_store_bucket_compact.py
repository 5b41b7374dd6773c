"""`intact store compact` and `gc` on a store that is a bucket (moto's S3 server on
127.0.0.1, issue 32): the same rows and parts as on a local store, a second pass writes
nothing, a commit over a manifest someone else changed is refused, and a pass killed -9 at
each of its steps leaves a store that every reader (`done_evals`, `read_records`, `intact
results table`, `status`, `plan`, a resumed run) reads the same, each evaluation once; the
next pass (after the dead pass's lease expired) cleans up.

Checkpoints and datasets are fake commits (nothing is trained); records are synthesized as in
`tests/test_store_compact.py`, whose helpers this file shares."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pyarrow.fs as pafs
import pytest
from test_store_compact import DESIGNS, MATRIX, content, fill, write_evaluations
from typer.testing import CliRunner

from cli.main import app
from intact.contract import CHECKPOINTS_DIR, DATASETS_DIR, MANIFEST_FILE, SUMS_FILE, checkpoint_name
from orchestrator.store import Store, StoreError
from orchestrator.store import compact as compaction
from orchestrator.store.lease import TTL_VARIABLE, BucketLease
from orchestrator.store.objstore import epoch_dir
from orchestrator.store.records import PARTS_MANIFEST
from orchestrator.store.staging import publish

pytestmark = pytest.mark.waits  # each kill test waits out its dead pass's lease

runner = CliRunner()
ROOT = Path(__file__).resolve().parent.parent
TTL_S = "1"  # the lease of a pass killed -9 expires this soon (the server's clock: 1 s steps)


@pytest.fixture
def uri(aws, monkeypatch) -> str:
    """A store root in the test's own fresh bucket; leases expire in seconds."""
    monkeypatch.setenv(TTL_VARIABLE, TTL_S)
    return f"s3://{aws[1]}/stores/m"


def objects(store: Store, under: str = "records") -> dict[str, tuple[int, int]]:
    """Every object under a folder of the store, with its size and mtime."""
    base = store.base.rstrip("/")
    sel = pafs.FileSelector(f"{base}/{under}".rstrip("/"), recursive=True, allow_not_found=True)
    return {
        i.path.removeprefix(base + "/"): (i.size, i.mtime_ns)
        for i in store.fs.get_file_info(sel)
        if i.type == pafs.FileType.File and i.base_name != ".lease"
    }


def committed(store: Store) -> set[str]:
    """The manifest and the files of every part it lists (sidecars too)."""
    listed = {f"records/parts/{p.path}" for p in store.parts()}
    return {f"records/parts/{PARTS_MANIFEST}"} | listed | {f + ".sha256" for f in listed}


def csv_of(source: str) -> str:
    res = runner.invoke(app, ["results", "table", source, "--format", "csv"])
    assert res.exit_code == 0, res.output
    return res.stdout


# -- compaction against the local store -----------------------------------------------------
def test_compaction_on_a_bucket_writes_the_local_stores_parts_and_a_second_pass_nothing(
    uri, tmp_path
):
    local, bucket = Store(tmp_path / "local"), Store(uri)
    ids = fill(local)
    assert fill(bucket) == ids
    before = content(bucket.read_records())
    assert before == content(local.read_records())
    csv = csv_of(uri)

    res = runner.invoke(app, ["store", "compact", uri])  # refused before issue 32's item 4
    assert res.exit_code == 0, res.output
    assert f"store {uri}: folded {len(ids)} records files" in res.stdout
    compaction.compact(local)
    fresh = Store(uri, create=False)
    assert fresh.per_job_files() == {} and fresh.done_evals() == set(ids)
    assert content(fresh.read_records()) == before
    assert sorted(p.path for p in fresh.parts()) == sorted(p.path for p in local.parts())
    assert set(objects(fresh)) == committed(fresh)  # no per-job file, no stray part
    assert csv_of(uri) == csv == csv_of(str(tmp_path / "local"))

    state = objects(fresh)
    again = compaction.compact(Store(uri))
    assert (again.folded, again.parts, again.cleaned, again.strays) == (0, [], 0, 0)
    assert objects(fresh) == state  # a second pass writes nothing

    new_ids = fill(bucket, designs=[("cube", "lewm", "pure_cem", 0, 0)], prefix="n")
    third = compaction.compact(Store(uri))
    assert third.folded == 1 and [e for p in third.parts for e in p.evals] == new_ids
    after = objects(fresh)
    kept = {k: v for k, v in state.items() if not k.endswith(PARTS_MANIFEST)}
    assert {k: after[k] for k in kept} == kept  # committed parts untouched
    assert Store(uri, create=False).done_evals() == set(ids) | set(new_ids)


def test_a_commit_over_a_manifest_changed_since_the_pass_read_it_is_refused(uri, monkeypatch):
    store = Store(uri)
    fill(store, designs=DESIGNS[:4])
    first = compaction.compact(store)  # a manifest exists: the next commit is If-Match
    fill(store, designs=DESIGNS[4:8], prefix="n")
    ids = store.done_evals()
    before = content(store.read_records())
    theirs = json.dumps({"schema": "records/2", "parts": [p.to_json() for p in first.parts]})
    real = compaction.write_parts

    def meanwhile(st, table):  # another writer commits while this pass writes its parts
        out = real(st, table)
        with st.fs.open_output_stream(st.parts_path(PARTS_MANIFEST)) as f:
            f.write(theirs.encode())
        return out

    with monkeypatch.context() as patched, pytest.raises(StoreError) as refused:
        patched.setattr(compaction, "write_parts", meanwhile)
        compaction.compact(Store(uri))
    assert "the parts manifest changed since this pass read it" in str(refused.value)
    with store.fs.open_input_stream(store.parts_path(PARTS_MANIFEST)) as f:
        assert f.read().decode() == theirs  # theirs stands: never overwritten
    fresh = Store(uri, create=False)
    assert fresh.done_evals() == ids and content(fresh.read_records()) == before
    got = compaction.compact(Store(uri))  # the next pass starts over from theirs
    assert got.strays > 0 and got.folded == 4
    assert content(Store(uri, create=False).read_records()) == before

    # none existed when read (If-None-Match: *), one exists now: refused too
    empty = Store(f"{uri}-2")
    fill(empty, designs=DESIGNS[:2])
    stale = empty.read_manifest(for_update=True)
    assert not stale.exists
    compaction.compact(empty)
    with pytest.raises(StoreError, match="changed since"):
        empty.write_parts([], stale)
    assert len(empty.parts()) == 1


def test_a_part_of_another_size_is_damaged_and_its_evaluations_run_again(uri):
    store = Store(uri)
    ids = fill(store, designs=DESIGNS[:6])
    compaction.compact(store)
    victim = store.parts()[0]
    path = store.parts_path(victim.path)
    with store.fs.open_input_stream(path) as f:
        data = f.read()
    with store.fs.open_output_stream(path) as f:
        f.write(data[:-40])  # cut
    reader = Store(uri, create=False)
    assert reader.done_evals() == set(ids) - set(victim.evals)
    assert path in reader.damaged and objects(reader).get(f"records/parts/{victim.path}")
    writer = Store(uri)
    assert writer.done_evals() == set(ids) - set(victim.evals)
    assert f"records/parts/{victim.path}" not in objects(writer)
    assert any(k.startswith("damaged/records/parts/") for k in objects(writer, "damaged"))
    got = compaction.compact(writer)
    assert got.dropped == [victim.path] and victim not in Store(uri).parts()


# -- kills at each step ------------------------------------------------------------------------
def matrix_file(folder: Path, name: str, seed: int, store: str) -> Path:
    path = folder / f"{name}.yaml"
    text = MATRIX.format(name=name, store=store, seed=seed) + "tracking: {enabled: false}\n"
    path.write_text(text)
    return path


def populate(matrix: Path, tmp_path: Path) -> set[str]:
    """Fake commits of every dataset and epoch checkpoint of the matrix in its bucket
    store, and records of every evaluation they make possible; returns the eval ids."""
    from orchestrator.commands import open_matrix

    o = open_matrix(matrix, None)
    store = Store(o.store.root)
    files = tmp_path / "files"
    files.mkdir(exist_ok=True)
    for ds in o.graph.datasets:
        (files / MANIFEST_FILE).write_text(json.dumps({"id": ds.id}))
        (files / SUMS_FILE).write_text(f"{ds.id}\n")
        names = (MANIFEST_FILE, SUMS_FILE)
        publish(store.fs, store.artefact_path(DATASETS_DIR, ds.id), {n: files / n for n in names})
    for tr in o.graph.trains:
        for epoch in o.graph.epochs_of(tr.id):
            data = f"{tr.id}/{epoch}".encode()
            name = checkpoint_name(epoch)
            (files / name).write_bytes(data)
            (files / f"{name}.sha256").write_text(hashlib.sha256(data).hexdigest())
            where = store.artefact_path(CHECKPOINTS_DIR, f"{tr.id}/{epoch_dir(epoch)}")
            publish(store.fs, where, {n: files / n for n in (name, f"{name}.sha256")})
    return write_evaluations(o, store)


def readings(matrix: Path) -> dict[str, object]:
    """What every reader makes of the matrix's evaluations in its store (a fresh store
    object, as a new process has); no episode row of the store may be read twice."""
    from orchestrator.commands import open_matrix
    from orchestrator.executors.base import matrix_eval_ids

    o = open_matrix(matrix, None)
    store = Store(o.store.root, create=False)
    table = store.read_records()
    keys = [(r["job_id"], r["episode"]) for r in table.select(["job_id", "episode"]).to_pylist()]
    assert len(keys) == len(set(keys)), "an episode row read twice"
    done = store.done_evals() & matrix_eval_ids(o.graph, store, o.code)
    out: dict[str, object] = {"done": done, "rows": content(store.read_records(done))}
    for command in (["results", "table", "--format", "csv"], ["status"], ["plan"]):
        res = runner.invoke(app, [*command, str(matrix)])
        assert res.exit_code == 0, res.output
        out[command[0]] = res.stdout
    return out


# Runs in a process of its own and kills itself -9 at the step named (no `finally` runs, the
# lease stays behind): "parts" once one part is written, "commit" before the manifest's write,
# "committed" right after it, "deletions" once half the files to delete are gone.
KILL = """
import os, signal, sys
from orchestrator.store import Store
from orchestrator.store import compact as c
from orchestrator.store_commands import referenced

verb, matrix, step = sys.argv[1:]
die = lambda: os.kill(os.getpid(), signal.SIGKILL)
if step == "parts":
    real_part, calls = c.write_part, []
    def part(*args):
        if calls:
            die()
        calls.append(args)
        return real_part(*args)
    c.write_part = part
elif step in ("commit", "committed"):
    real_commit = Store.write_parts
    def commit(self, parts, over):
        if step == "commit":
            die()
        real_commit(self, parts, over)
        die()
    Store.write_parts = commit
elif verb == "compact":
    real_remove = c.remove_files
    def remove(store, paths):
        paths = list(paths)
        if paths:
            real_remove(store, paths[: len(paths) // 2])
            die()
    c.remove_files = remove
else:
    real_remove = c._remove
    c._remove = lambda store, path: (real_remove(store, path), die())
if verb == "compact":
    from orchestrator.store_commands import open_store
    c.compact(open_store(matrix))
else:
    st, _ = referenced([matrix], None)
    c.collect(st, lambda: referenced([matrix], None)[1], dry_run=False)
sys.exit(3)  # never killed: the step was not reached
"""


def kill_at(verb: str, matrix: Path, step: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", KILL, verb, str(matrix), step], env=env,
                          cwd=matrix.parent, capture_output=True, text=True)  # fmt: skip
    assert done.returncode == -9, (done.returncode, done.stderr[-2000:])


def wait_for_the_dead_lease(uri: str) -> None:
    """Takes over the killed pass's lease once it expired, and lets it go."""
    lease = BucketLease(uri)
    lease.acquire(wait_s=30)
    assert lease.took_over is not None  # it was the dead pass's
    lease.release()


@pytest.mark.parametrize("step", ["parts", "commit", "committed", "deletions"])
def test_a_compaction_killed_at_each_step_leaves_a_store_every_reader_reads_the_same(
    uri, tmp_path, step
):
    from orchestrator.commands import open_matrix
    from orchestrator.executors.serial import run_matrix

    matrix = matrix_file(tmp_path, "a", 0, uri)
    ids = populate(matrix, tmp_path)
    store = Store(uri)
    before = readings(matrix)
    assert before["done"] == ids and len(ids) == 4

    kill_at("compact", matrix, step)
    files = set(store.per_job_files())
    listed = {e for p in store.parts() for e in p.evals}
    if step in ("parts", "commit"):  # parts written, none committed
        assert not store.read_manifest().exists and files == ids
        assert any(k.endswith(".parquet") for k in objects(store, "records/parts"))
    else:  # committed: every id in a part, and some or all per-job files still there
        assert listed == ids
        assert files == ids if step == "committed" else 0 < len(files) < len(ids)
    assert readings(matrix) == before  # the dead pass's lease still stands: readers need none

    wait_for_the_dead_lease(uri)
    o = open_matrix(matrix, None)
    rep = run_matrix(o.loaded, Store(uri), code=o.code)  # a resume recomputes nothing
    assert sum(rep.ran.values()) == 0 and rep.skipped["evaluate"] == len(ids)
    got = compaction.compact(Store(uri))  # the next pass cleans up
    if step in ("parts", "commit"):
        assert got.strays > 0 and got.folded == len(ids)
    else:
        assert got.cleaned == len(files) and got.folded == 0 and got.strays == 0
    assert store.per_job_files() == {} and set(objects(store)) == committed(store)
    assert {e for p in store.parts() for e in p.evals} == ids
    assert readings(matrix) == before


@pytest.mark.parametrize("compacted", [False, True])
def test_gc_on_a_bucket_removes_what_no_named_matrix_references_as_on_disk(
    uri, tmp_path, compacted
):
    from orchestrator.commands import open_matrix

    a = matrix_file(tmp_path, "a", 0, uri)
    b = matrix_file(tmp_path, "b", 42, uri)
    ids_a = populate(a, tmp_path)
    populate(b, tmp_path)
    store = Store(uri)
    publish(store.fs, store.artefact_path(DATASETS_DIR, "dataset-orphan"), {"x.h5": a})
    store.record_failure("train-gone", "boom", "traceback")
    with store.fs.open_output_stream(store.artefact_path("damaged", "records/e.parquet.1")) as f:
        f.write(b"z")
    if compacted:
        compaction.compact(store)
    before = readings(a)
    snapshot = objects(store, "")

    res = runner.invoke(app, ["store", "gc", str(a), "--dry-run"])
    assert res.exit_code == 0, res.output
    assert objects(store, "") == snapshot  # nothing removed
    assert "datasets/dataset-orphan" in res.stdout and "ledger/train-gone.json" in res.stdout
    assert "damaged/records" in res.stdout and f"in store {uri}" in res.stdout
    assert ("would rewrite records/parts/" in res.stdout) == compacted

    res = runner.invoke(app, ["store", "gc", str(a)])
    assert res.exit_code == 0, res.output
    fresh = Store(uri, create=False)
    after = readings(a)
    assert fresh.done_evals() == ids_a and after.pop("status") in str(before.pop("status"))
    assert after == before  # the status said "1 damaged files ... moved aside" before
    o = open_matrix(a, None)
    left = objects(fresh, "")
    assert {k.split("/")[1] for k in left if k.startswith("checkpoints/")} == {
        t.id for t in o.graph.trains
    }
    assert {k.split("/")[1] for k in left if k.startswith("datasets/")} == {
        d.id for d in o.graph.datasets
    }
    assert not any(k.startswith(("ledger/", "damaged/")) for k in left)
    assert {k for k in left if k.startswith("records/parts/")} == (
        committed(fresh) if compacted else set()
    )
    res = runner.invoke(app, ["store", "gc", str(a), "--dry-run"])
    assert "would remove 0 files or folders (0.00 MB) and 0 rows from 0 parts" in res.stdout

    # the same on a local store: the same rows
    root = tmp_path / "local"
    root.mkdir()
    la, lb = matrix_file(root, "a", 0, str(root)), matrix_file(root, "b", 42, str(root))
    from test_store_compact import populate as populate_local

    populate_local(la, root)
    populate_local(lb, root)
    if compacted:
        compaction.compact(Store(root))
    assert runner.invoke(app, ["store", "gc", str(la)]).exit_code == 0
    assert content(Store(root).read_records()) == before["rows"]


@pytest.mark.parametrize("step", ["commit", "committed", "deletions"])
def test_a_gc_killed_at_each_step_leaves_the_kept_matrix_read_the_same(uri, tmp_path, step):
    from orchestrator.commands import open_matrix

    a = matrix_file(tmp_path, "a", 0, uri)
    b = matrix_file(tmp_path, "b", 42, uri)
    ids_a = populate(a, tmp_path)
    ids_b = populate(b, tmp_path)
    store = Store(uri)
    compaction.compact(store)  # parts holding both matrices' rows: gc rewrites them
    before = readings(a)
    old = store.parts()

    trains_b = {t.id for t in open_matrix(b, None).graph.trains}
    kill_at("gc", a, step)
    now = store.parts()
    left_b = {k.split("/")[1] for k in objects(store, CHECKPOINTS_DIR)} & trains_b
    if step == "commit":  # the rewritten parts are written, not committed
        assert now == old and len(objects(store, "records/parts")) > len(committed(store))
    else:
        assert {e for p in now for e in p.evals} == ids_a
    assert left_b == trains_b if step != "deletions" else 0 < len(left_b) < len(trains_b)
    assert readings(a) == before
    done = Store(uri, create=False).done_evals()
    assert ids_a <= done and (done - ids_a <= ids_b)

    wait_for_the_dead_lease(uri)
    res = runner.invoke(app, ["store", "gc", str(a)])  # the next pass finishes the job
    assert res.exit_code == 0, res.output
    assert Store(uri, create=False).done_evals() == ids_a and readings(a) == before
    assert {k for k in objects(store) if k.startswith("records/parts/")} == committed(store)
    res = runner.invoke(app, ["store", "gc", str(a), "--dry-run"])
    assert "would remove 0 files or folders (0.00 MB) and 0 rows from 0 parts" in res.stdout
