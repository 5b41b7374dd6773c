"""Named planner settings in matrices (the paper's 576-job planner matrix and its laptop
version) and the evaluator's budget records and assertion."""

from __future__ import annotations

from pathlib import Path

import pytest

from intact.planners import InferenceIdentityError, make_planner
from orchestrator.matrix.graph import expand
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "matrices" / "planner-matrix.yaml"
LAPTOP = ROOT / "matrices" / "planner-matrix-laptop.yaml"


def test_the_paper_planner_matrix_has_576_evaluations():
    spec = load_matrix(PAPER).spec
    assert len(spec.eval.planners) == 16
    g = expand(spec, code="c0")
    assert g.counts() == {"dataset": 4, "train": 12, "evaluate": 576}
    assert len({e.job("00" * 32, "c0").id for e in g.evals}) == 576
    per = {}
    for e in g.evals:
        per[e.axes["planner"]] = per.get(e.axes["planner"], 0) + 1
    assert set(per.values()) == {36}  # 4 tasks x 3 checkpoints x 3 evaluation seeds


def test_the_laptop_planner_matrix_has_the_same_settings():
    paper, laptop = load_matrix(PAPER).spec, load_matrix(LAPTOP).spec
    assert paper.eval.planners == laptop.eval.planners
    g = expand(laptop, code="c0")
    assert g.counts() == {"dataset": 1, "train": 2, "evaluate": 16 * 2 * 3}


def test_a_named_setting_records_its_class_params_and_name():
    g = expand(load_matrix(PAPER).spec, code="c0")
    by_name = {e.axes["planner"]: e for e in g.evals}
    s005 = by_name["plan_cem_s005"]
    assert s005.config["planner"] == "plan_cem" and s005.config["setting"] == "plan_cem_s005"
    assert s005.config["planner_params"] == {"sigma0": 0.05}
    kw = s005.evaluate_kwargs()
    assert kw["planner"] == "plan_cem_s005"
    assert kw["planner_params"] == {"planner": "plan_cem", "sigma0": 0.05}
    assert make_planner(kw["planner"], **kw["planner_params"]).sigma0 == 0.05
    guarded_b = by_name["guarded_b"].config
    assert guarded_b["planner_params"] == {"variant": "B", "samples": 256}
    direct = by_name["direct"]  # no `planner` key: the config (and the id) as before
    assert "setting" not in direct.config and direct.config["planner"] == "direct"
    assert direct.evaluate_kwargs()["planner_params"] is None


def test_an_entry_without_a_planner_key_keeps_its_config(tmp_path):
    """The laptop matrix's slots have exactly the config keys they had before named
    settings existed (so their ids are unchanged)."""
    g = expand(load_matrix(ROOT / "matrices" / "laptop.yaml").spec, code="c0")
    for e in g.evals:
        keys = {"planner", "protocol", "eval_seed", "episodes", "planner_params", "first_episode"}
        assert set(e.config) <= keys  # the first shard of each evaluation has no first_episode
        assert e.config["planner"] == e.axes["planner"]


def test_two_settings_of_one_class_have_distinct_ids(tmp_path):
    text = LAPTOP.read_text()
    g = expand(load_matrix(LAPTOP).spec, code="c0")
    ids = {e.job("00" * 32, "c0").id for e in g.evals}
    assert len(ids) == len(g.evals)
    # rules name settings, not classes
    head, sep, tail = text.rpartition("  resources: {cpus: 1}\n")
    ruled = head + "  only:\n    - {planner: [guarded_a, plan_cem_s005]}\n" + sep + tail
    p = tmp_path / "m.yaml"
    p.write_text(ruled)
    only = expand(load_matrix(p).spec, code="c0")
    assert {e.axes["planner"] for e in only.evals} == {"guarded_a", "plan_cem_s005"}


def _error(tmp_path: Path, entry: str) -> MatrixError:
    text = LAPTOP.read_text().replace("    direct: {}", f"    direct: {{}}\n    extra: {entry}")
    p = tmp_path / "m.yaml"
    p.write_text(text)
    with pytest.raises(MatrixError) as info:
        load_matrix(p)
    return info.value


def test_named_setting_errors_name_the_entry(tmp_path):
    err = _error(tmp_path, "{planner: plan_cme}")
    assert err.key == "eval.planners.extra.planner" and "plan_cem" in err.allowed
    assert "plan_cme" in err.problem
    err = _error(tmp_path, "{sigma0: 0.1}")  # no class key: the name must be a class
    assert err.key == "eval.planners.extra" and "unknown planner" in err.problem
    err = _error(tmp_path, "{planner: guarded, variant: Z}")
    assert err.key == "eval.planners.extra" and "variant" in err.problem
    err = _error(tmp_path, "{planner: plan_cem, sigmo: 0.1}")
    assert "bad parameters" in err.problem


@pytest.fixture(scope="module")
def toy(tmp_path_factory, toy_preset):
    from intact.jobs import dataset_job, train_job

    root = tmp_path_factory.mktemp("planners")
    dataset_job(root / "data", preset=toy_preset, seed=0)
    res = train_job(dataset_dir=root / "data", out_dir=root / "ckpt", preset=toy_preset, seed=0)
    return root, res.checkpoints[-1].path


def test_evaluation_records_the_budget_of_a_named_setting(toy):
    from intact.jobs import evaluate_job

    root, ckpt = toy
    recs = evaluate_job(
        checkpoint=ckpt,
        dataset_dir=root / "data",
        planner="guarded_a",
        planner_params={"planner": "guarded", "variant": "A"},
        episodes=2,
    )
    for r in recs:
        assert (r["planner"], r["planner_class"]) == ("guarded_a", "guarded")
        n = r["planner_calls"]
        assert n >= 1 and r["sampled"] == 384 * n and r["candidates"] == 391 * n
        assert r["cost_calls"] == 4 * n and r["planning_ms"] > 0


def test_evaluation_raises_when_a_trace_breaks_the_identity(toy, monkeypatch):
    from intact.jobs import evaluate_job
    from intact.planners.direct import DirectPlanner

    root, ckpt = toy
    original = DirectPlanner._plan

    def peeking(self, ctx):
        out = original(self, ctx)
        ctx.score(out.unsqueeze(1))
        return out

    monkeypatch.setattr(DirectPlanner, "_plan", peeking)
    with pytest.raises(InferenceIdentityError, match="direct"):
        evaluate_job(checkpoint=ckpt, dataset_dir=root / "data", planner="direct", episodes=2)
