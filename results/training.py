"""Tables of what training cells logged, beside the success tables: the actor-sharing
mechanism diagnostics (paper table `actor_sharing_diagnostics`) and the final losses.

A cell's `metrics.jsonl` carries, at every epoch end, `diag/<name>` (`diag/<task>/<name>`
for a multitask cell; see `intact.diagnostics`). Rows are objectives (x task for a
multitask cell); each value is the mean and sample std over training seeds of one epoch's
measurement, the last epoch by default.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from intact.contract import DIAG_COLUMNS, DIAG_PREFIX
from results.render import MISSING, csv_text, latex, markdown, text_table


@dataclass(frozen=True)
class CellMetrics:
    """One training cell of a matrix: its axes and where its metrics are."""

    objective: str
    seed: int
    metrics: Path


def epoch_rows(path: Path) -> dict[int, dict[str, Any]]:
    """The last row logged in each epoch (the epoch-end row holds the diagnostics)."""
    out: dict[int, dict[str, Any]] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return out
    for line in lines:
        try:
            row = json.loads(line)
            out[int(row["epoch"])] = row
        except (ValueError, KeyError, TypeError):
            continue  # a torn last line of a running cell
    return out


def diagnostics_rows(
    cells: list[CellMetrics], epoch: int | None = None
) -> tuple[list[str], list[list[str]], list[str]]:
    """(header, body, warnings) of the diagnostics table."""
    values: dict[tuple[str, str], dict[str, list[float]]] = {}
    seeds: dict[tuple[str, str], list[int]] = {}
    warnings: list[str] = []
    for c in cells:
        rows = epoch_rows(c.metrics)
        if not rows:
            warnings.append(f"{c.objective} seed {c.seed}: no metrics yet")
            continue
        e = epoch if epoch is not None else max(rows)
        row = rows.get(e)
        if row is None:
            warnings.append(f"{c.objective} seed {c.seed}: epoch {e} not logged")
            continue
        for key, v in row.items():
            if not key.startswith(DIAG_PREFIX):
                continue
            parts = key.split("/")
            task, name = (parts[1], parts[2]) if len(parts) == 3 else ("", parts[1])
            group = (c.objective, task)
            values.setdefault(group, {}).setdefault(name, []).append(float(v))
            if c.seed not in seeds.setdefault(group, []):
                seeds[group].append(c.seed)
        if not any(k.startswith(DIAG_PREFIX) for k in row):
            values.setdefault((c.objective, ""), {})
    multitask = any(task for _, task in values)
    header = ["objective", *(["task"] if multitask else []), *DIAG_COLUMNS, "seeds"]
    body = []
    for (obj, task), by_name in values.items():
        cells_text = []
        for name in DIAG_COLUMNS:
            xs = by_name.get(name, [])
            if not xs:
                cells_text.append(MISSING)
            elif len(xs) == 1:
                cells_text.append(f"{xs[0]:.3f}")
            else:
                cells_text.append(f"{statistics.fmean(xs):.3f} ± {statistics.stdev(xs):.3f}")
        n = str(len(seeds.get((obj, task), [])))
        body.append([obj, *([task] if multitask else []), *cells_text, n])
    return header, body, warnings


def render_diagnostics(
    cells: list[CellMetrics], fmt: str = "text", epoch: int | None = None
) -> tuple[str, list[str]]:
    header, body, warnings = diagnostics_rows(cells, epoch)
    n_left = 2 if "task" in header else 1
    title = "sharing diagnostics (mean ± std over training seeds, last epoch)"
    if epoch is not None:
        title = title.replace("last epoch", f"epoch {epoch}")
    if fmt == "markdown":
        return markdown(header, body), warnings
    if fmt == "csv":
        return csv_text(header, body), warnings
    if fmt == "latex":
        return latex(header, [[c.replace("±", r"$\pm$") for c in r] for r in body], n_left), (
            warnings
        )
    if fmt == "json":
        rows = [dict(zip(header, r, strict=True)) for r in body]
        return json.dumps({"rows": rows, "warnings": warnings}, indent=2) + "\n", warnings
    return text_table(title, header, body, n_left), warnings
