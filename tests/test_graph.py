"""Job graph expansion and identity: counts, except rules, and ids that survive adding axis
values or spelling out defaults."""

from __future__ import annotations

from pathlib import Path

from orchestrator.matrix.graph import expand
from orchestrator.matrix.load import load_matrix

ROOT = Path(__file__).resolve().parent.parent


def _load(tmp_path: Path, text: str):
    p = tmp_path / f"m{abs(hash(text))}.yaml"
    p.write_text(text)
    return load_matrix(p).spec


LAPTOP = (ROOT / "matrices" / "laptop.yaml").read_text()
SHARDS = "  episodes_per_job: 25 "
# the demo's matrix with one job per evaluation (its shards are tested on their own)
BASE = "".join(ln for ln in LAPTOP.splitlines(keepends=True) if not ln.startswith(SHARDS))


def test_laptop_matrix_expands_to_the_expected_jobs():
    g = expand(load_matrix(ROOT / "matrices" / "laptop.yaml").spec, code="c0")
    # goal_intact: Direct + random, LeWM: pure CEM; 2 training x 3 evaluation seeds, each
    # evaluation of 50 episodes as two jobs of 25
    assert SHARDS in LAPTOP and BASE != LAPTOP
    assert g.counts() == {"dataset": 1, "train": 4, "evaluate": (2 * 3 * 2 + 2 * 3 * 1) * 2}
    assert sorted({(e.config.get("first_episode", 0), e.config["episodes"]) for e in g.evals}) == [
        (0, 25),
        (25, 25),
    ]
    by_objective = {(e.axes["objective"], e.axes["planner"]) for e in g.evals}
    assert by_objective == {
        ("goal_intact", "direct"),
        ("goal_intact", "random"),
        ("lewm", "pure_cem"),
    }
    assert {e.epoch for e in g.evals} == {7}  # "last" = the final epoch of the override
    assert len({j.id for j in g.trains}) == 4 and len({j.id for j in g.datasets}) == 1


def test_adding_axis_values_keeps_existing_ids(tmp_path):
    smaller = BASE.replace("eval_seed: [0, 1, 42]", "eval_seed: [0, 1]")
    a = expand(_load(tmp_path, smaller), code="c0")
    bigger = BASE.replace("seed: [0, 42]", "seed: [0, 42, 3072]")
    b = expand(_load(tmp_path, bigger), code="c0")
    assert {j.id for j in a.trains} < {j.id for j in b.trains}
    sha = "ab" * 32
    ids_a = {e.job(sha, "c0").id for e in a.evals}
    ids_b = {e.job(sha, "c0").id for e in b.evals}
    assert ids_a < ids_b


def test_spelled_out_defaults_do_not_change_ids(tmp_path):
    a = expand(_load(tmp_path, BASE), code="c0")
    explicit = BASE.replace(
        "pure_cem: {samples: 300, iterations: 30, elites: 30}",
        "pure_cem: {samples: 300, iterations: 30, elites: 30, horizon: 5, init_std: 1.0}",
    ).replace("direct: {}", "direct: {horizon: 5, execute_blocks: 1}")
    explicit = explicit.replace("overrides: {epochs: 7}", "overrides: {epochs: 7, batch_size: 64}")
    assert "batch_size: 64" in explicit
    b = expand(_load(tmp_path, explicit), code="c0")
    assert [j.id for j in a.trains] == [j.id for j in b.trains]
    assert [e.job("00" * 32, "c0").id for e in a.evals] == [
        e.job("00" * 32, "c0").id for e in b.evals
    ]


def test_ids_depend_on_code_inputs_and_config(tmp_path):
    spec = _load(tmp_path, BASE)
    a, b = expand(spec, code="c0"), expand(spec, code="c1")
    assert {j.id for j in a.trains}.isdisjoint({j.id for j in b.trains})
    slot = a.evals[0]
    assert slot.job("00" * 32, "c0").id != slot.job("11" * 32, "c0").id
    other = expand(_load(tmp_path, BASE.replace("episodes: 50", "episodes: 60")), code="c0")
    assert slot.job("00" * 32, "c0").id != other.evals[0].job("00" * 32, "c0").id


def test_only_rules_and_epoch_lists(tmp_path):
    text = BASE.replace("epochs: last", "epochs: [2, 3]").replace(
        "  except:\n", "  only:\n    - {planner: [direct, random]}\n  except:\n"
    )
    g = expand(_load(tmp_path, text), code="c0")
    assert {e.axes["planner"] for e in g.evals} == {"direct", "random"}
    assert {e.epoch for e in g.evals} == {2, 3}
    # goal_intact: 2 seeds x 2 epochs x 2 planners x 3; lewm has neither (except rules)
    assert len(g.evals) == 2 * 2 * 2 * 3


def test_training_cells_start_longest_first():
    """The four-task laptop matrix: PushT's 3,600-step cells first, TwoRoom's 2,100-step
    last (Cube's 200 episodes give ~2,660), each task's cells in the matrix's order (the sort
    is stable)."""
    from pathlib import Path

    from orchestrator.matrix.graph import expand_matrix, longest_first
    from orchestrator.matrix.load import load_matrix

    loaded = load_matrix(Path(__file__).parent.parent / "matrices" / "laptop-4task.yaml")
    graph = expand_matrix(loaded, "c0")
    order = [t.axes["task"] for t in longest_first(graph, loaded.blocks)]
    assert order[:4] == ["pusht"] * 4 and order[-4:] == ["tworoom"] * 4
    assert sorted(order) == sorted(t.axes["task"] for t in graph.trains)
    pusht = [t for t in longest_first(graph, loaded.blocks) if t.axes["task"] == "pusht"]
    assert pusht == [t for t in graph.trains if t.axes["task"] == "pusht"]


def test_cells_whose_evaluations_are_long_train_first(tmp_path):
    """The demo with its objectives listed the other way round: the four cells train as
    many steps, and LeWM's, whose pure CEM evaluations are the matrix's longest jobs, still
    start first (the longest chain: a cell and the longest job it releases)."""
    from pathlib import Path

    from orchestrator.matrix.graph import expand_matrix, longest_first
    from orchestrator.matrix.load import load_matrix

    text = (Path(__file__).parent.parent / "matrices" / "laptop.yaml").read_text()
    assert "objective: [lewm, goal_intact]" in text
    path = tmp_path / "laptop.yaml"
    path.write_text(
        text.replace("objective: [lewm, goal_intact]", "objective: [goal_intact, lewm]")
    )
    loaded = load_matrix(path)
    graph = expand_matrix(loaded, "c0")
    assert [t.axes["objective"] for t in graph.trains][:2] == ["goal_intact"] * 2
    order = [(t.axes["objective"], t.axes["seed"]) for t in longest_first(graph, loaded.blocks)]
    assert order == [("lewm", 0), ("lewm", 42), ("goal_intact", 0), ("goal_intact", 42)]
