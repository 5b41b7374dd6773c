"""The paper's success table from per-episode records (DESIGN.md, reporting contract).

Per (objective, planner) row and task column: first the mean over evaluation seeds within
each independently trained checkpoint (a checkpoint = one training seed at one epoch), then
the mean and sample standard deviation over training seeds. The macro column is the mean over
tasks, its spread the sample std over training seeds of each seed's task-average. Missing
cells are `--`, never 0; incomplete groups produce warnings, not silent averages; records of
different protocols are never pooled.
"""

from __future__ import annotations

import csv
import io
import statistics
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

Row = tuple[str, str]  # (objective, planner)


@dataclass(frozen=True)
class Cell:
    mean: float
    std: float | None  # None with a single training seed
    seeds: tuple[int, ...]
    values: tuple[float, ...]  # the per-training-seed means, in the order of `seeds`


@dataclass
class SuccessTable:
    protocol: str
    rows: list[Row]
    tasks: list[str]
    cells: dict[tuple[Row, str], Cell]
    macro: dict[Row, Cell]
    warnings: list[str] = field(default_factory=list)


def success_table(
    records: Iterable[Mapping[str, Any]],
    *,
    protocol: str | None = None,
    epoch: int | None = None,
) -> SuccessTable:
    """Aggregate records; `epoch` None keeps each training run's latest evaluated epoch."""
    recs = [r for r in records if protocol is None or r["protocol"] == protocol]
    protocols = {r["protocol"] for r in recs}
    if len(protocols) > 1:
        raise ValueError(
            f"records mix protocols {sorted(protocols)}; official and corrected scores are "
            "never pooled: choose one with protocol="
        )
    if epoch is not None:
        recs = [r for r in recs if r["epoch"] == epoch]
    else:
        last: dict[tuple, int] = {}
        for r in recs:
            k = (r["task"], r["objective"], r["train_seed"])
            last[k] = max(last.get(k, 0), r["epoch"])
        recs = [r for r in recs if r["epoch"] == last[(r["task"], r["objective"], r["train_seed"])]]

    # (row, task) -> train_seed -> eval_seed -> successes
    groups: dict[tuple[Row, str], dict[int, dict[int, list[bool]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for r in recs:
        key = ((r["objective"], r["planner"]), r["task"])
        groups[key][int(r["train_seed"])][int(r["eval_seed"])].append(bool(r["success"]))

    warnings: list[str] = []
    cells: dict[tuple[Row, str], Cell] = {}
    per_seed: dict[tuple[Row, str], dict[int, float]] = {}
    for key, seeds in groups.items():
        (obj, planner), task = key
        label = f"{obj}/{planner}/{task}"
        eval_sets = {s: frozenset(e) for s, e in seeds.items()}
        if len(set(eval_sets.values())) > 1:
            warnings.append(
                f"{label}: training seeds have different evaluation seeds {_fmt(eval_sets)}"
            )
        sizes = {len(v) for e in seeds.values() for v in e.values()}
        if len(sizes) > 1:
            warnings.append(
                f"{label}: evaluation seeds have unequal episode counts {sorted(sizes)}"
            )
        means = {
            s: statistics.fmean(statistics.fmean(v) for v in e.values()) * 100
            for s, e in seeds.items()
        }
        per_seed[key] = means
        order = tuple(sorted(means))
        vals = tuple(means[k] for k in order)
        std = statistics.stdev(vals) if len(vals) > 1 else None
        cells[key] = Cell(statistics.fmean(vals), std, order, vals)

    rows = sorted({k[0] for k in groups})
    tasks = sorted({k[1] for k in groups})
    all_seeds = {s for c in cells.values() for s in c.seeds}
    for key, c in sorted(cells.items()):
        missing = all_seeds - set(c.seeds)
        if missing:
            warnings.append(
                f"{key[0][0]}/{key[0][1]}/{key[1]}: missing training seeds {sorted(missing)}"
            )
    macro: dict[Row, Cell] = {}
    for row in rows:
        if not all((row, t) in cells for t in tasks):
            continue
        common = set.intersection(*(set(per_seed[(row, t)]) for t in tasks))
        if not common:
            continue
        seed_macro = [
            statistics.fmean(per_seed[(row, t)][s] for t in tasks) for s in sorted(common)
        ]
        macro[row] = Cell(
            statistics.fmean(seed_macro),
            statistics.stdev(seed_macro) if len(seed_macro) > 1 else None,
            tuple(sorted(common)),
            tuple(seed_macro),
        )
    return SuccessTable(
        protocols.pop() if protocols else (protocol or ""), rows, tasks, cells, macro, warnings
    )


def _fmt(eval_sets: Mapping[int, frozenset[int]]) -> str:
    return "; ".join(f"seed {s}: {sorted(e)}" for s, e in sorted(eval_sets.items()))


def _cell_text(c: Cell | None, latex: bool = False) -> str:
    if c is None:
        return "--"
    if c.std is None:
        return f"{c.mean:.2f}"
    pm = r"$\pm$" if latex else "±"
    return f"{c.mean:.2f} {pm} {c.std:.2f}"


def _grid(t: SuccessTable, latex: bool = False) -> tuple[list[str], list[list[str]]]:
    header = ["objective", "planner", *t.tasks, "macro"]
    body = [
        [
            obj,
            planner,
            *(_cell_text(t.cells.get(((obj, planner), task)), latex) for task in t.tasks),
            _cell_text(t.macro.get((obj, planner)), latex),
        ]
        for obj, planner in t.rows
    ]
    return header, body


def render(t: SuccessTable, fmt: str = "text") -> str:
    """text | markdown | csv | latex (booktabs)."""
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        header, body = _grid(t)
        w.writerow(header)
        w.writerows(body)
        return buf.getvalue()
    if fmt == "latex":
        header, body = _grid(t, latex=True)
        esc = lambda s: s.replace("_", r"\_")  # noqa: E731
        lines = [
            r"\begin{tabular}{ll" + "r" * (len(header) - 2) + "}",
            r"\toprule",
            " & ".join(esc(h) for h in header) + r" \\",
            r"\midrule",
            *(" & ".join(esc(c) for c in row) + r" \\" for row in body),
            r"\bottomrule",
            r"\end{tabular}",
        ]
        return "\n".join(lines) + "\n"
    header, body = _grid(t)
    if fmt == "markdown":
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
    elif fmt == "text":
        widths = [max(len(x) for x in col) for col in zip(header, *body, strict=True)]
        fmt_row = lambda r: "  ".join(x.ljust(w) for x, w in zip(r, widths, strict=True))  # noqa: E731
        lines = [fmt_row(header), fmt_row(["-" * w for w in widths]), *map(fmt_row, body)]
    else:
        raise ValueError(f"unknown format {fmt!r}; allowed: csv, latex, markdown, text")
    out = "\n".join(lines) + "\n"
    if t.warnings:
        out += "".join(f"warning: {w}\n" for w in t.warnings)
    return out
