"""`intact audit`: a small smoke-preset matrix run, then audited (every rerun equal, no
flip, exit 0); one stored record's outcome flipped through the store's own writer, and
the audit names the difference and the flip (exit 1); bad input exits 2 and writes nothing;
the results report shows the latest audit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch  # noqa: F401 - before any MuJoCo rendering
from typer.testing import CliRunner

from cli.main import app
from intact.provenance import code_identity
from orchestrator.executors.serial import run_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.store import Store

MATRIX = """\
name: audit-smoke
tasks: [tworoom]
train:
  preset: smoke
  axes: {seed: [0], objective: [lewm]}
eval:
  epochs: last
  eval_seed: [0]
  episodes: 4
  planners:
    random: {}
    pure_cem: {samples: 8, elites: 2, iterations: 2}
"""


@pytest.fixture
def ran(tmp_path: Path) -> tuple[Path, Store]:
    """The matrix, run into its store with the real code identity (real job ids)."""
    path = tmp_path / "audit.yaml"
    path.write_text(MATRIX)
    store = Store(tmp_path / "store")
    rep = run_matrix(load_matrix(path), store, code=code_identity())
    assert rep.ran == {"dataset": 1, "train": 1, "evaluate": 2} and not rep.failed
    return path, store


def _audit(path: Path, store: Store, *extra: str) -> tuple[int, str]:
    result = CliRunner().invoke(app, ["audit", str(path), "--store", store.root, *extra])
    return result.exit_code, result.output


def _latest(store: Store) -> dict:
    files = sorted(
        (Path(store.root) / "audit").glob("audit-*.json"), key=lambda p: p.stat().st_mtime_ns
    )
    return json.loads(files[-1].read_text())


def _flip_one(store: Store) -> str:
    """Rewrites one evaluation's records with episode 0's success flipped, through the
    store's own writer (so its sidecar hashes and the store counts it as done)."""
    done = sorted(store.done_evals())
    eval_id = done[0]
    rows = sorted(store.read_records({eval_id}).to_pylist(), key=lambda r: r["episode"])
    rows[0]["success"] = not rows[0]["success"]
    meta = {k: v for k, v in json.loads(rows[0]["job_meta"]).items() if k != "job_id"}
    store.write_records(eval_id, rows, meta)
    assert eval_id in store.done_evals()
    return eval_id


def test_audit_matches_then_finds_a_flipped_record(ran, tmp_path):
    path, store = ran
    code, out = _audit(path, store)
    assert code == 0, out
    assert "every rerun matched, no flip" in out and "not compared: " in out
    doc = _latest(store)
    assert doc["ok"] is True
    assert {f["kind"] for f in doc["findings"]} == {"dataset", "train", "evaluate"}
    assert all(f["equal"] for f in doc["findings"]) and len(doc["findings"]) == 4
    assert "planning_ms" in doc["excluded"] and "success" not in doc["excluded"]
    assert {"cpu", "cpu_capability", "torch", "threads"} <= set(doc["machine"])
    # batches 1, 2 and the stored 4, per planner; no flip at any
    assert {(c["planner"], c["batch"]) for c in doc["flips"]} == {
        (p, b) for p in ("random", "pure_cem") for b in (1, 2, 4)
    }
    assert sum(c["flips"] for c in doc["flips"]) == 0

    flipped = _flip_one(store)
    code, out = _audit(path, store, "--kinds", "evaluate", "--sample", "5")
    assert code == 1, out
    assert "differences found" in out
    doc = _latest(store)
    assert doc["ok"] is False and doc["kinds"] == ["evaluate"]
    bad = [f for f in doc["findings"] if not f["equal"]]
    assert [f["job_id"] for f in bad] == [flipped]
    assert any(d.startswith("success: 1 of 4 episodes (ep 0:") for d in bad[0]["differences"])
    planner = bad[0]["name"].split("/")[3]
    by_batch = {c["batch"]: c for c in doc["flips"] if c["planner"] == planner}
    assert by_batch[4]["flips"] == 1 and by_batch[1]["flips"] == 1  # episode 0 is in both
    assert by_batch[2]["flips"] == 1 and by_batch[1]["rate"] == 1.0

    report = CliRunner().invoke(app, ["results", "report", str(path), "--store", store.root])
    assert report.exit_code == 0, report.output
    md = (Path(store.root) / "report" / "report.md").read_text()
    assert "## Determinism audit" in md and "differences found" in md
    assert f"| evaluate | {flipped} |" in md and "| planner | batch | stored batch |" in md


def test_bad_input_exits_2_and_writes_nothing(tmp_path):
    path = tmp_path / "audit.yaml"
    path.write_text(MATRIX)
    empty = Store(tmp_path / "empty")
    code, out = _audit(path, empty)
    assert code == 2 and "nothing to audit" in out
    assert not (Path(empty.root) / "audit").exists()
    code, out = _audit(tmp_path / "missing.yaml", empty)
    assert code == 2
    code, out = _audit(path, empty, "--kinds", "train,bogus")
    assert code == 2 and "bogus" in out
    code, out = _audit(path, empty, "--sample", "0")
    assert code == 2 and "--sample" in out


def test_checkpoints_that_differ_in_bytes_are_compared_by_tensor(tmp_path):
    from orchestrator.audit import tensor_differences, time_like

    def save(name: str, weight: torch.Tensor, meta: dict) -> Path:
        path = tmp_path / name
        torch.save({"format": "x", "state_dict": {"w": weight}, "meta": json.dumps(meta)}, path)
        return path

    a = save("a.pt", torch.ones(3), {"torch": "2.0", "seed": 0})
    same = save("b.pt", torch.ones(3), {"torch": "2.1", "seed": 0})
    assert tensor_differences(a, same) == ([], ["meta torch: '2.0' vs '2.1'"])
    moved = save("c.pt", torch.tensor([1.0, 1.0, 1.5]), {"torch": "2.0", "seed": 0})
    weights, meta = tensor_differences(a, moved)
    assert weights == ["1 of 1 tensors differ: w: max |diff| 0.5"] and meta == []
    assert time_like("planning_ms") and time_like("wall_s") and not time_like("steps")
