"""Store faults: a damaged file is detected by its hash, never counted as done, reported,
moved aside, and recomputed by the next run; a full disk or a torn ledger does not take the
driver down; temporaries of killed writes are cleaned up."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from orchestrator.store import DAMAGED_DIR, Store

ROWS = [{"task": "t", "episode": e, "success": e % 2 == 0} for e in range(5)]


def _records(store: Store, eval_id: str = "evaluate-a") -> Path:
    return Path(store.write_records(eval_id, ROWS, {"config": {}}))


def _damaged(root: Path) -> list[str]:
    return sorted(p.name for p in (root / DAMAGED_DIR).rglob("*") if p.is_file())


def test_a_records_file_carries_its_hash_and_counts_as_done(tmp_path):
    store = Store(tmp_path)
    path = _records(store)
    side = path.with_name(path.name + ".sha256")
    assert side.read_text().split()[0] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert store.done_evals() == {"evaluate-a"}


@pytest.mark.parametrize("fault", ["truncate", "edit", "empty-sidecar", "edited-sidecar"])
def test_a_damaged_records_file_is_not_done_and_is_moved_aside(tmp_path, fault):
    store = Store(tmp_path)
    path = _records(store)
    side = path.with_name(path.name + ".sha256")
    data = path.read_bytes()
    if fault == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif fault == "edit":
        path.write_bytes(data[:-20] + bytes(20))
    elif fault == "empty-sidecar":
        side.write_text("")
    else:
        side.write_text("0" * 64 + "\n")
    reader = Store(tmp_path, create=False)  # status: reports, moves nothing
    assert reader.done_evals() == set() and len(reader.damaged) == 1
    assert path.exists()
    assert Store(tmp_path).done_evals() == set()  # a run: moved aside
    assert not path.exists() and _damaged(tmp_path)
    _records(Store(tmp_path))  # recomputed
    assert Store(tmp_path).done_evals() == {"evaluate-a"}


def test_a_records_file_from_before_sidecars_is_adopted_if_it_reads(tmp_path):
    store = Store(tmp_path)
    good = _records(store, "evaluate-old")
    good.with_name(good.name + ".sha256").unlink()
    cut = _records(store, "evaluate-cut")
    cut.with_name(cut.name + ".sha256").unlink()
    cut.write_bytes(cut.read_bytes()[:30])
    assert Store(tmp_path, create=False).done_evals() == {"evaluate-old"}
    assert not good.with_name(good.name + ".sha256").exists()  # a reader writes nothing
    assert Store(tmp_path).done_evals() == {"evaluate-old"}
    assert good.with_name(good.name + ".sha256").exists() and not cut.exists()


@pytest.mark.parametrize("fault", ["truncate", "empty-sidecar", "garbage-sidecar", "other-hash"])
def test_a_damaged_checkpoint_is_not_done(tmp_path, fault):
    store = Store(tmp_path)
    d = store.local_dir("checkpoints", "train-x")
    blob = os.urandom(4096)
    (d / "epoch_1.pt").write_bytes(blob)
    side = d / "epoch_1.pt.sha256"
    side.write_text(hashlib.sha256(blob).hexdigest() + "  epoch_1.pt\n")
    assert store.checkpoint("train-x", 1) is not None
    if fault == "truncate":
        (d / "epoch_1.pt").write_bytes(blob[:100])
    elif fault == "empty-sidecar":
        side.write_text("")
    elif fault == "garbage-sidecar":
        side.write_text("not a hash\n")
    else:
        side.write_text(hashlib.sha256(b"other").hexdigest() + "\n")
    reader = Store(tmp_path, create=False)
    assert reader.checkpoint("train-x", 1) is None and reader.damaged
    assert (d / "epoch_1.pt").exists()
    assert Store(tmp_path).checkpoint("train-x", 1) is None
    assert not (d / "epoch_1.pt").exists() and not side.exists()
    assert _damaged(tmp_path)


def test_a_failed_write_leaves_no_temporary_and_no_record(tmp_path, monkeypatch):
    store = Store(tmp_path)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pq, "write_table", full_disk)
    with pytest.raises(OSError, match="No space left"):
        _records(store)
    assert sorted(p.name for p in (tmp_path / "records").iterdir()) == []
    assert store.done_evals() == set()


def test_a_full_disk_does_not_crash_the_ledger(tmp_path, monkeypatch, capsys):
    import orchestrator.store.ledger as ledger

    store = Store(tmp_path)

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ledger, "write_text_atomic", full_disk)
    f = store.record_failure("evaluate-a", "ValueError: x", "tb")
    assert f.attempts == 1
    assert "cannot record the failure of evaluate-a" in capsys.readouterr().err


def test_a_torn_ledger_entry_is_set_aside(tmp_path):
    store = Store(tmp_path)
    (tmp_path / "ledger" / "evaluate-a.json").write_text('{"job_id": "evaluate-a", "att')
    assert store.failure("evaluate-a") is None
    assert store.record_failure("evaluate-a", "E", "tb").attempts == 1


def test_old_temporaries_are_cleaned_up(tmp_path):
    store = Store(tmp_path)
    old = tmp_path / "records" / ".evaluate-a.0123.tmp"
    new = tmp_path / "records" / ".evaluate-b.4567.tmp"
    old.write_bytes(b"x")
    new.write_bytes(b"y")
    past = time.time() - 7200
    os.utime(old, (past, past))
    assert store.clean_temporaries() == 1
    assert not old.exists() and new.exists()


def test_status_reports_a_damaged_file_and_writes_nothing(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    matrix = tmp_path / "m.yaml"
    store = tmp_path / "store"
    matrix.write_text(
        f"name: m\nstore: {store}\ntrain:\n  preset: smoke\n  axes: {{seed: [0], objective: "
        "[lewm]}\neval:\n  eval_seed: [0]\n  episodes: 2\n  planners: {random: {}}\n"
    )
    path = _records(Store(store), "evaluate-zzz")
    path.write_bytes(path.read_bytes()[:40])
    res = CliRunner().invoke(app, ["status", str(matrix)])
    assert res.exit_code == 0, res.output
    assert "damaged" in res.stdout and "evaluate-zzz.parquet" in res.stdout
    assert path.exists() and not (store / DAMAGED_DIR).exists()


def test_a_second_driver_is_refused_while_the_first_holds_the_store(tmp_path):
    from orchestrator.store import StoreError

    first, second = Store(tmp_path), Store(tmp_path)
    busy = pytest.raises(StoreError, match=r"is in use by another run \(pid \d+")
    with first.lock(), busy, second.lock():
        pass
    with Store(tmp_path).lock():  # released with the first
        pass


def _hold_lock(store: Path, seconds: float):
    """Another process holding the store's lock for `seconds` (then exiting); returns once
    it holds it."""
    import subprocess
    import sys

    code = (
        "import sys, time; sys.path.insert(0, sys.argv[2]); from orchestrator.store import "
        "Store; s = Store(sys.argv[1]); l = s.lock(); l.__enter__(); print('held', flush=True); "
        f"time.sleep({seconds})"
    )
    root = str(Path(__file__).resolve().parent.parent)
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(store), root], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_killed_driver_leaves_no_stale_lock(tmp_path):
    proc = _hold_lock(tmp_path, 60)
    try:
        from orchestrator.store import StoreError

        with pytest.raises(StoreError, match="in use"), Store(tmp_path).lock():
            pass
    finally:
        proc.kill()
        proc.wait(timeout=10)
    with Store(tmp_path).lock():
        pass


@pytest.mark.parametrize("fault", ["truncate", "same-size-edit", "edited-sidecar"])
def test_the_verified_index_never_hides_a_later_edit(tmp_path, fault):
    """Hashes checked once are remembered by size and mtime; an edit after that changes one
    of them (or the file is too recent to be trusted to the index) and is caught."""
    store = Store(tmp_path)
    path = _records(store)
    side = path.with_name(path.name + ".sha256")
    old = time.time() - 60
    for p in (path, side):
        os.utime(p, (old, old))
    assert store.done_evals() == {"evaluate-a"}
    assert (tmp_path / "records" / ".verified").read_text().startswith("evaluate-a.parquet\t")
    data = path.read_bytes()
    if fault == "truncate":
        path.write_bytes(data[:-30])
    elif fault == "same-size-edit":
        path.write_bytes(data[:-20] + bytes(20))
    else:
        side.write_text("0" * 64 + "\n")
    assert Store(tmp_path, create=False).done_evals() == set()


def test_a_recent_file_is_not_trusted_to_the_index(tmp_path):
    store = Store(tmp_path)
    _records(store)
    assert store.done_evals() == {"evaluate-a"}
    index = tmp_path / "records" / ".verified"
    assert not index.exists() or index.read_text() == ""


def test_a_second_driver_may_wait_for_the_store(tmp_path):
    """`wait_s`: a run that starts while another is ending (a stopped job's driver still
    exiting) takes the store once it is free; without waiting it is refused at once."""
    import time

    from orchestrator.store import StoreError

    proc = _hold_lock(tmp_path, 1.5)
    try:
        with pytest.raises(StoreError, match="in use"), Store(tmp_path).lock():
            pass
        t0 = time.monotonic()
        with Store(tmp_path).lock(wait_s=60):
            assert proc.poll() is not None  # taken only once the holder was gone
        assert time.monotonic() - t0 < 60
    finally:
        proc.kill()
        proc.wait(timeout=10)
