from typer.testing import CliRunner

from intact.cli import app

runner = CliRunner()


def test_bad_preset_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["tworoom", "--out", str(out), "--preset", "huge"])
    assert res.exit_code == 2
    assert "allowed" in res.output and "laptop" in res.output
    assert not out.exists()


def test_bad_seeds_exit_2(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["tworoom", "--out", str(out), "--train-seeds", "0,x"])
    assert res.exit_code == 2 and "--train-seeds" in res.output
    res = runner.invoke(app, ["tworoom", "--out", str(out), "--episodes", "0"])
    assert res.exit_code == 2 and "--episodes" in res.output
    assert not out.exists()


def test_plan_counts_the_laptop_matrix():
    res = runner.invoke(app, ["plan", "matrices/laptop.yaml"])
    assert res.exit_code == 0, res.output
    assert "evaluate" in res.output and "30" in res.output


def test_plan_rejects_a_malformed_matrix_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\n"
        "train: {axes: {seed: [0], objective: [nope]}}\n"
        "eval: {eval_seed: [0], planners: {direct: {}}}\n"
    )
    res = runner.invoke(app, ["plan", str(bad)])
    assert res.exit_code == 2
    assert "bad.yaml:2: train.axes.objective[0]: unknown name 'nope'" in res.output


def test_data_command_generates_a_task_dataset_with_progress(tmp_path):
    from typer.testing import CliRunner

    from intact.cli import app

    runner = CliRunner()
    out = tmp_path / "pt"
    res = runner.invoke(
        app, ["data", "pusht", "--out", str(out), "--preset", "smoke", "--workers", "1"]
    )
    assert res.exit_code == 0, res.output
    assert (out / "pusht.h5").exists() and (out / "manifest.json").exists()
    assert "expert success" in res.output
    bad = runner.invoke(app, ["data", "nope", "--out", str(out)])
    assert bad.exit_code == 2 and "allowed" in bad.output
