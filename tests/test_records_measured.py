"""Records say what they measured (issue 27, item 4): every episode record names the model
architecture it was measured with, the results room treats it as a measurement condition
(never pooled within a cell unless asked, allowed between cells the table's axes
determine, with a note on the macro), and the report's planning time says per episode
and per call."""

from __future__ import annotations

from dataclasses import replace

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.main import app
from results import ResultsError, load
from results.report import write_report

runner = CliRunner()
P16 = "p16/i32/e48x3h4/z64m256/f2h4d16m256/a256x3/b5x2/h3"
P8 = "p8/i32/e48x3h4/z64m256/f2h4d16m256/a256x3/b5x2/h3"


def rec(task, arch, seed, es, success, planner="direct", ep=0, **more):
    return dict(task=task, objective="g", planner=planner, train_seed=seed, eval_seed=es,
                episode=ep, start_id=ep, goal_id=ep + 50, success=success, epoch=1,
                protocol="official", architecture=arch, **more)  # fmt: skip


def episodes(task, arch, rate, seeds=(0, 1), planner="direct", n=10):
    return [
        rec(task, arch, s, es, i < int(rate * n) - s, planner=planner, ep=i,
            final_distance=float(i + s), planning_ms=4.0 + i, planner_calls=8)
        for s in seeds for es in (0, 1) for i in range(n)
    ]  # fmt: skip


def _file(tmp_path, rows):
    path = tmp_path / "episodes.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return str(path)


# -- the column --------------------------------------------------------------------------------
def test_the_architecture_text_names_every_part_of_the_network():
    from intact.evaluation import architecture
    from intact.presets import LAPTOP, PAPER

    assert architecture(LAPTOP.model) == P16
    assert architecture(replace(LAPTOP.model, patch=8)) == P8
    assert architecture(PAPER.model) == "p14/i224/e192x12h3/z192m2048/f6h16d64m2048/a1024x3/b5x2/h3"
    assert architecture(replace(LAPTOP.model, actor_width=128)) != P16
    # what the objective decides is its own column (objective_config), and dropout changes
    # training, not the network that plans: objectives of one preset share an architecture
    for same in ({"has_actor": False}, {"actor_sharing": "separate"}, {"pred_dropout": 0.3}):
        assert architecture(replace(LAPTOP.model, **same)) == P16


def test_the_schema_and_the_axis_table_declare_it_as_a_measurement_condition():
    from intact.axes import COLUMNS
    from orchestrator.store.records import records_schema
    from results.columns import DESIGN, PROTOCOL

    names = records_schema().names
    assert names.index("architecture") == names.index("preset") + 1
    assert records_schema().field("architecture").type == pa.string()
    order = [c.name for c in COLUMNS]
    assert order.index("architecture") == order.index("preset") + 1
    assert "architecture" in PROTOCOL and "architecture" in DESIGN


# -- two architectures in one cell -------------------------------------------------------------
def test_two_architectures_in_a_cell_are_refused_apart_or_pooled_on_request():
    q = load(episodes("a", P16, 0.8) + episodes("a", P8, 0.4))
    with pytest.raises(ResultsError, match=r"mix architecture values .*--pool\)"):
        q.table()
    apart = q.table(rows=("architecture",), columns=("task",))
    assert apart.cell((P16,), ("a",)).mean == pytest.approx(75.0)
    assert apart.cell((P8,), ("a",)).mean == pytest.approx(35.0)
    pooled = q.table(pool_protocols=True).cell(("g", "direct"), ("a",))
    assert pooled.mean == pytest.approx(55.0)
    both = load(
        episodes("a", P16, 0.8) + episodes("a", P8, 0.4)
        + episodes("a", P16, 0.5, planner="cem") + episodes("a", P8, 0.5, planner="cem")
    )  # fmt: skip
    with pytest.raises(ResultsError, match="mix architecture values"):
        both.compare({"planner": "direct"}, {"planner": "cem"}, boot=10)
    pooled_pairs = both.compare({"planner": "direct"}, {"planner": "cem"}, boot=10,
                                pool_protocols=True)  # fmt: skip
    assert pooled_pairs.pairs == 80
    with pytest.raises(ResultsError, match="mix architecture values"):
        both.correlate("final_distance", center=("task",))


def test_the_table_command_keeps_two_architectures_apart_side_by_side_or_pools_them(tmp_path):
    path = _file(tmp_path, episodes("a", P16, 0.8) + episodes("a", P8, 0.4))
    res = runner.invoke(app, ["results", "table", path])
    assert res.exit_code == 0, res.output
    assert f"architecture {P16}" in res.output and f"architecture {P8}" in res.output
    side = runner.invoke(app, ["results", "table", path, "--rows", "architecture"])
    assert side.exit_code == 0, side.output
    assert "architecture" not in side.output.splitlines()[0]  # one table, no title line
    assert P16 in side.output and P8 in side.output and "75.00" in side.output
    for flag in ("--pool", "--pool-protocols"):
        pooled = runner.invoke(app, ["results", "table", path, flag, "--format", "csv"])
        assert pooled.exit_code == 0, pooled.output
        assert pooled.stdout.splitlines()[1].startswith("g,direct,55")
    helped = runner.invoke(app, ["results", "table", "--help"])
    assert "--pool" in helped.output and "architecture" in helped.output


# -- architecture that follows the task ---------------------------------------------------------
def _four_task_like():
    """PushT on 8 px patches, the other task on 16 px (the four-task laptop matrix)."""
    return load(episodes("tworoom", P16, 0.9) + episodes("pusht", P8, 0.3))


def test_a_macro_over_tasks_of_different_architectures_is_noted_not_refused():
    t = _four_task_like().table()
    row = ("g", "direct")
    assert t.cell(row, ("pusht",)).mean == pytest.approx(25.0)
    assert t.cell(row, ("tworoom",)).mean == pytest.approx(85.0)
    assert t.macro[row].mean == pytest.approx(55.0)
    assert t.notes == [
        f"macro and worst span columns of different architecture: {P8} (pusht); {P16} (tworoom)"
    ]
    # the architecture follows the rows here: no macro spans two
    assert _four_task_like().table(rows=("task",), columns=("planner",)).notes == []
    # a task of both architectures is still refused
    both = load(episodes("tworoom", P16, 0.9) + episodes("pusht", P8, 0.3)
                + episodes("pusht", P16, 0.5))  # fmt: skip
    with pytest.raises(ResultsError, match="mix architecture values"):
        both.table()


def test_the_table_command_shows_one_table_with_the_note(tmp_path):
    path = _file(tmp_path, episodes("tworoom", P16, 0.9) + episodes("pusht", P8, 0.3))
    res = runner.invoke(app, ["results", "table", path])
    assert res.exit_code == 0, res.output
    assert f"architecture {P8}" not in res.output  # not split into a table per architecture
    assert "note: macro and worst span columns of different architecture" in res.output
    csv = runner.invoke(app, ["results", "table", path, "--format", "csv"])
    assert csv.exit_code == 0 and "note: macro and worst span" in csv.stderr
    assert "note" not in csv.stdout


def test_compare_and_correlate_allow_an_architecture_the_task_determines():
    q = load(
        episodes("tworoom", P16, 0.9) + episodes("tworoom", P16, 0.5, planner="cem")
        + episodes("pusht", P8, 0.3) + episodes("pusht", P8, 0.6, planner="cem")
    )  # fmt: skip
    p = q.compare({"planner": "direct"}, {"planner": "cem"}, boot=100)
    assert p.pairs == 80
    assert any("different architecture" in w for w in p.warnings)
    c = q.correlate("final_distance", center=("task", "planner"), boot=50)
    assert c.n > 0


# -- the report's planning time -------------------------------------------------------------------
def test_the_report_labels_planning_time_per_episode_with_the_time_per_call(tmp_path):
    q = load(episodes("tworoom", P16, 0.9) + episodes("pusht", P8, 0.3))
    files = write_report(q, tmp_path / "report")
    text = files.markdown.read_text()
    assert "Planning time per replan" not in text
    assert "### Planning time per episode (ms), and per planner call" in text
    # planning_ms 4 + i over i < 10 is 8.5 a episode, in 8 calls: 1.06 ms each
    assert "8.50 ± 0.00 (1.06 ± 0.00 per call)" in text
    assert "note: macro and worst span columns of different architecture" in text
    # one section: the architecture follows the task
    assert text.count("## architecture") == 0
    assert "### Architectures" in text


# -- the evaluator --------------------------------------------------------------------------------
def test_every_record_of_an_evaluation_carries_its_architecture(tmp_path):
    from intact.evaluation import architecture
    from intact.jobs import dataset_job, evaluate_job, train_job
    from intact.train import load_checkpoint

    dataset_job(tmp_path / "data", preset="smoke", seed=0)
    res = train_job(out_dir=tmp_path / "ckpt", dataset_dir=tmp_path / "data", preset="smoke",
                    seed=0)  # fmt: skip
    ckpt = res.checkpoints[-1].path
    recs = evaluate_job(checkpoint=ckpt, dataset_dir=tmp_path / "data", planner="direct",
                        episodes=2)  # fmt: skip
    model, _ = load_checkpoint(ckpt, "cpu")
    assert recs and {r["architecture"] for r in recs} == {architecture(model.cfg)}
    assert architecture(model.cfg).startswith("p16/i32/e32x1h2/")


# -- the training split ------------------------------------------------------------------------
def test_two_training_splits_in_a_cell_are_refused_and_kept_apart_on_request():
    from orchestrator.store.records import records_schema
    from results.columns import PROTOCOL

    assert records_schema().field("train_split").type == pa.string()
    assert "train_split" in PROTOCOL
    rows = [dict(r, train_split="all") for r in episodes("a", P16, 0.8)]
    rows += [dict(r, train_split="train") for r in episodes("a", P16, 0.4)]
    q = load(rows)
    with pytest.raises(ResultsError, match=r"mix train_split values \['all', 'train'\]"):
        q.table()
    apart = q.table(rows=("train_split",), columns=("task",))
    assert apart.cell(("all",), ("a",)).mean == pytest.approx(75.0)
    assert apart.cell(("train",), ("a",)).mean == pytest.approx(35.0)
