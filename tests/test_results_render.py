"""Renderers: `--` for missing cells, LaTeX booktabs structure with the best entry in bold,
CSV and JSON that parse, warnings kept under human-readable tables."""

from __future__ import annotations

import csv
import io
import json

import pytest

from results import ResultsError, load
from results.render import render, tex_escape


def rec(task, obj, seed, es, success, planner="direct", ep=0):
    return dict(task=task, objective=obj, planner=planner, train_seed=seed, eval_seed=es,
                episode=ep, success=success, epoch=1, protocol="official")  # fmt: skip


def table():
    recs = []
    for obj, rates in (("g", {"a": (0.8, 0.6), "b": (0.4, 0.2)}),
                       ("l", {"a": (0.5, 0.5), "b": (0.9, 0.7)})):  # fmt: skip
        for task, by_seed in rates.items():
            for seed, rate in enumerate(by_seed):
                recs += [rec(task, obj, seed, 0, i < int(rate * 10), ep=i) for i in range(10)]
    recs += [rec("a", "x_y", 0, 0, True, planner="pure_cem", ep=i) for i in range(4)]
    return load(recs).table()


def test_latex_is_a_booktabs_tabular_with_the_best_per_column_in_bold():
    lines = render(table(), "latex").splitlines()
    assert lines[0] == r"\begin{tabular}{llrrrr}" and lines[-1] == r"\end{tabular}"
    assert [lines[1], lines[3], lines[-2]] == [r"\toprule", r"\midrule", r"\bottomrule"]
    assert lines[2] == r"objective & planner & a & b & macro & worst \\"
    body = lines[4:-2]
    assert len(body) == 3 and all(b.count("&") == 5 and b.endswith(r"\\") for b in body)
    g, l, x = body
    # a: x_y/pure_cem 100 best; b: l 80; macro: l per seed 70, 60 -> 65 ± 7.07; worst: l 50
    assert g.startswith(r"g & direct & 70.00 $\pm$ 14.14 & 30.00 $\pm$ 14.14 & ")
    assert r"\textbf{80.00 $\pm$ 14.14}" in l and r"\textbf{65.00 $\pm$ 7.07}" in l
    assert l.endswith(r"\textbf{50.00 $\pm$ 0.00} \\")
    assert x == r"x\_y & pure\_cem & \textbf{100.00} & -- & -- & -- \\"
    assert tex_escape("50% & $x_1#") == r"50\% \& \$x\_1\#"


def test_markdown_text_and_html_show_missing_cells_and_warnings():
    t = table()
    md = render(t, "markdown")
    assert "| x_y | pure_cem | 100.00 | -- | -- | -- |" in md
    g = "| g | direct | 70.00 ± 14.14 | 30.00 ± 14.14 | 50.00 ± 14.14 | 30.00 ± 14.14 (b) |"
    assert g in md
    assert "\n\n- warning: x_y/pure_cem/a: missing training seeds [1]\n" in md
    text = render(t, "text")
    assert "--" in text and "warning: x_y/pure_cem/a" in text and "±" in text
    html = render(t, "html")
    assert html.startswith("<table>") and "<strong>100.00</strong>" in html


def test_csv_and_json_are_machine_readable():
    t = table()
    rows = list(csv.reader(io.StringIO(render(t, "csv"))))
    assert rows[0] == ["objective", "planner", "a", "a_std", "b", "b_std", "macro", "macro_std",
                       "worst", "worst_std", "worst_column"]  # fmt: skip
    assert rows[1][:4] == ["g", "direct", "70", "14.14213562"] and rows[1][-1] == "b"
    assert rows[3][2:6] == ["100", "--", "--", "--"]
    data = json.loads(render(t, "json"))
    assert data["columns"] == ["a", "b"] and data["rows"][2]["cells"]["b"] is None
    assert data["rows"][0]["worst"]["column"] == "b"
    assert data["rows"][2]["cells"]["a"]["std"] is None
    assert any("missing training seeds" in w for w in data["warnings"])
    with pytest.raises(ResultsError, match="allowed: text, markdown"):
        render(t, "yaml")
