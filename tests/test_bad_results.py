"""A corpus of bad results sources and options: each `intact results ...` call exits 2 with
one stderr line per problem naming the source, option or column, no traceback, nothing on
stdout."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()


def rows(n_seeds: int = 2, episodes: int = 4, **change: object) -> list[dict]:
    out = [
        dict(task="a", objective="g", planner=p, protocol="official", epoch=1, train_seed=s,
             eval_seed=0, episode=e, start_id=e, goal_id=e + 25, success=(e + s) % 2 == 0,
             final_distance=float(e), planning_ms=1.0)
        for p in ("direct", "random") for s in range(n_seeds) for e in range(episodes)
    ]  # fmt: skip
    for r in out[: change.pop("first", 1)]:
        r.update(change)
    return out


def parquet(path: Path, records: list[dict], schema: pa.Schema | None = None) -> Path:
    pq.write_table(pa.Table.from_pylist(records, schema=schema), path)
    return path


def good(tmp: Path) -> Path:
    return parquet(tmp / "good.parquet", rows())


def zero_rows(tmp: Path) -> Path:
    schema = pa.Table.from_pylist(rows()).schema
    return parquet(tmp / "empty.parquet", [], schema)


def success_as(value: object, first: int = 1) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        recs = rows()
        for r in recs[:first]:
            r["success"] = value
        return parquet(tmp / "s.parquet", recs)

    return make


def blank_and_bad(tmp: Path) -> Path:
    recs = rows()
    recs[0]["success"], recs[1]["success"] = None, 3.0
    for r in recs[2:]:
        r["success"] = float(r["success"])
    return parquet(tmp / "s.parquet", recs)


def duplicated(tmp: Path) -> Path:
    recs = rows()
    return parquet(tmp / "d.parquet", recs + recs[:3])


def garbage(tmp: Path) -> Path:
    path = tmp / "garbage.parquet"
    path.write_bytes(b"PAR1" + bytes(range(256)) * 8)
    return path


def truncated(tmp: Path) -> Path:
    data = good(tmp).read_bytes()
    path = tmp / "cut.parquet"
    path.write_bytes(data[: len(data) // 2])
    return path


def zero_bytes(tmp: Path) -> Path:
    path = tmp / "nothing.parquet"
    path.write_bytes(b"")
    return path


def csv_text(text: str) -> Callable[[Path], Path]:
    def make(tmp: Path) -> Path:
        path = tmp / "r.csv"
        path.write_text(text)
        return path

    return make


CSV_HEAD = "task,objective,planner,protocol,epoch,train_seed,eval_seed,episode,success\n"


def wrong_suffix(tmp: Path) -> Path:
    path = tmp / "records.txt"
    path.write_text("x")
    return path


def empty_dir(tmp: Path) -> Path:
    (tmp / "nothing").mkdir()
    return tmp / "nothing"


def empty_store(tmp: Path) -> Path:
    (tmp / "store" / "records").mkdir(parents=True)
    return tmp / "store"


def one_bad_among_good(tmp: Path) -> Path:
    d = tmp / "dir"
    d.mkdir()
    parquet(d / "a.parquet", rows())
    (d / "b.parquet").write_bytes(b"not parquet at all")
    return d


# (id, source maker, extra arguments after `results`, the command, one fragment per line)
CASES: list[tuple[str, Callable[[Path], Path], str, list[str], list[str]]] = [
    ("zero-rows", zero_rows, "table", [], ["no records (0 rows)"]),
    ("success-2.5", success_as(2.5), "table", [], ["1 of 16 rows have a success that is not"]),
    (
        "success-minus-1",
        success_as(-1.0, 3),
        "table",
        [],
        ["3 of 16 rows have a success that is not 0/1 or true/false (e.g. -1.0)"],
    ),
    ("success-blank", success_as(None, 2), "table", [], ["2 of 16 rows have no success value"]),
    ("blank-and-bad", blank_and_bad, "table", [], ["no success value", "not 0/1"]),
    ("duplicated", duplicated, "table", [], ["3 episodes are recorded more than once"]),
    (
        "duplicated-compare",
        duplicated,
        "compare",
        ["--a", "planner=direct", "--b", "planner=random"],
        ["more than once"],
    ),
    ("garbage", garbage, "table", [], ["cannot read the records"]),
    ("truncated", truncated, "table", [], ["cannot read the records"]),
    ("zero-bytes", zero_bytes, "table", [], ["cannot read the records"]),
    ("csv-yes", csv_text(CSV_HEAD + "a,g,d,official,1,0,0,0,maybe\n"), "table", [], ["'maybe'"]),
    ("csv-header-only", csv_text(CSV_HEAD), "table", [], ["no records (0 rows)"]),
    (
        "csv-no-success",
        csv_text("task,planner\na,d\n"),
        "table",
        [],
        ["no column 'train_seed', 'eval_seed', 'success'"],
    ),
    ("wrong-suffix", wrong_suffix, "table", [], ["unknown file type"]),
    ("missing", lambda t: t / "missing.parquet", "table", [], ["no such file"]),
    ("empty-dir", empty_dir, "table", [], ["no Parquet files"]),
    ("empty-store", empty_store, "table", [], ["holds no record files yet"]),
    ("one-bad-file", one_bad_among_good, "table", [], ["cannot read the records"]),
    ("filter-column", good, "table", ["-f", "colour=red"], ["no column 'colour'"]),
    ("filter-type", good, "table", ["-f", "epoch=last"], ["'last' is not one"]),
    ("filter-form", good, "table", ["-f", "epoch"], ["expected KEY=VALUE"]),
    ("rows-column", good, "table", ["--rows", "colour"], ["no column 'colour'"]),
    ("format", good, "table", ["--format", "yaml"], ["--format: unknown 'yaml'"]),
    ("compare-form", good, "compare", ["--a", "planner", "--b", "planner=random"], ["--a"]),
    (
        "compare-no-rows",
        good,
        "compare",
        ["--a", "planner=nope", "--b", "planner=random"],
        ["nope"],
    ),  # fmt: skip
    (
        "compare-boot",
        good,
        "compare",
        ["--a", "planner=direct", "--b", "planner=random", "--boot", "-1"],
        ["--boot: must be >= 0"],
    ),
    ("plot-kind", good, "plot", ["pie", "--out", "x"], ["KIND: unknown 'pie'"]),
    ("correlate-metric", good, "correlate", ["--metric", "colour"], ["no column 'colour'"]),
    ("store-without-matrix", good, "table", ["--store", "somewhere"], ["only with a matrix"]),
]


@pytest.mark.parametrize(
    ("make", "command", "extra", "expected"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_a_bad_source_or_option_exits_2_in_one_line_per_problem(
    tmp_path, make, command, extra, expected
):
    source = make(tmp_path)
    args = ["results", command, str(source), *extra]
    if command == "plot":
        args = ["results", "plot", str(source), *extra[:1], *extra[1:]]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, (args, res.output, res.exception)
    assert res.stdout == "", res.stdout
    assert "Traceback" not in res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == len(expected), lines
    for fragment in expected:
        assert any(fragment in ln for ln in lines), (fragment, lines)


def test_the_corpus_holds_at_least_20_sources():
    assert len(CASES) >= 20


def test_identical_runs_print_a_zero_std(tmp_path):
    recs = rows()
    for r in recs:  # both training seeds score 1/3 on every evaluation seed
        r["success"] = r["episode"] % 3 == 0
    recs += [dict(r, eval_seed=1) for r in recs] + [dict(r, eval_seed=42) for r in recs]
    path = parquet(tmp_path / "same.parquet", recs)
    res = runner.invoke(app, ["results", "table", str(path), "--format", "json"])
    assert res.exit_code == 0, res.output
    assert "e-16" not in res.stdout and "e-17" not in res.stdout
