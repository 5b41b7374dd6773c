"""`intact plan` estimates what a matrix costs before it runs, from per-unit costs that
scale with the counts a config gives; a kind without a measured cost says so."""

from __future__ import annotations

from typer.testing import CliRunner

from cli.main import app
from intact import costs


def test_costs_scale_with_what_the_config_counts():
    one = costs.dataset_cost("cube", 100, 100, 32).core_s
    assert costs.dataset_cost("cube", 200, 100, 32).core_s == 2 * one
    assert costs.dataset_cost("cube", 100, 100, 64).core_s > one  # more pixels to render
    assert costs.train_cost("laptop", 2000).core_s == 2 * costs.train_cost("laptop", 1000).core_s
    cem = costs.evaluate_cost("laptop", 30, 10, 9000).core_s
    direct = costs.evaluate_cost("laptop", 30, 10, 1).core_s
    assert cem > 100 * direct
    assert costs.train_cost("paper", 1000).core_s is None  # a GPU preset: not measured here
    assert costs.evaluate_cost("paper", 30, 10, 1).core_s is None
    every = ["geometry", "probes", "actor", "family"]
    full = costs.analyze_cost("laptop", every, 64).core_s
    assert full > costs.analyze_cost("laptop", ["geometry"], 64).core_s > 0
    assert costs.analyze_cost("laptop", every, 128).core_s > full  # the actor families scale
    assert costs.analyze_cost("paper", every, 64).core_s is None


def test_steps_per_epoch_follow_the_windows_and_the_cap():
    assert costs.steps_per_epoch([100_000.0], [1000], 6, 64, None) == int(95_000 // 64)
    assert costs.steps_per_epoch([100_000.0], [1000], 6, 64, None, 0.8) == int(0.8 * 95_000 // 64)
    assert costs.steps_per_epoch([100_000.0], [1000], 6, 64, 300) == 300


def test_plan_prints_the_estimate_per_kind(tmp_path):
    res = CliRunner().invoke(app, ["plan", "matrices/laptop.yaml", "--store", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "est. core-h to run" in res.stdout and "core-hours to run" in res.stdout
    paper = CliRunner().invoke(app, ["plan", "matrices/paper-factorial.yaml"])
    assert paper.exit_code == 0 and "not measured" in paper.stdout
