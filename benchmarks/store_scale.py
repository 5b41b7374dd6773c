"""What compaction buys a store of many evaluations: N synthetic per-job records files
(written through `Store.write_records`, a few episodes each), timed before and after
`intact store compact`:

- results table: the `intact results table STORE --format csv` path in process
  (`results.commands.load_source`, which checks the records, then `print_tables`);
- done_evals cold (no `records/.verified` index: every file hashed) and warm (the index
  trusted by size and mtime), each on a fresh `Store`, as a resuming `intact run` sees it;
- the compaction itself, and the files and bytes under `records/`.

Files are aged past the index's racy window (2 s) before the first `done_evals`, so the
warm figure is the one a later run gets.

    .venv/bin/python -m benchmarks.store_scale --evals 10000
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from intact.contract import RECORDS_DIR
from orchestrator.store import VERIFIED_FILE, Store
from orchestrator.store.compact import compact

TASKS = ("pusht", "cube", "reacher", "tworoom")
CELLS = (("goal_intact", "direct"), ("goal_intact", "random"), ("lewm", "pure_cem"))
PARAMS = {
    "direct": {"execute_blocks": 1, "horizon": 5},
    "random": {"execute_blocks": 1, "horizon": 1, "seed": 0},
    "pure_cem": {"elites": 30, "execute_blocks": 5, "horizon": 5, "iterations": 30,
                 "init_std": 1.0, "min_std": 0.0, "samples": 300, "seed": 0},
}  # fmt: skip
TRAIN_SEEDS, EPOCHS = 5, 5


def design(i: int) -> dict[str, Any]:
    """Evaluation `i`'s condition: every one distinct (no episode twice)."""
    i, task = divmod(i, len(TASKS))
    i, cell = divmod(i, len(CELLS))
    i, seed = divmod(i, TRAIN_SEEDS)
    eval_seed, epoch = divmod(i, EPOCHS)
    objective, planner = CELLS[cell]
    return {
        "task": TASKS[task], "objective": objective, "planner": planner, "train_seed": seed,
        "epoch": epoch + 1, "eval_seed": eval_seed,
    }  # fmt: skip


def episodes(i: int, n: int) -> list[dict[str, Any]]:
    """The rows `intact.evaluation` would emit for evaluation `i` (JSON-string parameters)."""
    d = design(i)
    common = {
        **d,
        "objective_config": json.dumps({"name": d["objective"], "goal_weight": 0.05}),
        "planner_class": d["planner"],
        "planner_params": json.dumps(PARAMS[d["planner"]], sort_keys=True),
        "protocol": "official", "evaluator_version": "official/1", "pair_source": "all",
        "history": 3, "hold": 1, "budget": 50, "checkpoint_sha256": f"{i:064x}",
        "dataset_sha256": "d" * 64, "manifest_sha256": "m" * 64, "code_version": "bench",
        "preset": "laptop", "device": "cpu", "torch_version": "2", "train_code_version": "t",
    }  # fmt: skip
    return [
        {**common, "episode": e, "start_id": e, "goal_id": e + 1,
         "success": (i * 7 + e * 3) % 5 < 2, "steps": 50 - e, "final_distance": 0.5,
         "planning_ms": 2.0, "planner_calls": 10, "candidates": 0, "cost_calls": 0,
         "sampled": 0}
        for e in range(n)
    ]  # fmt: skip


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def table(root: Path) -> str:
    """`intact results table ROOT --format csv`, in process."""
    from results.commands import load_source, print_tables

    got = load_source(root, None, None)  # type: ignore[arg-type]  # no matrix to read
    assert got.results is not None
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        print_tables(got.results, "csv")
    return buf.getvalue()


DIGEST_COLUMNS = ("job_id", "episode", "task", "objective", "planner", "train_seed", "epoch",
                  "eval_seed", "success", "steps", "final_distance")  # fmt: skip


def digest(rows: list[tuple[Any, ...]]) -> tuple[int, str]:
    """(row count, SHA-256 of the rows sorted): the table's content, whatever its layout."""
    h = hashlib.sha256()
    for row in sorted(rows):
        h.update(repr(row).encode())
    return len(rows), h.hexdigest()


def written(evals: int, per_eval: int) -> tuple[int, str]:
    """The digest of the rows `run` writes."""
    rows = [
        (f"evaluate-{i:08d}", *(r[c] for c in DIGEST_COLUMNS[1:]))
        for i in range(evals)
        for r in episodes(i, per_eval)
    ]
    return digest(rows)


def stored(root: Path) -> tuple[int, str]:
    """The digest of the rows the store's record files hold (parts and per-job files, each
    evaluation once: `results.query.store_files`)."""
    import pyarrow.parquet as pq

    from results.query import store_files

    rows: list[tuple[Any, ...]] = []
    for f in store_files(root / RECORDS_DIR):
        t = pq.read_table(f, columns=list(DIGEST_COLUMNS))
        rows += zip(*(t.column(c).to_pylist() for c in DIGEST_COLUMNS), strict=True)
    return digest(rows)


def done_cold_warm(root: Path, n: int) -> tuple[float, float]:
    (root / RECORDS_DIR / VERIFIED_FILE).unlink(missing_ok=True)
    cold, done = timed(lambda: Store(root).done_evals())
    warm, again = timed(lambda: Store(root).done_evals())
    assert len(done) == len(again) == n, (len(done), len(again), n)
    return cold, warm


def records_size(root: Path) -> tuple[int, int]:
    files = [p for p in (root / RECORDS_DIR).rglob("*") if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def age(root: Path) -> None:
    """Moves every mtime 10 s back: out of the index's racy window without waiting."""
    past = time.time() - 10
    for p in (root / RECORDS_DIR).rglob("*"):
        if p.is_file():
            os.utime(p, (past, past))


def run(evals: int, per_eval: int, out: Path) -> dict[str, Any]:
    root = out / f"store-{evals}"
    shutil.rmtree(root, ignore_errors=True)
    store = Store(root)
    t_write, _ = timed(
        lambda: [store.write_records(f"evaluate-{i:08d}", episodes(i, per_eval), {"matrix": "b"})
                 for i in range(evals)]
    )  # fmt: skip
    age(root)
    m: dict[str, Any] = {"evals": evals, "rows": evals * per_eval, "write_s": t_write}
    m["files_before"], m["bytes_before"] = records_size(root)
    m["done_cold_before"], m["done_warm_before"] = done_cold_warm(root, evals)
    m["table_before"], csv_before = timed(lambda: table(root))
    m["compact_s"], got = timed(lambda: compact(Store(root)))
    m["parts"] = len(got.parts)
    age(root)
    m["files_after"], m["bytes_after"] = records_size(root)
    m["done_cold_after"], m["done_warm_after"] = done_cold_warm(root, evals)
    m["table_after"], csv_after = timed(lambda: table(root))
    m["digest_s"], after = timed(lambda: stored(root))
    assert after == written(evals, per_eval), "compaction lost or duplicated rows"
    m["rows_checked"] = after[0]
    assert csv_after == csv_before, "the table changed with compaction"
    m["again_s"], again = timed(lambda: compact(Store(root)))
    assert again.folded == 0 and not again.parts
    return m


def report(m: dict[str, Any]) -> str:
    def ratio(a: float, b: float) -> str:
        return f"{a / b:,.1f}x" if b else "-"

    rows = [
        ("results table (s)", m["table_before"], m["table_after"]),
        ("done_evals cold (s)", m["done_cold_before"], m["done_cold_after"]),
        ("done_evals warm (s)", m["done_warm_before"], m["done_warm_after"]),
        ("files under records/", m["files_before"], m["files_after"]),
        ("MB under records/", m["bytes_before"] / 1e6, m["bytes_after"] / 1e6),
    ]
    lines = [
        f"{m['evals']:,} evaluations, {m['rows']:,} rows: written in {m['write_s']:.1f} s; "
        f"compacted into {m['parts']} parts in {m['compact_s']:.2f} s (a second pass: "
        f"{m['again_s']:.2f} s, nothing to do); after it the {m['rows_checked']:,} rows "
        "hash (sorted) to the rows written, and the table is the same text",
        f"{'':24}{'per-job files':>15}{'compacted':>12}{'ratio':>10}",
    ]
    for name, before, after in rows:
        fmt = "{:>15,.3f}{:>12,.3f}" if isinstance(before, float) else "{:>15,}{:>12,}"
        lines.append(f"{name:24}" + fmt.format(before, after) + f"{ratio(before, after):>10}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--evals", type=int, nargs="+", default=[10_000])
    ap.add_argument("--rows-per-eval", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="Where the stores go (removed).")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="store-scale-"))
    try:
        for n in args.evals:
            print(report(run(n, args.rows_per_eval, out)), flush=True)
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
