"""Loading records from a store, files, DataFrames and Arrow tables; filters; clear errors."""

from __future__ import annotations

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from results import ResultsError, load


def rows(task="a", n=4):
    return [dict(task=task, objective="g", planner="direct", protocol="official", epoch=1,
                 train_seed=s % 2, eval_seed=0, episode=s, success=s % 2 == 0)
            for s in range(n)]  # fmt: skip


def test_every_kind_of_source_gives_the_same_answer(tmp_path):
    table = pa.Table.from_pylist(rows())
    store = tmp_path / "store" / "records"
    store.mkdir(parents=True)
    pq.write_table(table, store / "evaluate-1.parquet")
    (store / ".evaluate-2.abc.tmp").write_text("partial")  # a write in progress is ignored
    single = tmp_path / "one.parquet"
    pq.write_table(table, single)
    csv = tmp_path / "one.csv"
    table.to_pandas().to_csv(csv, index=False)
    hive = tmp_path / "hive"
    for task in ("a", "b"):
        (hive / f"task={task}").mkdir(parents=True)
        part = pa.Table.from_pylist(rows(task)).drop(["task"])
        pq.write_table(part, hive / f"task={task}" / "part-0.parquet")
    sources = [table, table.to_pandas(), rows(), single, str(csv), tmp_path / "store",
               [single, single.with_name("one.parquet")]]  # fmt: skip
    for source in sources:
        q = load(source)
        assert q.count() in (4, 8)
        cell = q.table().cell(("g", "direct"), ("a",))
        assert cell.mean == pytest.approx(50.0 if q.count() == 4 else 50.0), source
    h = load(hive)
    assert h.values("task") == ["a", "b"] and h.count() == 8


def test_filters_coerce_command_line_strings_and_combine():
    q = load(rows(n=6))
    assert q.filter(train_seed="1").count() == 3
    assert q.filter(episode=["0", "1"], success="true").count() == 1
    assert q.filter(train_seed=0).filter(episode=[0, 2]).count() == 2
    assert q.select("episode", "success").column_names == ["episode", "success"]
    assert q.filters == {}
    assert [p[0] for p in q.partitions("train_seed", "absent")] == [{"train_seed": 0},
                                                                     {"train_seed": 1}]  # fmt: skip
    with pytest.raises(ResultsError, match="'epoch' holds BIGINT; 'x' is not one"):
        q.filter(epoch="x")


def test_bad_sources_and_columns_are_named(tmp_path):
    with pytest.raises(ResultsError, match="nothere.parquet: no such file"):
        load(tmp_path / "nothere.parquet")
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet at all")
    with pytest.raises(ResultsError, match="bad.parquet"):
        load(bad)
    odd = tmp_path / "x.json"
    odd.write_text("{}")
    with pytest.raises(ResultsError, match="unknown file type"):
        load(odd)
    (tmp_path / "empty" / "records").mkdir(parents=True)
    with pytest.raises(ResultsError, match="holds no record files"):
        load(tmp_path / "empty")
    with pytest.raises(ResultsError, match="empty"):
        load([])
    q = load(pd.DataFrame(rows()))
    with pytest.raises(ResultsError, match=r"DataFrame: no column 'seed'.*columns: task"):
        q.filter(seed=0)
    with pytest.raises(ResultsError, match="a metric must be numeric"):
        q.table(metric="planner")
