"""`benchmarks.preset_probe` at its smallest size: it trains on the train split and scores the
validation pairs unless asked otherwise, and says which pairs every line scored."""

from __future__ import annotations

from benchmarks.preset_probe import main
from intact.jobs import dataset_job
from intact.train import load_checkpoint


def test_the_probe_selects_on_validation_pairs_and_says_so(tmp_path, capsys):
    dataset_job(tmp_path / "data", task="tworoom", preset="smoke", seed=0, episodes=40)
    main(["--dataset", str(tmp_path / "data"), "--out", str(tmp_path / "p"), "--preset",
          "smoke", "--episodes", "2", "--from-epoch", "2"])  # fmt: skip
    out = capsys.readouterr().out
    assert "scored on validation pairs (train split)" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("epoch ")]
    assert len(lines) == 1 and "on validation pairs" in lines[0], out
    _, meta = load_checkpoint(tmp_path / "p" / "epoch_2.pt", "cpu")
    assert meta["train"]["split"] == "train"
    main(["--dataset", str(tmp_path / "data"), "--out", str(tmp_path / "q"), "--preset",
          "smoke", "--episodes", "2", "--epochs", "1,2", "--pairs", "all",
          "--options", "goal_weight=0.2"])  # fmt: skip
    out = capsys.readouterr().out
    assert "ALL pairs, the ones a matrix reports: not for a choice" in out
    lines = [ln for ln in out.splitlines() if ln.startswith("epoch ")]
    assert [ln.split(":")[0] for ln in lines] == ["epoch 1", "epoch 2"], out
    _, meta = load_checkpoint(tmp_path / "q" / "epoch_2.pt", "cpu")
    assert meta["train"]["split"] == "all" and meta["objective"]["goal_weight"] == 0.2
