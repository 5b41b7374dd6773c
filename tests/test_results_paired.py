"""Exact McNemar and paired differences on matched episodes, computed by hand."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest

from results import ResultsError, load
from results.stats import mcnemar_exact, rank_rows


def test_mcnemar_on_the_paper_counts_and_small_exact_tables():
    assert mcnemar_exact(358, 22) == pytest.approx(2.36e-79, rel=2e-3)
    assert mcnemar_exact(22, 358) == mcnemar_exact(358, 22)
    exact = Fraction(2 * sum(math.comb(380, i) for i in range(23)), 2**380)
    assert mcnemar_exact(358, 22) == pytest.approx(float(exact), rel=1e-12)
    assert mcnemar_exact(1, 5) == pytest.approx(14 / 64)  # 2 * (1 + 6) / 2^6
    assert mcnemar_exact(0, 5) == pytest.approx(1 / 16)  # 2 / 2^5
    assert mcnemar_exact(2, 10) == pytest.approx(158 / 4096)  # 2 * (1 + 12 + 66) / 2^12
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(2, 3) == 1.0
    # hundreds of thousands of discordant pairs stay finite and exact in log space
    assert 0.0 < mcnemar_exact(500_000, 501_000) < 1.0
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def test_average_ranks_with_ties():
    assert rank_rows([3.0, 1.0, 3.0, 2.0]).tolist() == [3.5, 1.0, 3.5, 2.0]
    assert rank_rows([[1, 1, 1], [5, 4, 4]]).tolist() == [[2, 2, 2], [3, 1.5, 1.5]]


def rec(task, seed, es, ep, planner, success, epoch=1, **extra):
    return dict(task=task, objective="g", planner=planner, protocol="official", epoch=epoch,
                train_seed=seed, eval_seed=es, episode=ep, start_id=ep, goal_id=ep + 25,
                success=success, **extra)  # fmt: skip


def flips(task, seed, both, a_only, b_only, neither, es=0, **extra):
    """Episodes with the given numbers of each outcome of (a, b)."""
    out, ep = [], 0
    for n, (sa, sb) in zip((both, a_only, b_only, neither), ((1, 1), (1, 0), (0, 1), (0, 0)),
                           strict=True):  # fmt: skip
        for _ in range(n):
            out += [rec(task, seed, es, ep, "direct", bool(sa), **extra),
                    rec(task, seed, es, ep, "cem", bool(sb), **extra)]  # fmt: skip
            ep += 1
    return out


def test_counts_of_each_flip_and_the_cluster_mean_difference():
    # runs (task, seed): (x, 0) 10 pairs, a - b = (5 - 1) / 10 = 40 points; (x, 1): (3 - 3) / 10
    # = 0; (y, 0): (2 - 0) / 4 = 50. Mean over runs 30 points.
    recs = flips("x", 0, 2, 5, 1, 2) + flips("x", 1, 1, 3, 3, 3) + flips("y", 0, 1, 2, 0, 1)
    p = load(recs).compare({"planner": "direct"}, {"planner": "cem"}, boot=2000)
    assert (p.pairs, p.both, p.a_only, p.b_only, p.neither) == (24, 4, 10, 4, 6)
    assert p.p_value == pytest.approx(mcnemar_exact(10, 4))
    assert p.success_a == pytest.approx(100 * 14 / 24)
    assert p.success_b == pytest.approx(100 * 8 / 24)
    assert p.diff == pytest.approx(30.0) and p.clusters == 3
    assert 0.0 <= p.ci[0] <= p.diff <= p.ci[1] <= 50.0
    assert p.per_task["y"] == {"pairs": 4, "a_only": 2, "b_only": 0, "both": 1, "neither": 1,
                               "p_value": 0.5}  # fmt: skip
    assert p.matched_on[:4] == ("task", "train_seed", "eval_seed", "episode")
    # every run with the same difference: the bootstrap interval collapses onto it
    same = flips("x", 0, 0, 2, 0, 2) + flips("x", 1, 0, 2, 0, 2)
    q = load(same).compare({"planner": "direct"}, {"planner": "cem"})
    assert q.ci == pytest.approx((50.0, 50.0))


def test_eval_seeds_average_within_a_run_before_runs():
    # one run, eval seed 0: 1 pair, a wins (100 points); eval seed 1: 3 pairs, ties (0 points)
    recs = flips("x", 0, 0, 1, 0, 0, es=0) + flips("x", 0, 0, 0, 0, 3, es=1)
    p = load(recs).compare({"planner": "direct"}, {"planner": "cem"})
    assert p.diff == pytest.approx(50.0) and p.pairs == 4


def test_unpaired_episodes_are_reported_and_other_conditions_refused():
    recs = flips("x", 0, 1, 1, 1, 1) + [rec("x", 0, 0, 99, "direct", True)]
    p = load(recs).compare({"planner": "direct"}, {"planner": "cem"})
    assert p.pairs == 4 and p.unmatched_a == 1 and "1 episodes of direct" in p.warnings[0]
    two_objectives = flips("x", 0, 1, 1, 1, 1) + flips("x", 0, 1, 1, 1, 1, objective_x=1)
    for r in two_objectives[8:]:
        r["objective"] = "l"
    q = load(two_objectives)
    with pytest.raises(ResultsError, match="'objective' has several values"):
        q.compare({"planner": "direct"}, {"planner": "cem"})
    pooled = q.compare({"planner": "direct"}, {"planner": "cem"}, within=("task", "objective"))
    assert pooled.pairs == 8 and pooled.clusters == 2
    with pytest.raises(ResultsError, match="same columns"):
        q.compare({"planner": "direct"}, {"objective": "g"})


def test_protocols_are_not_pooled_and_epochs_default_to_the_latest():
    recs = flips("x", 0, 0, 2, 0, 0, epoch=1) + flips("x", 0, 0, 0, 2, 0, epoch=2)
    p = load(recs).compare({"planner": "direct"}, {"planner": "cem"})
    assert (p.a_only, p.b_only) == (0, 2) and "latest epoch" in p.note
    assert load(recs).filter(epoch=1).compare({"planner": "direct"}, {"planner": "cem"}).a_only == 2
    moderate = flips("x", 0, 1, 0, 0, 0)
    for r in moderate:
        r["protocol"] = "moderate"
    mixed = load(flips("x", 0, 1, 0, 0, 0) + moderate)
    with pytest.raises(ResultsError, match="never pooled"):
        mixed.compare({"planner": "direct"}, {"planner": "cem"})
    both = mixed.compare({"planner": "direct"}, {"planner": "cem"}, pool_protocols=True)
    assert both.pairs == 2
    longer = [dict(r, history=3) for r in flips("x", 0, 1, 0, 0, 0)]
    histories = load([dict(r, history=1) for r in flips("x", 0, 1, 0, 0, 0)] + longer)
    with pytest.raises(ResultsError, match="mix history values"):
        histories.compare({"planner": "direct"}, {"planner": "cem"})
    by_history = histories.compare({"history": 1}, {"history": 3}, within=("task", "planner"))
    assert by_history.pairs == 2
