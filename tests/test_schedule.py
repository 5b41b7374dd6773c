"""The makespan's lower bound (`orchestrator.executors.base.Schedule`): the jobs' own
core-seconds over the cores, or the longest chain of jobs that wait on each other."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from orchestrator.executors.base import Schedule


def _graph(*cells: tuple[str, str]) -> SimpleNamespace:
    """A graph of training cells (cell id, its dataset's id) on one task."""
    trains = [SimpleNamespace(id=c, axes={"task": "t"}, inputs={"dataset": d}) for c, d in cells]
    return SimpleNamespace(trains=trains)


def test_the_bound_is_the_work_over_the_cores_or_the_longest_chain():
    s = Schedule(cores=2)
    s.add("dataset", "d", 10.0, cpus=2)  # 20 core-s
    s.add("train", "c1", 100.0, cpus=1)
    s.add("train", "c2", 40.0, cpus=1)
    s.add("evaluate", "e1", 30.0, cpus=1, follows="c1")  # waits for c1's last checkpoint
    s.add("evaluate", "e2", 50.0, cpus=1, follows="c1")
    s.add("evaluate", "e3", 70.0, cpus=1)  # an earlier epoch's: in no chain past its job
    s.close(_graph(("c1", "d"), ("c2", "d")), makespan_s=180.0)
    assert s.work == {"dataset": 20.0, "train": 140.0, "evaluate": 150.0}
    assert s.spread_s == pytest.approx(155.0)
    assert s.chain_s == pytest.approx(10 + 100 + 50)  # d -> c1 -> e2
    assert s.bound_s == pytest.approx(160.0)
    line = s.summary()
    assert "makespan 180.0 s against a lower bound of 160.0 s = 1.125x" in line
    assert "jobs' 310.0 core-s over 2 CPUs: 155.0 s; longest chain 160.0 s" in line


def test_a_part_the_store_held_counts_nothing_and_untimed_jobs_are_said():
    s = Schedule(cores=4)
    s.add("evaluate", "e1", 12.0, cpus=1, follows="c1")  # c1 and d were in the store
    s.untimed = 1
    s.close(_graph(("c1", "d")), makespan_s=13.0)
    assert s.chain_s == 12.0 and s.bound_s == 12.0
    assert s.summary().endswith("1 job(s) untimed)")


def test_rungs_run_one_after_another():
    first, second = Schedule(cores=2), Schedule(cores=2)
    first.add("train", "c1", 10.0, cpus=1)
    second.add("evaluate", "e1", 6.0, cpus=2)
    first.close(_graph(("c1", "d")), 11.0)
    second.close(_graph(("c1", "d")), 7.0)
    both = Schedule().then(first).then(second)
    assert both.makespan_s == 18.0 and both.chain_s == 16.0
    assert both.work == {"train": 10.0, "evaluate": 12.0} and both.spread_s == 11.0
    assert both.bound_s == 16.0
