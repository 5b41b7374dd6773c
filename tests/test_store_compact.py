"""A store that stays fast: the declared records schema, compaction into partitioned parts,
and gc. Rows are synthesized here (nothing is trained); every store is a real `Store` on
real Parquet files."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import results
from cli.main import app
from intact.contract import RECORD_FIELDS
from orchestrator.store import Store
from orchestrator.store import compact as compaction
from orchestrator.store.records import (
    PARTS_DIR,
    PARTS_MANIFEST,
    SCHEMA_KEY,
    SCHEMA_VERSION,
    RecordsError,
    planner_struct,
    records_schema,
)

runner = CliRunner()

OBJECTIVE = {
    "actor_condition": "displacement",
    "actor_interaction": "matched",
    "actor_sharing": "shared",
    "endpoint_p": None,
    "forward_weight": 1.0,
    "goal_branch": "anchor_detached",
    "goal_intent": "displacement",
    "goal_weight": 0.05,
    "linearity_kind": "flexible",
    "linearity_weight": 0.0,
    "local_weight": 0.1,
    "sigreg_weight": 0.02,
}
PARAMS = {
    "direct": {"execute_blocks": 1, "horizon": 5},
    "pure_cem": {"elites": 30, "execute_blocks": 5, "horizon": 5, "iterations": 30,
                 "init_std": 1.0, "min_std": 0.0, "samples": 300, "seed": 0},
    "random": {"execute_blocks": 1, "horizon": 1, "seed": 0},
}  # fmt: skip


def rows(eval_id: str, task: str, objective: str, planner: str, seed: int, eval_seed: int,
         n: int = 4) -> list[dict]:  # fmt: skip
    """What `intact.evaluation` emits for one evaluation: JSON strings for the parameters."""
    digest = int(hashlib.sha256(eval_id.encode()).hexdigest(), 16)
    common = {
        "task": task, "objective": objective,
        "objective_config": json.dumps({**OBJECTIVE, "name": objective}, sort_keys=True),
        "train_seed": seed, "epoch": 3, "planner": planner, "planner_class": planner,
        "planner_params": json.dumps(PARAMS[planner], sort_keys=True), "protocol": "official",
        "evaluator_version": "official/1", "pair_source": "all", "history": 3, "hold": 1,
        "eval_seed": eval_seed, "budget": 50, "checkpoint_sha256": f"{digest:064x}"[:64],
        "dataset_sha256": "d" * 64, "manifest_sha256": "m" * 64, "code_version": "abc",
        "preset": "laptop", "device": "cpu", "torch_version": "2", "train_code_version": "t",
    }  # fmt: skip
    return [
        {**common, "episode": i, "start_id": i, "goal_id": i + 1,
         "success": (digest >> i) % 3 == 0, "steps": 50 - i, "final_distance": 1.0 / (i + 1),
         "planning_ms": 2.5, "planner_calls": 10, "candidates": 0, "cost_calls": 0,
         "sampled": 0}
        for i in range(n)
    ]  # fmt: skip


def write_old(store: Store, eval_id: str, recs: list[dict]) -> None:
    """A records file as the store wrote it before the declared schema (inferred types,
    JSON strings), with its sidecar."""
    table = pa.Table.from_pylist([{**r, "job_id": eval_id} for r in recs])
    table = table.replace_schema_metadata({"intact.job": json.dumps({"job_id": eval_id})})
    path = Path(store.records_path(eval_id))
    pq.write_table(table, path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    path.with_name(path.name + ".sha256").write_text(digest + "\n")


DESIGNS = [
    (task, objective, planner, seed, es)
    for task in ("pusht", "tworoom")
    for objective, planner in (("goal_intact", "direct"), ("goal_intact", "random"),
                               ("lewm", "pure_cem"))
    for seed in (0, 42)
    for es in (0, 1)
]  # fmt: skip


def fill(store: Store, *, old_every: int = 0, designs=DESIGNS, prefix: str = "e") -> list[str]:
    """One evaluation per design; every `old_every`-th in the old layout."""
    ids = []
    for i, d in enumerate(designs):
        eval_id = f"evaluate-{prefix}{i:04d}"
        recs = rows(eval_id, *d)
        if old_every and i % old_every == 0:
            write_old(store, eval_id, recs)
        else:
            store.write_records(eval_id, recs, {"matrix": "m", "matrix_hash": "h"})
        ids.append(eval_id)
    return ids


def content(table: pa.Table) -> tuple[int, str]:
    """Row count and a hash of the rows sorted (order-free, metadata-free)."""
    listed = sorted(json.dumps(r, sort_keys=True, default=str) for r in table.to_pylist())
    return len(listed), hashlib.sha256("\n".join(listed).encode()).hexdigest()


def table_csv(source: Path, *extra: str) -> str:
    res = runner.invoke(app, ["results", "table", str(source), "--format", "csv", *extra])
    assert res.exit_code == 0, res.output
    return res.stdout


def parts_state(store: Store) -> dict[str, tuple[int, int]]:
    """Every file under records/parts/ with its size and mtime."""
    root = store.parts_dir()
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# -- the schema -----------------------------------------------------------------------------
def test_records_are_written_in_the_declared_schema(tmp_path):
    store = Store(tmp_path)
    store.write_records(
        "evaluate-a", rows("evaluate-a", "pusht", "lewm", "pure_cem", 0, 0), {"matrix": "m",
        "matrix_hash": "h1", "train_job": "train-x"},
    )  # fmt: skip
    file = pq.read_table(store.records_path("evaluate-a"))
    schema = records_schema()
    assert file.schema.names == schema.names and set(RECORD_FIELDS) <= set(schema.names)
    assert all(file.schema.field(f.name).type == f.type for f in schema)
    assert file.schema.metadata[SCHEMA_KEY.encode()] == SCHEMA_VERSION.encode()
    row = file.to_pylist()[0]
    assert (row["job_id"], row["matrix"], row["matrix_hash"]) == ("evaluate-a", "m", "h1")
    assert row["planner_params"]["samples"] == 300 and row["planner_params"]["sigma0"] is None
    assert row["objective_config"]["name"] == "lewm"
    assert json.loads(row["job_meta"])["train_job"] == "train-x"
    # every planner's parameters, by name, in the one struct
    names = {planner_struct().field(i).name for i in range(planner_struct().num_fields)}
    assert {"horizon", "samples", "sigma0", "trust", "variant", "sigma"} <= names


def test_an_undeclared_column_is_kept_typed_and_an_unknown_parameter_refused(tmp_path):
    store = Store(tmp_path)
    recs = [{**r, "new_metric": 0.5 + i} for i, r in enumerate(rows("a", "pusht", "lewm",
                                                                      "direct", 0, 0))]  # fmt: skip
    store.write_records("evaluate-a", recs, {})
    schema = pq.read_schema(store.records_path("evaluate-a"))
    assert schema.names[-1] == "new_metric" and schema.field("new_metric").type == pa.float64()
    bad = rows("b", "pusht", "lewm", "direct", 0, 0)
    bad[0]["planner_params"] = json.dumps({"horizon": 5, "warp_factor": 9})
    with pytest.raises(RecordsError, match="warp_factor"):
        store.write_records("evaluate-b", bad, {})
    wrong = rows("c", "pusht", "lewm", "direct", 0, 0)
    wrong[0]["steps"] = "many"
    with pytest.raises(RecordsError, match="steps"):
        store.write_records("evaluate-c", wrong, {})
    assert store.done_evals() == {"evaluate-a"}


def test_results_room_names_the_parts_like_the_store():
    from results import query

    assert (query.PARTS_DIR, query.PARTS_MANIFEST) == (PARTS_DIR, PARTS_MANIFEST)


# -- compaction -----------------------------------------------------------------------------
def test_compaction_keeps_every_row_exactly_once_and_the_results(tmp_path):
    store = Store(tmp_path / "s")
    ids = fill(store, old_every=3)  # a store mixing old and new files
    before = content(store.read_records())
    done = store.done_evals()
    csv = table_csv(tmp_path / "s")
    q = results.load(tmp_path / "s").filter(task="pusht", objective="goal_intact")
    p_before = q.compare({"planner": "direct"}, {"planner": "random"}).p_value

    got = compaction.compact(store)
    assert (got.folded, got.rows) == (len(ids), before[0])
    assert {p.path.split("/part-")[0] for p in got.parts} == {
        f"task={t}/objective={o}" for t in ("pusht", "tworoom") for o in ("goal_intact", "lewm")
    }
    assert store.per_job_files() == {}
    fresh = Store(tmp_path / "s")
    assert fresh.done_evals() == done == set(ids)
    assert content(fresh.read_records()) == before
    assert table_csv(tmp_path / "s") == csv
    q = results.load(tmp_path / "s").filter(task="pusht", objective="goal_intact")
    assert q.types["planner_params"].startswith("STRUCT")
    assert q.compare({"planner": "direct"}, {"planner": "random"}).p_value == p_before
    assert results.load(tmp_path / "s").count() == before[0]


def test_a_mixed_old_and_new_store_reads_like_an_all_new_one(tmp_path):
    new, mixed = Store(tmp_path / "new"), Store(tmp_path / "mixed")
    fill(new)
    fill(mixed, old_every=2)
    assert table_csv(tmp_path / "mixed") == table_csv(tmp_path / "new")
    a, b = results.load(tmp_path / "new"), results.load(tmp_path / "mixed")
    assert a.types == b.types and b.types["objective_config"].startswith("STRUCT")
    assert b.check() == []
    cond = ({"planner": "direct"}, {"planner": "random"})
    assert (
        a.filter(objective="goal_intact").compare(*cond, within=("task",)).diff
        == b.filter(objective="goal_intact").compare(*cond, within=("task",)).diff
    )
    assert content(new.read_records().drop_columns(["matrix", "matrix_hash", "job_meta"])) == (
        content(mixed.read_records().drop_columns(["matrix", "matrix_hash", "job_meta"]))
    )
    # an all-old store still reads (strings), and groups the same
    old = Store(tmp_path / "old")
    for i, d in enumerate(DESIGNS):
        write_old(old, f"evaluate-e{i:04d}", rows(f"evaluate-e{i:04d}", *d))
    assert results.load(tmp_path / "old").types["planner_params"] == "VARCHAR"
    assert table_csv(tmp_path / "old") == table_csv(tmp_path / "new")


def test_a_second_compaction_changes_nothing_and_a_third_folds_only_the_new(tmp_path):
    store = Store(tmp_path)
    fill(store)
    compaction.compact(store)
    state = parts_state(store)
    again = compaction.compact(store)
    assert (again.folded, again.parts, again.cleaned, again.strays) == (0, [], 0, 0)
    assert parts_state(store) == state
    extra = [("cube", "lewm", "pure_cem", 0, 0), ("pusht", "lewm", "pure_cem", 7, 0)]
    new_ids = fill(store, designs=extra, prefix="n")
    third = compaction.compact(store)
    assert third.folded == 2 and sorted(e for p in third.parts for e in p.evals) == new_ids
    after = parts_state(store)
    assert {k: v for k, v in after.items() if k in state and k != PARTS_MANIFEST} == {
        k: v for k, v in state.items() if k != PARTS_MANIFEST
    }  # committed parts untouched
    assert Store(tmp_path).done_evals() == {f"evaluate-e{i:04d}" for i in range(len(DESIGNS))} | (
        set(new_ids)
    )
    assert Store(tmp_path).read_records().num_rows == 4 * (len(DESIGNS) + 2)


def test_a_crash_after_the_commit_counts_each_id_once_and_the_next_pass_cleans(
    tmp_path, monkeypatch
):
    store = Store(tmp_path / "s")
    ids = fill(store, old_every=4)
    before = content(store.read_records())
    csv = table_csv(tmp_path / "s")
    real = compaction.remove_files

    def crash(store, paths):
        paths = list(paths)
        if paths:
            raise OSError("killed between the commit and the deletions")
        real(store, paths)

    monkeypatch.setattr(compaction, "remove_files", crash)
    with pytest.raises(OSError, match="killed"):
        compaction.compact(store)
    monkeypatch.undo()
    assert set(store.per_job_files()) == set(ids)  # nothing deleted ...
    assert {e for p in store.parts() for e in p.evals} == set(ids)  # ... but all committed
    fresh = Store(tmp_path / "s")
    assert fresh.done_evals() == set(ids)
    assert content(fresh.read_records()) == before
    assert table_csv(tmp_path / "s") == csv
    assert results.load(tmp_path / "s").check() == []  # no episode twice
    got = compaction.compact(Store(tmp_path / "s"))
    assert (got.cleaned, got.folded) == (len(ids), 0)
    assert Store(tmp_path / "s").per_job_files() == {}
    assert content(Store(tmp_path / "s").read_records()) == before


def test_a_crash_before_the_commit_leaves_the_store_as_it_was(tmp_path, monkeypatch):
    store = Store(tmp_path / "s")
    ids = fill(store)
    before = content(store.read_records())

    def crash(self, parts, over):
        raise OSError("killed before the manifest rename")

    monkeypatch.setattr(Store, "write_parts", crash)
    with pytest.raises(OSError):
        compaction.compact(store)
    monkeypatch.undo()
    assert store.parts() == [] and set(store.per_job_files()) == set(ids)
    assert any(store.parts_dir().rglob("part-*.parquet"))  # stray, uncommitted parts
    assert content(Store(tmp_path / "s").read_records()) == before
    assert results.load(tmp_path / "s").count() == before[0]  # strays are not read
    got = compaction.compact(Store(tmp_path / "s"))
    assert got.strays > 0 and got.folded == len(ids)
    assert content(Store(tmp_path / "s").read_records()) == before


def test_a_damaged_part_is_moved_aside_and_its_evaluations_are_not_done(tmp_path):
    store = Store(tmp_path)
    ids = fill(store)
    compaction.compact(store)
    victim = store.parts()[0]
    path = store.parts_dir() / victim.path
    path.write_bytes(path.read_bytes()[:-40])  # truncated
    reader = Store(tmp_path, create=False)
    assert reader.done_evals() == set(ids) - set(victim.evals)
    assert path.exists()  # a read-only store moves nothing
    fresh = Store(tmp_path)
    assert fresh.done_evals() == set(ids) - set(victim.evals)
    assert not path.exists() and any((tmp_path / "damaged").rglob("part-*"))
    assert set(fresh.read_records()["job_id"].to_pylist()) == set(ids) - set(victim.evals)
    got = compaction.compact(fresh)
    assert got.dropped == [victim.path] and victim not in Store(tmp_path).parts()


def test_done_evals_is_warm_after_compaction(tmp_path, monkeypatch):
    store = Store(tmp_path)
    ids = fill(store)
    compaction.compact(store)
    parts = store.parts()
    old = 10**18 - 10**9  # mtimes out of the racy window, so the index may trust them
    for p in parts:
        os.utime(store.parts_dir() / p.path, ns=(old, old))
    assert Store(tmp_path).done_evals() == set(ids)  # cold: hashes, fills the index

    def no_hashing(path):
        raise AssertionError(f"hashed {path} again")

    for module in ("index", "parts", "verify"):  # every module of the store that hashes
        monkeypatch.setattr(f"orchestrator.store.{module}.sha256_file", no_hashing)
    assert Store(tmp_path).done_evals() == set(ids)  # warm: by the index alone


# -- gc -------------------------------------------------------------------------------------
MATRIX = """\
name: {name}
store: {store}
tasks: [tworoom]
data: {{seed: 0}}
train:
  preset: laptop
  overrides: {{epochs: 2}}
  axes:
    seed: [{seed}]
    objective: [lewm, goal_intact]
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1]
  episodes: 4
  planners:
    direct: {{}}
    pure_cem: {{samples: 300, iterations: 30, elites: 30}}
  except:
    - {{objective: lewm, planner: direct}}
    - {{objective: goal_intact, planner: pure_cem}}
"""


def matrix_file(tmp_path: Path, name: str, seed: int, store: Path) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(MATRIX.format(name=name, store=store, seed=seed))
    return path


def write_evaluations(o, store: Store) -> set[str]:  # type: ignore[no-untyped-def]
    """Records of every evaluation an opened matrix's checkpoints in `store` make possible;
    returns the evaluation ids."""
    ids = set()
    for slot in o.graph.evals:
        ck = store.checkpoint(slot.train_id, slot.epoch)
        assert ck is not None
        eval_id = slot.job(ck[1], o.code).id
        a = slot.axes
        store.write_records(
            eval_id, rows(eval_id, a["task"], a["objective"], a["planner"], a["seed"],
                          a["eval_seed"]), {"matrix": o.loaded.spec.name},
        )  # fmt: skip
        ids.add(eval_id)
    return ids


def populate(matrix: Path, store_root: Path) -> set[str]:
    """Fake checkpoints for every training cell of the matrix, and records of every
    evaluation they make possible; returns the evaluation ids."""
    from orchestrator.commands import open_matrix

    o = open_matrix(matrix, store_root)
    store = Store(store_root)
    for tr in o.graph.trains:
        folder = store.local_dir("checkpoints", tr.id)
        for epoch in o.graph.epochs_of(tr.id):
            data = f"{tr.id}/{epoch}".encode()
            (folder / f"epoch_{epoch}.pt").write_bytes(data)
            (folder / f"epoch_{epoch}.pt.sha256").write_text(hashlib.sha256(data).hexdigest())
    ids = write_evaluations(o, store)
    for ds in o.graph.datasets:
        (store_root / "datasets" / ds.id).mkdir(parents=True, exist_ok=True)
        (store_root / "datasets" / ds.id / "data.h5").write_bytes(b"x" * 100)
    return ids


def tree(root: Path) -> dict[str, int]:
    """Every file of the store and its size (the lock file aside: taking it writes it)."""
    return {
        str(p.relative_to(root)): p.stat().st_size
        for p in root.rglob("*")
        if p.is_file() and p.name != ".lock"
    }


@pytest.mark.parametrize("compacted", [False, True])
def test_gc_dry_run_lists_and_gc_removes_what_no_named_matrix_references(tmp_path, compacted):
    root = tmp_path / "store"
    a = matrix_file(tmp_path, "a", 0, root)
    b = matrix_file(tmp_path, "b", 42, root)
    ids_a, ids_b = populate(a, root), populate(b, root)
    (root / "datasets" / "dataset-orphan").mkdir()
    (root / "datasets" / "dataset-orphan" / "x.h5").write_bytes(b"y" * 1000)
    (root / "ledger" / "train-gone.json").write_text("{}")
    (root / "damaged" / "records").mkdir(parents=True)
    (root / "damaged" / "records" / "evaluate-x.parquet.123").write_bytes(b"z")
    if compacted:
        compaction.compact(Store(root))
    table_a = table_csv(a)
    snapshot = tree(root)

    res = runner.invoke(app, ["store", "gc", str(a), "--dry-run"])
    assert res.exit_code == 0, res.output
    assert tree(root) == snapshot  # nothing removed
    assert "dataset-orphan" in res.stdout and "train-gone" in res.stdout
    assert "damaged/records" in res.stdout and "dry run" in res.stdout
    if compacted:
        assert "would rewrite records/parts/" in res.stdout
    else:
        assert all(f"records/{e}.parquet" in res.stdout for e in ids_b)
    assert not any(f"records/{e}.parquet " in res.stdout for e in ids_a)

    res = runner.invoke(app, ["store", "gc", str(a)])
    assert res.exit_code == 0, res.output
    store = Store(root)
    assert store.done_evals() == ids_a
    assert set(store.read_records()["job_id"].to_pylist()) == ids_a
    assert not (root / "datasets" / "dataset-orphan").exists()
    assert not (root / "ledger" / "train-gone.json").exists()
    assert not any((root / "damaged").iterdir())
    from orchestrator.commands import open_matrix

    kept = {t.id for t in open_matrix(a, None).graph.trains}
    assert {p.name for p in (root / "checkpoints").iterdir()} == kept
    assert {p.name for p in (root / "datasets").iterdir()} == {
        d.id for d in open_matrix(a, None).graph.datasets
    }
    assert table_csv(a) == table_a
    if compacted:  # parts were rewritten without b's rows, and the old ones are gone
        listed = {store.parts_dir() / p.path for p in store.parts()}
        assert set(store.parts_dir().rglob("part-*.parquet")) == listed
    # a second gc has nothing left to do
    res = runner.invoke(app, ["store", "gc", str(a), "--dry-run"])
    assert "would remove 0 files or folders (0.00 MB) and 0 rows from 0 parts" in res.stdout


# -- the commands' errors ---------------------------------------------------------------------
def test_store_commands_refuse_bad_input_with_exit_2_and_remove_nothing(tmp_path):
    res = runner.invoke(app, ["store", "compact", str(tmp_path / "nowhere")])
    assert res.exit_code == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1 and "does not exist" in res.stderr

    root = tmp_path / "store"
    a = matrix_file(tmp_path, "a", 0, root)
    populate(a, root)
    other = matrix_file(tmp_path, "b", 42, tmp_path / "elsewhere")
    snapshot = tree(root)
    res = runner.invoke(app, ["store", "gc", str(a), str(other)])
    assert res.exit_code == 2 and "different stores" in res.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nstore: " + str(root) + "\ntrain: {axes: {objective: [nope]}}\n")
    res = runner.invoke(app, ["store", "gc", str(a), str(bad)])
    assert res.exit_code == 2 and "bad.yaml" in res.stderr
    assert tree(root) == snapshot

    with Store(root).lock():  # a run holds the store
        res = runner.invoke(app, ["store", "compact", str(root)])
        assert res.exit_code == 2 and "in use" in res.stderr
        res = runner.invoke(app, ["store", "gc", str(a)])
        assert res.exit_code == 2 and "in use" in res.stderr
    assert tree(root) == snapshot
    res = runner.invoke(app, ["store", "compact", str(a)])  # a matrix names its store
    assert res.exit_code == 0 and "folded 4 records files" in res.stdout


def test_compact_and_gc_refuse_an_object_store_without_conditional_writes(tmp_path):
    """An s3:// bucket is compacted (tests/test_store_bucket_compact.py); any other object
    store is refused by name before anything is opened."""
    res = runner.invoke(app, ["store", "compact", "gs://bucket/stores/x"])
    assert res.exit_code == 2 and res.stdout == ""
    assert "gs://bucket/stores/x" in res.stderr and "local store or an s3:// bucket" in res.stderr
    m = tmp_path / "m.yaml"
    m.write_text(MATRIX.format(name="m", store="gs://bucket/stores/x", seed=0))
    res = runner.invoke(app, ["store", "compact", str(m)])
    assert res.exit_code == 2 and "local store or an s3:// bucket" in res.stderr
    res = runner.invoke(app, ["store", "gc", str(m), "--store", "gs://bucket/stores/x"])
    assert res.exit_code == 2 and "local store or an s3:// bucket" in res.stderr


def test_a_file_that_does_not_fit_the_schema_stops_compaction_before_the_commit(tmp_path):
    store = Store(tmp_path)
    fill(store)
    bad = rows("evaluate-bad", "pusht", "lewm", "direct", 0, 0)
    bad[0]["planner_params"] = json.dumps({"horizon": 5, "warp_factor": 9})
    write_old(store, "evaluate-bad", bad)
    files = set(store.per_job_files())
    res = runner.invoke(app, ["store", "compact", str(tmp_path)])
    assert res.exit_code == 2 and "evaluate-bad.parquet: cannot fold" in res.stderr
    assert "warp_factor" in res.stderr
    assert store.parts() == [] and set(store.per_job_files()) == files


def test_the_executors_record_the_matrix_name_and_a_hash_of_its_spec(tmp_path):
    from orchestrator.commands import open_matrix
    from orchestrator.executors.base import records_meta
    from orchestrator.store.records import matrix_identity

    a = open_matrix(matrix_file(tmp_path, "a", 0, tmp_path / "s"), None)
    slot = a.graph.evals[0]
    meta = records_meta(slot, slot.job("c" * 64, a.code), matrix_identity(a.loaded))
    assert meta["matrix"] == "a" and len(meta["matrix_hash"]) == 16
    again = open_matrix(matrix_file(tmp_path, "a", 0, tmp_path / "s"), None)
    other = open_matrix(matrix_file(tmp_path, "a", 1, tmp_path / "s"), None)
    assert matrix_identity(again.loaded) == matrix_identity(a.loaded)
    assert matrix_identity(other.loaded)["matrix_hash"] != meta["matrix_hash"]
    # where it runs is not what it is: the same matrix on another store has the same hash
    (tmp_path / "elsewhere").mkdir()
    moved = open_matrix(matrix_file(tmp_path / "elsewhere", "a", 0, tmp_path / "s2"), None)
    assert matrix_identity(moved.loaded) == matrix_identity(a.loaded)
