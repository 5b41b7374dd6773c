"""The Ray driver's reconciliation of evaluations whose answer never came (a link down as
the task ended): landed from the store's committed rows, but only once the records have
sat there unanswered past one look, so a task between its commit and its return is never
taken for lost (a healthy run said "landed without Ray's answer" and killed the worker)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from orchestrator.executors import ray_driver
from orchestrator.executors.base import RunReport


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
