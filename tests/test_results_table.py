"""The reporting contract with hand-computed expectations."""

from __future__ import annotations

import csv
import io

import pytest

from results.table import render, success_table


def rec(task, obj, seed, es, success, planner="direct", epoch=1, protocol="official"):
    return dict(task=task, objective=obj, planner=planner, train_seed=seed, eval_seed=es,
                success=success, epoch=epoch, protocol=protocol)  # fmt: skip


def test_eval_seeds_then_training_seeds_not_pooled():
    # seed 0: eval seed 0 -> 1/1, eval seed 1 -> 0/3: checkpoint mean 50 (pooled would be 25)
    # seed 1: 2/2 -> 100. Mean 75, sample std 35.355.
    recs = [rec("tworoom", "g", 0, 0, True)] + [rec("tworoom", "g", 0, 1, False)] * 3
    recs += [rec("tworoom", "g", 1, 0, True)] * 2
    t = success_table(recs)
    c = t.cells[(("g", "direct"), "tworoom")]
    assert c.mean == pytest.approx(75.0) and c.std == pytest.approx(35.35534, rel=1e-5)
    assert (c.seeds, c.values) == ((0, 1), (50.0, 100.0))
    assert any("unequal episode counts" in w for w in t.warnings)


def _two_tasks():
    recs = []
    for task, by_seed in (("a", {0: 0.8, 1: 0.6}), ("b", {0: 0.4, 1: 0.2})):
        for seed, rate in by_seed.items():
            for es in (0, 1):
                k = int(rate * 10)
                recs += [rec(task, "g", seed, es, i < k) for i in range(10)]
    recs += [rec("a", "l", 0, 0, True, planner="pure_cem")] * 4  # only task a, one seed
    return recs


def test_macro_over_tasks_and_missing_cells():
    t = success_table(_two_tasks())
    a, b = t.cells[(("g", "direct"), "a")], t.cells[(("g", "direct"), "b")]
    assert (a.mean, b.mean) == (pytest.approx(70.0), pytest.approx(30.0))
    assert a.std == pytest.approx(14.1421, rel=1e-4)
    m = t.macro[("g", "direct")]  # per seed macro: 60, 40
    assert m.mean == pytest.approx(50.0) and m.std == pytest.approx(14.1421, rel=1e-4)
    assert ("l", "pure_cem") not in t.macro
    md = render(t, "markdown")
    assert "| l | pure_cem | 100.00 | -- | -- |" in md
    assert "| g | direct | 70.00 ± 14.14 | 30.00 ± 14.14 | 50.00 ± 14.14 |" in md
    assert any("l/pure_cem/a: missing training seeds [1]" in w for w in t.warnings)


def test_protocols_are_never_pooled_and_epochs_pick_the_latest():
    recs = [rec("a", "g", 0, 0, True), rec("a", "g", 0, 0, False, protocol="moderate")]
    with pytest.raises(ValueError, match="never pooled"):
        success_table(recs)
    assert success_table(recs, protocol="moderate").cells[(("g", "direct"), "a")].mean == 0.0
    recs = [rec("a", "g", 0, 0, False, epoch=1), rec("a", "g", 0, 0, True, epoch=2)]
    assert success_table(recs).cells[(("g", "direct"), "a")].mean == 100.0
    assert success_table(recs, epoch=1).cells[(("g", "direct"), "a")].mean == 0.0


def test_renderers_csv_and_latex_structure():
    t = success_table(_two_tasks())
    rows = list(csv.reader(io.StringIO(render(t, "csv"))))
    assert rows[0][:3] == ["objective", "planner", "a"] and "macro" in rows[0] and len(rows) == 3
    tex = render(t, "latex").splitlines()
    assert tex[0] == r"\begin{tabular}{llrrrr}" and tex[-1] == r"\end{tabular}"
    assert [tex[1], tex[3], tex[-2]] == [r"\toprule", r"\midrule", r"\bottomrule"]
    assert all(line.count("&") == 5 and line.endswith(r"\\") for line in tex[2:3] + tex[4:-2])
    assert r"$\pm$" in tex[5] or r"$\pm$" in tex[4]
    with pytest.raises(ValueError, match="allowed"):
        render(t, "yaml")
