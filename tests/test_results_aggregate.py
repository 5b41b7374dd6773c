"""The reporting contract's aggregation, with expectations computed by hand."""

from __future__ import annotations

import pytest

from results import ResultsError, load


def rec(task, obj, seed, es, success, planner="direct", epoch=1, protocol="official", ep=0):
    return dict(task=task, objective=obj, planner=planner, train_seed=seed, eval_seed=es,
                episode=ep, success=success, epoch=epoch, protocol=protocol)  # fmt: skip


def unbalanced():
    # seed 0: eval seed 0 -> 1 of 1, eval seed 1 -> 0 of 3: checkpoint mean (100 + 0) / 2 = 50
    # seed 1: eval seed 0 -> 2 of 2 and eval seed 1 -> 1 of 2: checkpoint mean 75
    # contract: mean(50, 75) = 62.5, sample std |75 - 50| / sqrt(2) = 17.6777
    # pooled over the 8 episodes: 4 / 8 = 50
    recs = [rec("a", "g", 0, 0, True)] + [rec("a", "g", 0, 1, False, ep=i) for i in range(3)]
    recs += [rec("a", "g", 1, 0, True, ep=i) for i in range(2)]
    recs += [rec("a", "g", 1, 1, True), rec("a", "g", 1, 1, False, ep=1)]
    return recs


def test_eval_seeds_then_training_seeds_against_pooled_on_an_unbalanced_example():
    q = load(unbalanced())
    t = q.table()
    c = t.cell(("g", "direct"), ("a",))
    assert c.seeds == (0, 1) and c.values == pytest.approx((50.0, 75.0))
    assert c.mean == pytest.approx(62.5) and c.std == pytest.approx(17.67767, rel=1e-6)
    assert c.pooled == pytest.approx(50.0) and c.episodes == 8
    pooled = q.table(pooled=True).cell(("g", "direct"), ("a",))
    assert pooled.mean == pytest.approx(50.0) and pooled.std is None
    ck = q.checkpoints().to_pylist()
    assert [(r["train_seed"], r["success"], r["eval_seeds"]) for r in ck] == [
        (0, 50.0, [0, 1]),
        (1, 75.0, [0, 1]),
    ]
    assert any("unequal episode counts" in w and "1 of 3" in w for w in t.warnings)


def _two_tasks(b_rates=(0.4, 0.2)):
    recs = []
    for task, rates in (("a", (0.8, 0.6)), ("b", b_rates)):
        for seed, rate in enumerate(rates):
            for es in (0, 1):
                recs += [rec(task, "g", seed, es, i < int(rate * 10), ep=i) for i in range(10)]
    return recs


def test_macro_is_per_seed_then_across_seeds_and_worst_is_the_lowest_task():
    t = load(_two_tasks()).table()
    row = ("g", "direct")
    a, b = t.cell(row, ("a",)), t.cell(row, ("b",))
    assert (a.mean, b.mean) == (pytest.approx(70.0), pytest.approx(30.0))
    assert a.std == pytest.approx(14.14214, rel=1e-5)
    assert t.macro[row].values == pytest.approx((60.0, 40.0))
    assert t.macro[row].mean == pytest.approx(50.0)
    assert t.macro[row].std == pytest.approx(14.14214, rel=1e-5)
    assert t.worst[row] is b and t.worst_column[row] == ("b",)
    # seed effects that cancel across tasks: each task spreads 14.14, each run's average not
    t = load(_two_tasks(b_rates=(0.2, 0.4))).table()
    assert t.macro[row].values == pytest.approx((50.0, 50.0))
    assert t.macro[row].std == pytest.approx(0.0, abs=1e-9)


def test_missing_cells_stay_missing_and_incomplete_groups_warn():
    recs = _two_tasks() + [rec("a", "l", 0, 0, True, planner="pure_cem", ep=i) for i in range(4)]
    t = load(recs).table()
    row = ("l", "pure_cem")
    assert t.cell(row, ("b",)) is None and row not in t.macro and row not in t.worst
    assert t.cell(row, ("a",)).std is None  # one training seed: no spread
    assert "l/pure_cem/a: missing training seeds [1]" in t.warnings
    assert "l/pure_cem/a: missing evaluation seeds (train seed 0: [1])" in t.warnings
    assert not any(w.startswith("g/") for w in t.warnings)
    # by training seed, each group holds one seed: no group lacks one
    by_seed = load(recs).table(rows=("objective", "planner", "train_seed"))
    assert not any("missing training seeds" in w for w in by_seed.warnings), by_seed.warnings
    assert any("missing evaluation seeds" in w for w in by_seed.warnings)


def test_protocols_are_never_pooled_unless_asked():
    recs = [rec("a", "g", 0, 0, True), rec("a", "g", 0, 0, False, protocol="moderate")]
    q = load(recs)
    with pytest.raises(ResultsError, match="never pooled"):
        q.table()
    assert q.filter(protocol="moderate").table().cell(("g", "direct"), ("a",)).mean == 0.0
    both = q.table(rows=("protocol", "objective"), columns=("task",))
    assert both.cell(("official", "g"), ("a",)).mean == 100.0
    assert q.table(pool_protocols=True).cell(("g", "direct"), ("a",)).mean == 50.0


def test_two_planning_histories_are_refused_when_mixed_unless_pooled():
    recs = [dict(rec("a", "g", 0, 0, True), history=1), dict(rec("a", "g", 0, 0, False), history=3)]
    q = load(recs)
    with pytest.raises(ResultsError, match=r"mix history values \[1, 3\].*--pool\)"):
        q.table()
    assert q.filter(history=3).table().cell(("g", "direct"), ("a",)).mean == 0.0
    apart = q.table(rows=("history",), columns=("task",))
    assert apart.cell((1,), ("a",)).mean == 100.0 and apart.cell((3,), ("a",)).mean == 0.0
    assert q.table(pool_protocols=True).cell(("g", "direct"), ("a",)).mean == 50.0


def test_an_axis_left_out_is_refused_and_epochs_default_to_the_latest():
    recs = [rec("a", "g", 0, 0, True), rec("a", "g", 0, 0, False, planner="random")]
    with pytest.raises(ResultsError, match="'planner' has several values"):
        load(recs).table(rows=("objective",))
    recs = [rec("a", "g", 0, 0, False, epoch=1), rec("a", "g", 0, 0, True, epoch=2)]
    q = load(recs)
    assert q.table().cell(("g", "direct"), ("a",)).mean == 100.0
    assert q.filter(epoch=1).table().cell(("g", "direct"), ("a",)).mean == 0.0
    by_epoch = q.table(rows=("objective", "epoch"))
    assert by_epoch.rows == [("g", 1), ("g", 2)]


def test_runs_ending_at_different_epochs_warn():
    recs = [rec("a", "g", 0, 0, True, epoch=2), rec("a", "g", 1, 0, False, epoch=1)]
    t = load(recs).table()
    assert any("different epochs [1, 2]" in w for w in t.warnings)


def test_any_axis_as_rows_columns_or_filter_and_other_metrics():
    recs = _two_tasks()
    for r in recs:
        r["planning_ms"] = 2.0 if r["task"] == "a" else 4.0
    q = load(recs)
    t = q.table(rows=("task",), columns=("objective",), metric="planning_ms")
    assert t.cell(("a",), ("g",)).mean == pytest.approx(2.0)
    assert t.cell(("b",), ("g",)).mean == pytest.approx(4.0)
    assert not t.higher_is_better
    g = q.filter(task="b").group("objective").aggregate().groups.to_pylist()
    assert g[0]["mean"] == pytest.approx(30.0) and g[0]["seeds"] == [0, 1]


def test_bad_axes_and_metrics_name_the_column():
    q = load(_two_tasks())
    with pytest.raises(ResultsError, match="no column 'nope'"):
        q.table(rows=("nope",))
    with pytest.raises(ResultsError, match="both a row and a column"):
        q.table(rows=("task",), columns=("task",))
    with pytest.raises(ResultsError, match="no records match"):
        q.filter(task="zzz").table()


def test_the_table_is_the_same_to_the_last_bit_whatever_the_row_order():
    """Means of float sums depend on the order they are added in; the aggregation fixes the
    order (values sorted, seeds by number), so records read from per-job files or from
    compacted parts, in any order, give the same bits."""
    import random

    rng = random.Random(0)
    recs = []
    for seed in range(7):
        for es in range(9):
            for ep in range(7):
                r = rec("a", "g", seed, es, rng.random() < 0.37, ep=ep)
                r["final_distance"] = rng.random() / 3
                recs.append(r)
    seen = set()
    for trial in range(6):
        rows = list(recs)
        random.Random(trial).shuffle(rows)
        q = load(rows)
        cells = []
        for metric in ("success", "final_distance"):
            c = q.table(metric=metric).cell(("g", "direct"), ("a",))
            cells.append((c.mean, c.std, c.values, c.pooled))
        seen.add(repr(cells))
    assert len(seen) == 1, seen
