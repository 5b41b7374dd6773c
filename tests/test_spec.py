"""The matrix schema: a valid matrix loads; every malformed one names file, line, key,
problem and the allowed values."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError, keep

ROOT = Path(__file__).resolve().parent.parent

GOOD = """\
name: t
tasks: [tworoom]
train:
  preset: laptop
  axes:
    seed: [0, 42]
    objective: [lewm, goal_intact]
eval:
  eval_seed: [0, 1]
  episodes: 5
  planners:
    direct: {}
    pure_cem: {samples: 30, iterations: 3, elites: 5}
  except:
    - {objective: lewm, planner: direct}
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "m.yaml"
    p.write_text(text)
    return p


def _error(tmp_path: Path, text: str) -> MatrixError:
    with pytest.raises(MatrixError) as info:
        load_matrix(_write(tmp_path, text))
    return info.value


def test_the_shipped_laptop_matrix_loads():
    m = load_matrix(ROOT / "matrices" / "laptop.yaml").spec
    assert m.train.axes.objective == ["lewm", "goal_intact"]
    assert set(m.eval.planners) == {"direct", "pure_cem", "random"}
    assert m.executor.name == "ray" and m.executor.options.get("address") is None
    assert m.store_path == "runs/laptop"


def test_a_good_matrix_and_its_rules(tmp_path):
    spec = load_matrix(_write(tmp_path, GOOD)).spec
    assert spec.eval.epochs == "last" and spec.eval.protocol == ["official"]
    assert not keep(spec, {"objective": "lewm", "planner": "direct"})
    assert keep(spec, {"objective": "lewm", "planner": "pure_cem"})
    assert keep(spec, {"objective": "goal_intact", "planner": "direct"})


def test_unknown_key_names_line_and_allowed_keys(tmp_path):
    err = _error(tmp_path, GOOD.replace("  episodes: 5", "  episodes: 5\n  episods: 7"))
    assert (err.line, err.key, err.problem) == (11, "eval.episods", "unknown key")
    assert "planners" in err.allowed and "except" in err.allowed
    assert str(err).startswith(f"{tmp_path / 'm.yaml'}:11: eval.episods: unknown key")


def test_wrong_type(tmp_path):
    err = _error(tmp_path, GOOD.replace("episodes: 5", "episodes: five"))
    assert (err.line, err.key) == (10, "eval.episodes") and "integer" in err.problem


def test_unknown_objective_and_planner(tmp_path):
    err = _error(tmp_path, GOOD.replace("[lewm, goal_intact]", "[lewm, goal_intakt]"))
    assert err.key == "train.axes.objective[1]" and err.line == 7 and "goal_intact" in err.allowed
    err = _error(tmp_path, GOOD.replace("    direct: {}", "    directt: {}"))
    assert err.key == "eval.planners.directt" and err.line == 12 and "pure_cem" in err.allowed


def test_bad_planner_parameter(tmp_path):
    err = _error(tmp_path, GOOD.replace("elites: 5", "elites: 500"))
    assert err.key == "eval.planners.pure_cem" and "elites" in err.problem


def test_empty_axis(tmp_path):
    err = _error(tmp_path, GOOD.replace("seed: [0, 42]", "seed: []"))
    assert err.key == "train.axes.seed" and err.line == 6


def test_rule_naming_a_missing_axis_or_value(tmp_path):
    err = _error(tmp_path, GOOD.replace("{objective: lewm, planner: direct}", "{objectiv: lewm}"))
    assert err.key == "eval.except[0].objectiv" and err.line == 15 and "objective" in err.allowed
    err = _error(tmp_path, GOOD.replace("{objective: lewm, planner: direct}", "{planner: cem}"))
    assert "not on the planner axis" in err.problem


def test_duplicate_key_and_duplicate_value(tmp_path):
    err = _error(tmp_path, GOOD.replace("name: t\n", "name: t\nname: u\n"))
    assert (err.line, err.key, err.problem) == (2, "name", "duplicate key")
    err = _error(tmp_path, GOOD.replace("eval_seed: [0, 1]", "eval_seed: [0, 0]"))
    assert err.key == "eval.eval_seed[1]" and "duplicate" in err.problem


def test_missing_section_and_bad_yaml(tmp_path):
    err = _error(tmp_path, "name: t\n")
    assert err.key == "train" and "missing" in err.problem
    err = _error(tmp_path, "name: [t\n")
    assert err.key == "<yaml>"
    err = _error(tmp_path, "- a\n- b\n")
    assert err.key == "<top>"


def test_nothing_is_evaluated(tmp_path):
    err = _error(tmp_path, GOOD.replace("name: t", "name: !!python/object/apply:os.system [echo]"))
    assert err.key == "<yaml>"


def test_unknown_train_override(tmp_path):
    err = _error(
        tmp_path, GOOD.replace("  preset: laptop\n", "  preset: laptop\n  overrides: {epoch: 3}\n")
    )
    assert err.key == "train.overrides" and "epochs" in err.problem


def test_evaluation_seeds_and_episodes_must_exist_in_the_datasets(tmp_path):
    err = _error(tmp_path, GOOD.replace("eval_seed: [0, 1]", "eval_seed: [0, 7]"))
    assert err.key == "eval.eval_seed[1]" and err.allowed == "0, 1, 42"
    err = _error(tmp_path, GOOD.replace("episodes: 5", "episodes: 101"))
    assert err.key == "eval.episodes" and "100 pairs" in err.problem and err.allowed == "1 to 100"


def test_an_epoch_that_is_never_trained_is_an_error(tmp_path):
    text = GOOD.replace("eval:\n", "eval:\n  epochs: [1, 9]\n")
    err = _error(tmp_path, text)
    assert err.key == "eval.epochs[1]" and "never trained" in err.problem


def test_planning_history_must_fit_the_presets_model(tmp_path):
    err = _error(tmp_path, GOOD.replace("episodes: 5", "episodes: 5\n  history: 4"))
    assert err.key == "eval.history" and err.allowed == "1 to 3"
    err = _error(tmp_path, GOOD.replace("episodes: 5", "episodes: 5\n  history: 0"))
    assert err.key == "eval.history"
