"""Task-centred correlations on an example small enough to compute by hand."""

from __future__ import annotations

import math

import pyarrow as pa
import pytest

from results import ResultsError, load

# (x = planning_ms, y = steps) per checkpoint, two tasks of three training seeds each.
POINTS = {"a": [(1, 2), (2, 4), (3, 9)], "b": [(10, 50), (11, 50), (12, 53)]}


def records():
    out = []
    for task, pts in POINTS.items():
        for seed, (x, y) in enumerate(pts):
            for es in (0, 1):  # two evaluation seeds with the same values: means unchanged
                out.append(dict(task=task, objective="g" if seed < 2 else "l", planner="direct",
                                protocol="official", epoch=1, train_seed=seed, eval_seed=es,
                                episode=0, success=seed % 2 == 0, planning_ms=float(x),
                                steps=y))  # fmt: skip
    return out


def test_task_centred_pearson_and_spearman_by_hand():
    # centred x: a [-1, 0, 1], b [-1, 0, 1]; centred y: a [-3, -1, 4], b [-1, -1, 2]
    # Pearson: sum xy = 7 + 3 = 10, sum x^2 = 4, sum y^2 = 26 + 6 = 32 -> 10 / sqrt(128)
    # Spearman: ranks within task, centred: x [-1, 0, 1] twice; y a [-1, 0, 1], b [-.5, -.5, 1]
    # -> (2 + 1.5) / sqrt(4 * 3.5)
    c = load(records()).correlate("planning_ms", target="steps", boot=500)
    assert c.pearson == pytest.approx(10 / math.sqrt(128))
    assert c.spearman == pytest.approx(3.5 / math.sqrt(14))
    assert c.n == 6 and c.groups == 2
    assert c.pearson_ci[0] <= c.pearson <= c.pearson_ci[1] <= 1.0
    assert c.points["x_centred"].to_pylist() == pytest.approx([-1, 0, 1, -1, 0, 1])


def test_leave_one_group_out_and_an_external_metrics_table():
    c = load(records()).correlate("planning_ms", target="steps", leave_out="task", boot=0)
    out = {x["left_out"]: x for x in c.logo}
    # without a: b alone: x [-1, 0, 1], y [-1, -1, 2] -> 3 / sqrt(2 * 6)
    assert out["a"]["pearson"] == pytest.approx(3 / math.sqrt(12))
    assert out["b"]["spearman"] == pytest.approx(1.0)
    probe = pa.table({"task": ["a", "a", "a", "b", "b", "b"], "train_seed": [0, 1, 2] * 2,
                      "probe_r2": [1.0, 2.0, 3.0, 10.0, 11.0, 12.0]})  # fmt: skip
    ext = load(records()).correlate("probe_r2", target="steps", metrics=probe, boot=0)
    assert ext.pearson == pytest.approx(10 / math.sqrt(128))


def test_correlations_refuse_what_they_cannot_answer():
    q = load(records())
    with pytest.raises(ResultsError, match="does not vary"):
        q.filter(task="a").correlate("episode", target="steps", boot=0)
    with pytest.raises(ResultsError, match="at least 3"):
        q.filter(train_seed=0).correlate("planning_ms", target="steps", boot=0)
    with pytest.raises(ResultsError, match="cannot group by 'nope'"):
        q.correlate("planning_ms", target="steps", center=("nope",), boot=0)


def _epoch_records(points):
    """(task, train_seed, epoch, x, y) -> records with planning_ms = x and steps = y."""
    return [dict(task=t, objective="g", planner="direct", protocol="official", epoch=e,
                 train_seed=s, eval_seed=0, episode=0, success=True, planning_ms=float(x),
                 steps=y)
            for t, s, e, x, y in points]  # fmt: skip


def test_the_partial_correlation_takes_out_the_drift_over_epochs():
    # within each epoch x and y rise together; across epochs x rises while y falls
    pts = [
        ("a", 0, 1, 1, 1), ("a", 1, 1, 2, 2), ("a", 0, 2, 11, -9), ("a", 1, 2, 12, -8),
        ("b", 0, 1, 5, 5), ("b", 1, 1, 7, 7), ("b", 0, 2, 15, -5), ("b", 1, 2, 17, -3),
    ]  # fmt: skip
    c = load(_epoch_records(pts)).correlate("planning_ms", target="steps", boot=0)
    assert c.pearson < -0.8
    assert c.partial == pytest.approx(1.0) and c.partial_controls == ("epoch",)


def test_the_partial_correlation_also_takes_out_a_cohort_offset():
    # two cohorts: within each, x and y rise together; the second sits higher in x and lower
    # in y, so pooled they anti-correlate, and centred per cohort too they agree exactly
    pts = []
    for cohort, dx, dy in (("main", 0, 0), ("replication", 20, -20)):
        for t, s, e, x, y in [("a", 0, 1, 1, 1), ("a", 1, 1, 2, 2), ("a", 0, 2, 3, 3),
                              ("a", 1, 2, 4, 4), ("b", 0, 1, 1, 2), ("b", 1, 1, 3, 4),
                              ("b", 0, 2, 5, 6), ("b", 1, 2, 7, 8)]:  # fmt: skip
            recs = _epoch_records([(t, s, e, x + dx, y + dy)])
            pts += [{**r, "cohort": cohort} for r in recs]
    c = load(pts).correlate("planning_ms", target="steps", boot=0)
    assert c.partial_controls == ("epoch", "cohort")
    assert c.pearson < 0 and c.partial == pytest.approx(1.0)


def test_a_run_cluster_bootstrap_resamples_whole_runs():
    # one run per task: every resample draws the same runs, so the CI is the point itself
    pts = [("a", 0, 1, 1, 1), ("a", 0, 2, 2, 3), ("a", 0, 3, 3, 2),
           ("b", 0, 1, 4, 4), ("b", 0, 2, 5, 7), ("b", 0, 3, 6, 5)]  # fmt: skip
    q = load(_epoch_records(pts))
    runs = q.correlate("planning_ms", target="steps", boot=200, cluster=("objective", "train_seed"))
    assert runs.pearson_ci == pytest.approx((runs.pearson, runs.pearson))
    points = q.correlate("planning_ms", target="steps", boot=200)
    assert points.pearson_ci[0] < points.pearson < points.pearson_ci[1]
    with pytest.raises(ResultsError, match="cannot group by 'nope'"):
        q.correlate("planning_ms", target="steps", cluster=("nope",), boot=0)


def test_per_checkpoint_keeps_a_metric_the_first_checkpoint_lacks():
    from results.correlate import per_checkpoint

    rows = pa.Table.from_pylist([
        {"task": "a", "objective": "lewm", "train_seed": 0, "epoch": 1, "family": "geometry",
         "metric": "srs", "value": 1.0},
        {"task": "a", "objective": "gi", "train_seed": 0, "epoch": 1, "family": "family",
         "metric": "cka", "value": 0.5},
    ])  # fmt: skip
    wide = per_checkpoint(rows, "analyze")
    assert {"geometry.srs", "family.cka"} <= set(wide.types)
