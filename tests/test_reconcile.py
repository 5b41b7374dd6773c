"""The Ray driver's bookkeeping, on fakes. Reconciliation of evaluations whose answer never
came (a link down as the task ended): landed from the store's committed rows, but only once
the records have sat there unanswered past one look, so a task between its commit and its
return is never taken for lost (a healthy run said "landed without Ray's answer" and killed
the worker). And the order of the cores: a checkpoint's jobs wait while training cells hold
or wait for every CPU, and then go out longest first."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from orchestrator.executors import ray_driver
from orchestrator.executors.base import RunReport, Schedule


class _Store:
    def __init__(self, done: set[str]) -> None:
        self.done = done
        self.cleared: list[str] = []

    def done_evals(self) -> set[str]:
        return set(self.done)

    def read_records(self, ids: set[str]) -> Any:
        import pyarrow as pa

        return pa.table({"success": [True, False]})

    def clear_failure(self, job_id: str) -> None:
        self.cleared.append(job_id)


def _pass(store: _Store, pending: dict[str, tuple[str, str, Any]]) -> Any:
    p = object.__new__(ray_driver._Pass)
    p.store, p.pending, p.report = store, dict(pending), RunReport()
    p.sent, p.in_store, p.reconciled = {}, set(), 0.0
    p.schedule = Schedule()
    p.said, p.landings = [], []
    p.say = p.said.append
    p.landed = lambda kind, job_id, extra, result: p.landings.append((job_id, result))
    return p


@pytest.fixture
def clock(monkeypatch):
    now = [1000.0]
    monkeypatch.setattr(ray_driver.time, "monotonic", lambda: now[0])
    monkeypatch.setattr(ray_driver.ray, "cancel", lambda ref, force=False: None)
    monkeypatch.setattr(ray_driver, "EVALUATE", SimpleNamespace(summarize=lambda r: len(r)))
    return now


def test_records_in_the_store_land_an_unanswered_evaluation_at_the_next_look(clock):
    store = _Store(done={"e1"})
    p = _pass(store, {"r1": ("evaluate", "e1", None), "r2": ("evaluate", "e2", None)})
    p.reconcile()  # first sight of both refs: their clocks start
    clock[0] += ray_driver.RECONCILE_S + 1
    p.reconcile()  # e1's records are in the store: marked, its answer may be on the way
    assert p.landings == [] and set(p.pending) == {"r1", "r2"}
    clock[0] += ray_driver.RECONCILE_S / 3
    p.reconcile()  # still unanswered at the next look: landed once, from its rows
    assert p.landings == [("e1", 2)] and set(p.pending) == {"r2"}  # summarised from 2 rows
    assert p.report.ran["evaluate"] == 1 and store.cleared == ["e1"]
    assert any("landed without Ray's answer" in s for s in p.said)
    assert "r1" not in p.sent and "r1" not in p.in_store
    clock[0] += ray_driver.RECONCILE_S
    p.reconcile()
    assert len(p.landings) == 1  # never twice


def test_an_answer_after_the_first_sight_of_its_records_is_the_one_counted(clock):
    store = _Store(done={"e1"})
    p = _pass(store, {"r1": ("evaluate", "e1", None)})
    p.reconcile()
    clock[0] += ray_driver.RECONCILE_S + 1
    p.reconcile()  # records seen: the task is between its commit and its return
    p.drop("r1")  # Ray's answer arrives, and the drain loop takes the ref
    clock[0] += ray_driver.RECONCILE_S / 3
    p.reconcile()
    assert p.landings == [] and p.said == [] and p.in_store == set() and p.sent == {}


def _scheduling_pass(cores: float, watcher: Any = None) -> Any:
    p = object.__new__(ray_driver._Pass)
    p.pending, p.deferred, p.held, p.resend, p.cpus = {}, [], [], {}, {}
    p.schedule, p.cores_read, p.watcher = Schedule(cores=cores), 1e18, watcher
    p.sent_order = []

    def sender(job_id: str) -> Any:
        def send() -> str:
            p.sent_order.append(job_id)
            return f"ref-{job_id}"

        return send

    p.sender = sender
    return p


def _slot(train_id: str) -> Any:
    return SimpleNamespace(train_id=train_id)


def test_a_checkpoints_jobs_wait_while_cells_fill_the_cores_then_go_longest_first():
    p = _scheduling_pass(cores=2)
    for cell in ("c1", "c2", "c3"):  # three cells of one CPU: two run, one waits
        p.cpus[cell] = 1.0
        p.pending[f"ref-{cell}"] = ("train", cell, None)
    for job_id, cost in (("short", 1.0), ("long", 9.0), ("mid", 4.0)):
        p.resend[job_id] = p.sender(job_id)
        p.send("evaluate", job_id, (_slot("c1"), None), cost, p.holds())
    assert p.sent_order == [] and len(p.held) == 3  # a core freed now goes to c3
    p.release()
    assert p.sent_order == []
    del p.pending["ref-c1"]  # c1 landed: c2 and c3 hold both cores
    p.release()
    assert p.sent_order == []
    del p.pending["ref-c2"]  # one core is free of training
    p.release()
    assert p.sent_order == ["long", "mid", "short"] and p.held == []
    assert set(p.pending) == {"ref-c3", "ref-long", "ref-mid", "ref-short"}
    p.resend["late"] = p.sender("late")
    p.send("evaluate", "late", (_slot("c3"), None), 2.0, p.holds())  # sent at once now
    assert p.sent_order[-1] == "late"


def test_a_cell_sent_again_after_a_pause_still_counts_and_a_watcher_sees_every_job_at_once():
    p = _scheduling_pass(cores=1)
    p.cpus["c1"] = 1.0
    p.deferred = [(0.0, "train", "c1", None)]  # lost with its host: about to be sent again
    p.resend["e"] = p.sender("e")
    p.send("evaluate", "e", (_slot("c0"), None), 1.0, p.holds())
    assert p.sent_order == [] and len(p.held) == 1
    pruned = _scheduling_pass(cores=1, watcher=lambda *a: [])
    pruned.cpus["c1"] = 1.0
    pruned.pending["ref-c1"] = ("train", "c1", None)
    pruned.resend["e"] = pruned.sender("e")
    pruned.send("evaluate", "e", (_slot("c1"), None), 1.0, pruned.holds())
    assert pruned.sent_order == ["e"]  # a search's pruner needs evaluations while cells train
