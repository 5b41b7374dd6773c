"""The paper matrices hold every evaluation the paper reports from their checkpoints, and
say which tables they feed (issue 27, item 6): Guarded A for every actor cell of the
factorial, the landscape's four inference rows per single-task cell, and the CLEAR Moderate
rows (the factorial's E5 native interfaces, the single-task `clear_main` table)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix

ROOT = Path(__file__).resolve().parent.parent
PAPER = sorted([*ROOT.glob("matrices/paper-*.yaml"), ROOT / "matrices" / "planner-matrix.yaml"])
ACTOR_CELLS = ["inverse", "waypoint_intent", "goal_intent", "waypoint_intact", "goal_intact"]


def _planners(name: str) -> dict[tuple, set[str]]:
    """(protocol, objective, epoch) -> the planner settings evaluated there (any task, any
    seed)."""
    graph = expand_matrix(load_matrix(ROOT / "matrices" / name), "c0")
    out: dict[tuple, set[str]] = defaultdict(set)
    for s in graph.evals:
        a = s.axes
        out[(a["protocol"], a["objective"], a["epoch"])].add(a["planner"])
    return out


def test_the_factorial_runs_guarded_a_for_every_actor_cell_and_moderate_at_e5():
    seen = _planners("paper-factorial.yaml")
    for epoch in range(1, 6):
        assert seen[("official", "lewm", epoch)] == {"pure_cem"}
        for cell in ACTOR_CELLS:
            assert seen[("official", cell, epoch)] == {"direct", "pure_cem", "guarded_a"}
    moderate = {k: v for k, v in seen.items() if k[0] == "moderate"}
    assert {k[2] for k in moderate} == {5}
    assert moderate[("moderate", "lewm", 5)] == {"pure_cem"}
    assert all(moderate[("moderate", c, 5)] == {"direct"} for c in ACTOR_CELLS)


def test_the_single_task_study_has_the_landscape_rows_and_the_clear_table():
    seen = _planners("paper-goal-vs-waypoint.yaml")
    rows = {"direct", "pure_cem", "actor_cem", "guarded_a"}
    assert seen[("official", "waypoint_intact", 1)] == rows
    assert seen[("official", "goal_intact", 1)] == rows
    assert seen[("moderate", "goal_intact", 1)] == {"direct", "pure_cem", "guarded_a"}
    assert ("moderate", "waypoint_intact", 1) not in seen


def test_the_episode_disjoint_audit_trains_on_the_train_split_and_scores_test_pairs():
    graph = expand_matrix(load_matrix(ROOT / "matrices" / "paper-episode-disjoint.yaml"), "c0")
    assert {t.config["train"]["split"] for t in graph.trains} == {"train"}
    assert {(t.axes["objective"], t.axes["seed"]) for t in graph.trains} == {
        (o, s) for o in ("inverse", "goal_intact") for s in (3072, 3073, 3074)
    }
    assert {s.config["pair_source"] for s in graph.evals} == {"test"}
    assert len(graph.evals) == 18 and {s.config["episodes"] for s in graph.evals} == {100}


@pytest.mark.parametrize("path", PAPER, ids=lambda p: p.stem)
def test_a_paper_matrix_says_which_tables_it_feeds_and_plan_lists_them(path):
    loaded = load_matrix(path)
    assert loaded.spec.tables, f"{path.name} declares no tables"
    out = CliRunner().invoke(app, ["plan", str(path), "--store", str(ROOT / "runs" / "none")])
    assert out.exit_code == 0, out.output
    assert "feeds: " + "; ".join(loaded.spec.tables) in " ".join(out.output.split())
