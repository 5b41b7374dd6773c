"""Every shipped matrix loads and expands to the job counts the paper implies (README)."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.matrix.graph import expand, expand_matrix
from orchestrator.matrix.load import load_matrix

MATRICES = Path(__file__).resolve().parent.parent / "matrices"

# (datasets, training cells, evaluations)
EXPECTED = {
    "laptop": (1, 4, 36),  # 18 evaluations in two shards each
    "laptop-4task": (4, 16, 72),
    # PushT, inverse and goal_intact x 3 seeds on the train split, Direct on test pairs x 3
    "paper-episode-disjoint": (1, 6, 18),
    # laptop-4task included as it is, plus analyze on each cell's evaluated checkpoint
    "laptop-4task-analysis": (4, 16, 72),
    # laptop-4task with a decide: block (the same jobs; rungs decide which of them run)
    "laptop-4task-decide": (4, 16, 72),
    # 6 cells x 3 seeds, one shared-encoder cell each; official: (5 Direct + 6 CEM + 5
    # Guarded A) x 3 seeds x 5 epochs x 4 tasks x 3 evaluation seeds = 2,880; CLEAR Moderate
    # at E5 with each cell's native interface: 6 x 3 seeds x 4 tasks x 3 = 216
    "paper-factorial": (4, 18, 3096),
    # 4 tasks x 2 cells x 3 seeds; official: x 4 planners x 3 evaluation seeds = 288; goal
    # INTACT under CLEAR Moderate: 3 planners x 3 seeds x 4 tasks x 3 = 108
    "paper-goal-vs-waypoint": (4, 24, 396),
    # 6 designs x 3 seeds, Direct x 3 evaluation seeds
    "paper-sharing": (1, 18, 54),
    # A-G x 3 seeds, Direct x 3 evaluation seeds
    "paper-grammar": (1, 21, 63),
    # 5 linearity cells x 3 seeds; Direct for all, CEM 30x10 for 4 of them
    "paper-linearity": (1, 15, 81),
    "paper-controls": (1, 30, 90),
    "laptop-factorial": (4, 6, 44),
    "laptop-sharing": (1, 12, 36),
    # the search's base matrix: its default cell (the trials are blocks `intact search` writes)
    "laptop-search": (1, 1, 3),
    # 16 planner settings x 4 tasks x 3 checkpoints x 3 evaluation seeds
    "planner-matrix": (4, 12, 576),
    "planner-matrix-laptop": (1, 2, 96),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_matrix_job_counts(name):
    counts = expand_matrix(load_matrix(MATRICES / f"{name}.yaml"), "c0").counts()
    assert (counts["dataset"], counts["train"], counts["evaluate"]) == EXPECTED[name]


def test_the_analysis_blocks_fan_out_per_checkpoint_and_task():
    a = expand_matrix(load_matrix(MATRICES / "laptop-4task-analysis.yaml"), "c0").counts()
    assert a["analyze"] == 16  # 16 cells x their last epoch
    f = expand_matrix(load_matrix(MATRICES / "paper-factorial.yaml"), "c0").counts()
    assert f["analyze"] == 18 * 4 * 5  # 18 shared-encoder cells x 4 tasks x E1-E5


def test_every_shipped_matrix_is_checked():
    shipped = {p.stem for p in MATRICES.glob("*.yaml")}
    unchecked = shipped - set(EXPECTED)
    assert not unchecked, f"add the job counts of {sorted(unchecked)} to EXPECTED"


def test_the_multitask_paper_preset_builds_at_full_size():
    from dataclasses import replace

    from intact.models.multitask import MultiTaskWorldModel
    from intact.presets import get_preset

    p = get_preset("paper-multitask")
    assert p.multitask and p.objective_defaults == {"sigreg_weight": 0.03}
    assert (p.train.batch_size, p.train.lr, p.train.weight_decay, p.train.epochs) == (
        256,
        5e-4,
        1e-3,
        5,
    )
    assert p.train.schedule == "constant"
    dims = {"cube": 5, "pusht": 2, "reacher": 2, "tworoom": 2}
    model = MultiTaskWorldModel({t: replace(p.model, action_dim=d) for t, d in dims.items()})
    shared = sum(x.numel() for x in model.shared_parameters())
    assert shared == pytest.approx(6.29e6, rel=0.01)  # ViT-Tiny/14 + projector
    assert model.head("cube").actor.block_dim == 25 and model.head("pusht").actor.block_dim == 10


def test_paper_presets_size_each_tasks_data_as_the_public_datasets():
    """NOTES section 6: TwoRoom 10,000 x 100, Cube and Reacher 10,000 x 200, PushT 18,685
    episodes (~196 steps; our expert's cap is 300)."""
    from intact.presets import get_preset

    for name in ("paper", "paper-multitask"):
        p = get_preset(name)
        sizes = {t: (p.data_for(t).episodes, p.data_for(t).max_steps) for t in EXPECTED_TASKS}
        assert sizes == {
            "tworoom": (10_000, 100),
            "cube": (10_000, 200),
            "reacher": (10_000, 200),
            "pusht": (18_685, 300),
        }, name


def test_plan_prints_the_paper_data_sizes():
    from typer.testing import CliRunner

    from cli.main import app

    res = CliRunner().invoke(app, ["plan", str(MATRICES / "paper-factorial.yaml")])
    assert res.exit_code == 0, res.output
    rows = {line.split()[1]: line for line in res.output.splitlines() if line.startswith("│ ")}
    assert "18,685" in rows["pusht"] and "300" in rows["pusht"]
    assert "10,000" in rows["cube"] and "200" in rows["cube"]
    assert "10,000" in rows["tworoom"] and "100" in rows["tworoom"]


def test_the_waypoint_row_of_goal_vs_waypoint_uses_sigreg_003():
    """The paper's table `single_chain`: "Waypoint INTACT, SIGReg 0.03"; goal INTACT keeps
    the single-task 0.02."""
    spec = load_matrix(MATRICES / "paper-goal-vs-waypoint.yaml").spec
    g = expand(spec, "c0")
    sig = {
        j.axes["objective"]: j.config.get("objective_overrides", {}).get("sigreg_weight")
        for j in g.trains
    }
    assert sig == {"waypoint_intact": 0.03, "goal_intact": None}


EXPECTED_TASKS = ("pusht", "cube", "reacher", "tworoom")


def test_the_decide_matrix_has_the_jobs_and_ids_of_the_one_it_includes():
    from orchestrator.decide import comparisons

    plain = expand_matrix(load_matrix(MATRICES / "laptop-4task.yaml"), "c0")
    loaded = load_matrix(MATRICES / "laptop-4task-decide.yaml")
    decided = expand_matrix(loaded, "c0")
    assert {s.job("ck", "c0").id for s in plain.evals} == {
        s.job("ck", "c0").id for s in decided.evals
    }
    assert len(comparisons(loaded)) == 8  # 2 comparisons x 4 tasks
