"""The built-in job kinds as the orchestrator's only way into the science
(`intact.builtin_kinds`): a job runs from its config alone, and that config stands for
exactly the values the matrix resolved to; the orchestrator imports no registry behind the
kinds."""

from __future__ import annotations

import ast
import json
from collections import defaultdict
from pathlib import Path

import pytest

from intact.builtin_kinds import DATASET, EVALUATE, TRAIN
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix

ROOT = Path(__file__).resolve().parent.parent
MATRICES = sorted((ROOT / "matrices").glob("*.yaml"))

# What the orchestrator may import from the science at run time: the kinds, the store's
# contract, the code identity, and the file hashing and atomic writes of the data manifest.
INTERFACE = {
    "intact.kinds",
    "intact.builtin_kinds",
    "intact.contract",
    "intact.axes",
    "intact.provenance",
    "intact.data.manifest",
    "intact.numerics",  # the kernel set a job's id asks for (how it runs, not what it is)
}


def runtime_intact_imports(path: Path) -> list[tuple[str, int]]:
    """(module, line) of every `intact` import of a module outside `if TYPE_CHECKING:`,
    lazy ones in functions included."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            typing_only |= {id(n) for child in node.body for n in ast.walk(child)}
    found = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        found += [(n, node.lineno) for n in names if n.split(".")[0] == "intact"]
    return found


def test_the_orchestrator_imports_only_the_kinds_interface():
    bad = [
        f"{path.relative_to(ROOT)}:{line}: imports {name}"
        for path in sorted((ROOT / "orchestrator").rglob("*.py"))
        for name, line in runtime_intact_imports(path)
        if name not in INTERFACE
    ]
    assert bad == []


def test_the_import_walk_skips_type_checking_only(tmp_path):
    module = tmp_path / "m.py"
    module.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from intact.presets import Preset\n"
        "def f():\n    from intact.planners import PLANNERS\n"
    )
    assert runtime_intact_imports(module) == [("intact.planners", 5)]


@pytest.mark.parametrize("path", MATRICES, ids=lambda p: p.stem)
def test_a_job_config_stands_for_exactly_the_resolved_values(path):
    """Every job of every shipped matrix: the values its kind rebuilds from its config (what
    a worker runs) equal what the matrix resolved to (what the driver validated)."""
    loaded = load_matrix(path)
    graph = expand_matrix(loaded, "code")
    for ds in graph.datasets:
        m = loaded.blocks[ds.block]
        assert DATASET.data(ds.config) == m.data[ds.axes["task"]], ds.id
    for tr in graph.trains:
        m = loaded.blocks[tr.block]
        args = TRAIN.arguments(tr.config)
        assert args["model"] == m.preset.model, tr.id
        assert args["train_cfg"] == m.train, tr.id
        assert args["objective"] == m.objectives[tr.config["objective"]].objective, tr.id
        assert args["preset"] == m.preset.name
        assert args["seed"] == tr.axes["seed"]
    shards: dict[tuple[str, int, str], list[tuple[int, int]]] = defaultdict(list)
    for slot in graph.evals:
        m = loaded.blocks[slot.block]
        setting = m.planners[slot.axes["planner"]]
        args = EVALUATE.arguments(slot.config)
        assert args["protocol"] == slot.axes["protocol"]
        assert args["eval_seed"] == slot.axes["eval_seed"]
        # each evaluation's episodes, once, across its shards (`eval.episodes_per_job`)
        shards[(slot.train_id, slot.epoch, json.dumps(slot.axes, sort_keys=True))].append(
            (args["first_episode"], args["episodes"])
        )
        assert args["episodes"] <= (m.spec.eval.episodes_per_job or m.spec.eval.episodes)
        from intact.planners import make_planner

        planner = make_planner(args["planner"], **(args["planner_params"] or {}))
        assert planner.params() == setting.params, slot.axes
    blocks = {t.id: t.block for t in graph.trains}
    for (train_id, _, _), spans in shards.items():
        episodes = loaded.blocks[blocks[train_id]].spec.eval.episodes
        covered = [e for first, n in sorted(spans) for e in range(first, first + n)]
        assert covered == list(range(episodes)), (train_id, spans)


def test_a_dataset_config_round_trips_its_split_and_source():
    from intact.data.config import DataConfig

    data = DataConfig(episodes=7, split=(0.8, 0.1, 0.1), source={"style": "play"})
    assert DATASET.data(DATASET.config("cube", 3, data)) == data
    assert DATASET.data(DATASET.config("cube", 3, DataConfig())) == DataConfig()


def test_the_kinds_estimate_their_own_cost():
    from intact.data.config import DataConfig
    from intact.presets import get_preset

    cfg = DATASET.config("tworoom", 0, DataConfig(episodes=100, resolution=32))
    assert DATASET.core_s(cfg) > 0
    assert TRAIN.core_s("laptop", 100) == pytest.approx(100 * TRAIN.core_s("laptop", 1))
    assert TRAIN.core_s("paper", 100) is None  # GPU work: not measured here
    laptop = get_preset("laptop")
    found = []
    settings = EVALUATE.planners(
        {"direct": {}, "pure_cem": {"samples": 300, "iterations": 30}}, lambda *a: found.append(a)
    )
    assert found == []
    direct = EVALUATE.core_s(laptop, settings["direct"], 30)
    cem = EVALUATE.core_s(laptop, settings["pure_cem"], 30)
    assert 0 < direct < cem


def test_a_block_sizes_its_model_over_the_preset_and_the_id_says_so(tmp_path):
    from orchestrator.matrix.graph import expand

    text = (
        "name: m\ntasks: [tworoom]\ntrain:\n  preset: smoke\n"
        "  axes: {seed: [0], objective: [lewm]}\n"
        "eval: {eval_seed: [0], episodes: 2, planners: {direct: {}}}\n"
    )
    graphs = []
    for i, extra in enumerate(("", "  model: {patch: 8, pred_dropout: 0.2}\n")):
        path = tmp_path / f"m{i}.yaml"
        path.write_text(text.replace("  axes:", extra + "  axes:"))
        graphs.append(expand(load_matrix(path).spec, "c0"))
    plain, sized = (g.trains[0] for g in graphs)
    assert sized.config["model"]["patch"] == 8 and sized.config["model"]["pred_dropout"] == 0.2
    assert plain.config["model"].get("patch") != 8 and plain.id != sized.id
    assert plain.config["preset"] == sized.config["preset"] == "smoke"
    assert TRAIN.arguments(sized.config)["model"].patch == 8  # what training builds
