"""The diagnostics table from training cells' metrics files: last epoch by default, mean ±
sample std over seeds, tasks as rows for multitask cells, `--` and warnings when missing."""

from __future__ import annotations

import json

from results.training import CellMetrics, diagnostics_rows, render_diagnostics


def _write(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"torn')


def test_diagnostics_rows(tmp_path):
    a, b, c = tmp_path / "a.jsonl", tmp_path / "b.jsonl", tmp_path / "c.jsonl"
    last = {"step": 2, "epoch": 2, "diag/grad_cosine": 0.5, "diag/shared_fraction": 1.0}
    _write(a, [{"step": 1, "epoch": 1, "diag/grad_cosine": 0.1}, last])
    _write(b, [{"step": 2, "epoch": 2, "diag/grad_cosine": 0.7, "diag/shared_fraction": 1.0}])
    _write(c, [{"step": 2, "epoch": 2, "forward": 0.3}])
    cells = [
        CellMetrics("shared", 0, a),
        CellMetrics("shared", 42, b),
        CellMetrics("lewm", 0, c),
        CellMetrics("late", 0, tmp_path / "missing.jsonl"),
    ]
    header, body, warnings = diagnostics_rows(cells)
    assert header[:3] == ["objective", "shared_fraction", "grad_cosine"]
    rows = {r[0]: r for r in body}
    assert rows["shared"][1] == "1.000 ± 0.000" and rows["shared"][2] == "0.600 ± 0.141"
    assert rows["shared"][-1] == "2" and rows["shared"][3] == "--"
    assert rows["lewm"][1:-1] == ["--"] * 6
    assert warnings == ["late seed 0: no metrics yet"]
    _, body1, _ = diagnostics_rows(cells[:1], epoch=1)
    assert body1[0][2] == "0.100"


def test_multitask_cells_get_a_row_per_task(tmp_path):
    m = tmp_path / "m.jsonl"
    _write(
        m, [{"step": 3, "epoch": 1, "diag/cube/grad_cosine": 0.2, "diag/pusht/grad_cosine": 0.4}]
    )
    header, body, _ = diagnostics_rows([CellMetrics("goal_intact", 0, m)])
    assert header[:2] == ["objective", "task"]
    assert [(r[0], r[1], r[3]) for r in body] == [
        ("goal_intact", "cube", "0.200"),
        ("goal_intact", "pusht", "0.400"),
    ]
    text, _ = render_diagnostics([CellMetrics("goal_intact", 0, m)], "latex")
    assert text.startswith(r"\begin{tabular}{ll") and r"\bottomrule" in text
