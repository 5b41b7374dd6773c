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
