"""The paper's headline estimator (`results.pooled`): one point per checkpoint, the equal-weight
mean over tasks of the metric and of success, checked against numpy/scipy by hand on a
synthetic table with a planted correlation."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy import stats

from results import ResultsError, load
from results.pooled import pooled

TASKS = ("cube", "pusht", "reacher", "tworoom")
OBJECTIVES = {"goal_intact": True, "waypoint_intact": True, "inverse": False}
SEEDS = (0, 42, 3072)
EPOCHS = (1, 2, 3)
EPISODES = 10


def _checkpoints():
    """(objective, seed, epoch, task, metric, successes out of EPISODES): success rises with
    the metric (planted), plus a deterministic per-task wobble so the task means differ."""
    rng = np.random.default_rng(7)
    out = []
    for o_i, objective in enumerate(OBJECTIVES):
        for s_i, seed in enumerate(SEEDS):
            for epoch in EPOCHS:
                for t_i, task in enumerate(TASKS):
                    m = 0.1 * epoch + 0.05 * s_i + 0.2 * o_i + 0.03 * t_i + rng.normal(0, 0.02)
                    k = int(np.clip(round(EPISODES * m + rng.integers(-1, 2)), 0, EPISODES))
                    out.append((objective, seed, epoch, task, float(m), k))
    return out


def _records(points, planners=("direct",)):
    rows = []
    for objective, seed, epoch, task, _, k in points:
        for planner in planners:
            for es in (0, 1):  # two evaluation seeds with the same outcomes
                for e in range(EPISODES):
                    rows.append(dict(task=task, objective=objective, planner=planner,
                                     protocol="official", epoch=epoch, train_seed=seed,
                                     eval_seed=es, episode=e, success=e < k))  # fmt: skip
    return rows


def _metrics(points, marked=True):
    rows = [dict(task=t, objective=o, train_seed=s, epoch=e, cka=m) for o, s, e, t, m, _ in points]
    if marked:
        for r in rows:
            r["cohort_headline"] = OBJECTIVES[r["objective"]]
    return pa.Table.from_pylist(rows)


def _by_hand(points, objectives):
    """The task means per checkpoint, in numpy; success as whole successes over all the
    checkpoint's episodes, so equal rates are equal floats (Spearman ties)."""
    xs, ks = {}, {}
    for o, s, e, _task, m, k in points:
        if o in objectives:
            xs.setdefault((o, s, e), []).append(m)
            ks.setdefault((o, s, e), []).append(k)
    keys = sorted(xs)
    x = np.array([np.mean(xs[c]) for c in keys])
    return x, np.array([sum(ks[c]) / (len(ks[c]) * EPISODES) for c in keys])


def test_the_pooled_estimator_is_pearson_and_spearman_of_the_task_means():
    pts = _checkpoints()
    c = pooled(load(_records(pts)), "cka", metrics=_metrics(pts), boot=300)
    x, y = _by_hand(pts, {"goal_intact", "waypoint_intact"})
    assert c.estimator == "pooled" and c.cohort == "headline" and c.tasks == TASKS
    assert c.n == 18 and c.runs == 6  # 2 cells x 3 seeds x 3 epochs; 2 x 3 runs
    assert c.pearson == pytest.approx(stats.pearsonr(x, y).statistic, abs=1e-12)
    assert c.spearman == pytest.approx(stats.spearmanr(x, y).statistic, abs=1e-12)
    assert c.pearson > 0.8  # the planted association
    assert c.pearson_ci[0] <= c.pearson <= c.pearson_ci[1]
    got = sorted(zip(c.points["x"].to_pylist(), c.points["y"].to_pylist(), strict=True))
    assert np.allclose(np.array(got)[:, 0], np.sort(x))
    # adjusted: both means centred within each epoch
    ep = np.array([e for _, _, e in sorted({(o, s, e) for o, s, e, *_ in pts if o != "inverse"})])
    xc = x - np.array([x[ep == v].mean() for v in ep])
    yc = y - np.array([y[ep == v].mean() for v in ep])
    assert c.adjusted_controls == ("epoch",)
    assert c.adjusted == pytest.approx(stats.pearsonr(xc, yc).statistic, abs=1e-12)
    # leave one epoch out
    logo = pooled(load(_records(pts)), "cka", metrics=_metrics(pts), boot=0, leave_out="epoch")
    keep = ep != 2
    out = {d["left_out"]: d for d in logo.logo}
    assert out["2"]["n"] == 12
    assert out["2"]["pearson"] == pytest.approx(stats.pearsonr(x[keep], y[keep]).statistic)


def test_the_cohort_keeps_only_the_marked_cells_unless_asked_for_all():
    pts = _checkpoints()
    q = load(_records(pts))
    every = pooled(q, "cka", metrics=_metrics(pts), cohort="all", boot=0)
    x, y = _by_hand(pts, set(OBJECTIVES))
    assert every.n == 27 and every.runs == 9
    assert every.pearson == pytest.approx(stats.pearsonr(x, y).statistic, abs=1e-12)
    marked = pooled(q, "cka", metrics=_metrics(pts), boot=0)
    assert set(marked.points["objective"].to_pylist()) == {"goal_intact", "waypoint_intact"}
    with pytest.raises(ResultsError, match="no checkpoint carries the headline cohort mark"):
        pooled(q, "cka", metrics=_metrics(pts, marked=False), boot=0)


def test_the_bootstrap_draws_whole_runs(monkeypatch):
    import results.pooled as P

    pts = _checkpoints()
    seen: list[np.ndarray] = []
    both = P._both

    def spy(x, y):
        seen.append(np.array(x))
        return both(x, y)

    monkeypatch.setattr(P, "_both", spy)
    c = pooled(load(_records(pts)), "cka", metrics=_metrics(pts), boot=50)
    run_of = {
        x: run
        for x, run in zip(c.points["x"].to_pylist(), c.points["run"].to_pylist(), strict=True)
    }
    members = {
        run: sorted(x for x, r in run_of.items() if r == run) for run in set(run_of.values())
    }
    resamples = seen[1:51]  # the point estimate comes first
    assert len(resamples) == 50
    for xs in resamples:
        assert len(xs) == 18  # 6 runs drawn, 3 checkpoints each
        values, counts = np.unique(xs, return_counts=True)
        times = dict(zip(values.tolist(), counts.tolist(), strict=True))
        for run, cks in members.items():  # a run comes with all its checkpoints, or not at all
            assert len({times.get(x, 0) for x in cks}) == 1, (run, times)
    # one run: every resample is that run, so the CI is the point itself
    one = [p for p in pts if p[0] == "goal_intact" and p[1] == 0]
    single = pooled(load(_records(one)), "cka", metrics=_metrics(one), boot=100)
    assert single.runs == 1 and single.pearson_ci == pytest.approx((single.pearson,) * 2)


def test_a_checkpoint_missing_a_task_is_refused_by_name_or_dropped_when_asked():
    pts = _checkpoints()
    hole = [p for p in pts if not (p[:3] == ("goal_intact", 42, 2) and p[3] == "reacher")]
    q = load(_records(pts))
    with pytest.raises(ResultsError, match="objective=goal_intact, train_seed=42, epoch=2 lacks "
                                           "task reacher"):  # fmt: skip
        pooled(q, "cka", metrics=_metrics(hole), boot=0)
    c = pooled(q, "cka", metrics=_metrics(hole), boot=0, missing="drop")
    assert c.n == 17 and len(c.dropped) == 1 and "reacher" in c.dropped[0]


def test_mixed_conditions_and_bad_options_are_refused():
    pts = _checkpoints()
    q = load(_records(pts, planners=("direct", "pure_cem")))
    with pytest.raises(ResultsError, match="mix planner values"):
        pooled(q, "cka", metrics=_metrics(pts), boot=0)
    ok = pooled(q.filter(planner="direct"), "cka", metrics=_metrics(pts), boot=0)
    assert ok.n == 18
    with pytest.raises(ResultsError, match="cannot leave out 'task'"):
        pooled(q.filter(planner="direct"), "cka", metrics=_metrics(pts), leave_out="task", boot=0)
    with pytest.raises(ResultsError, match="unknown cohort"):
        pooled(q, "cka", metrics=_metrics(pts), cohort="main", boot=0)


def test_the_analyze_rows_carry_the_mark_into_the_per_checkpoint_table():
    from intact.analysis import measure as kind
    from results.correlate import HEADLINE_COHORT, per_checkpoint

    assert kind.HEADLINE_COHORT == HEADLINE_COHORT  # the writer and the reader agree
    rows = pa.Table.from_pylist([
        {"task": "a", "objective": o, "train_seed": 0, "epoch": 1, "family": f, "metric": m,
         "value": 1.0, HEADLINE_COHORT: o == "goal_intact"}
        for o in ("goal_intact", "goal_intent") for f, m in (("family", "cka"), ("geometry", "srs"))
    ])  # fmt: skip
    wide = per_checkpoint(rows, "analyze").to_arrow().to_pylist()
    assert {r["objective"]: r[HEADLINE_COHORT] for r in wide} == {
        "goal_intact": True, "goal_intent": False,
    }  # fmt: skip


def test_the_cli_names_the_estimator_the_cohort_and_the_tasks(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    pts = _checkpoints()
    records, side = tmp_path / "episodes.parquet", tmp_path / "analysis.parquet"
    pq.write_table(pa.Table.from_pylist(_records(pts)), records)
    pq.write_table(_metrics(pts), side)
    base = ["results", "correlate", str(records), "--metrics", str(side), "--metric", "cka"]
    res = CliRunner().invoke(app, [*base, "--estimator", "pooled", "--boot", "50"])
    assert res.exit_code == 0, res.output
    assert "pooled checkpoint-level estimator" in res.output
    assert "headline cohort: 18 checkpoints of 6 runs" in res.output
    assert "cube, pusht, reacher, tworoom" in res.output
    res = CliRunner().invoke(app, [*base, "--estimator", "pooled", "--cohort", "all", "--boot",
                                   "0", "--format", "json"])  # fmt: skip
    assert res.exit_code == 0 and '"n": 27' in res.output and '"runs": 9' in res.output
    res = CliRunner().invoke(app, [*base, "--boot", "0"])  # the default: exploratory
    assert res.exit_code == 0 and "exploratory task-centred" in res.output
    bad = CliRunner().invoke(app, [*base, "--estimator", "pooled", "--cluster", "objective"])
    assert bad.exit_code == 2 and "task-centred" in bad.output
    bad = CliRunner().invoke(app, [*base, "--estimator", "nope"])
    assert bad.exit_code == 2 and "allowed: task-centred, pooled" in bad.output
