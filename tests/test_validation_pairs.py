"""The three-way split (issue 27): every manifest holds train, validation and test episodes
(80/10/10), validation pairs are drawn inside the validation episodes and test pairs inside
the test episodes, and a cell trained on the train split never sees either."""

from __future__ import annotations

import numpy as np
import pytest

from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import SPLIT_FRACTIONS, load_manifest
from intact.jobs import dataset_job, evaluate_job, train_job
from intact.tasks import TASKS
from intact.train import TrainConfig, load_checkpoint

# one worker builds the four datasets once (under xdist, a module's fixture is built on every
# worker that runs one of its tests)
pytestmark = pytest.mark.xdist_group("validation-pairs")


def _episodes(ds: EpisodeDataset, rows: np.ndarray) -> set[int]:
    return set((np.searchsorted(ds.ep_offset, np.asarray(rows), side="right") - 1).tolist())


# Episodes per task: 3 validation and 3 test of 30; Cube, whose MuJoCo episodes take seconds
# each, 1 and 1 of 10 episodes of 40 steps.
EPISODES = {"cube": 10, "pusht": 30, "reacher": 30, "tworoom": 30}


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    """Each task's smoke dataset."""
    from dataclasses import replace

    from intact.presets import SMOKE

    short = replace(SMOKE, data=replace(SMOKE.data, max_steps=40))
    root = tmp_path_factory.mktemp("split")
    out = {}
    for task in sorted(TASKS):
        preset = short if task == "cube" else SMOKE
        dataset_job(root / task, task=task, preset=preset, seed=0, episodes=EPISODES[task])
        out[task] = root / task
    return out


def test_the_default_split_is_the_papers_80_10_10():
    assert SPLIT_FRACTIONS == (0.8, 0.1, 0.1)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_validation_and_test_pairs_lie_in_their_own_episodes(datasets, task):
    man = load_manifest(datasets[task] / "manifest.json")
    ds = EpisodeDataset(man.dataset_path)
    n = EPISODES[task]
    train, val, test = (set(man.split[s]) for s in ("train", "val", "test"))
    assert len(val) == len(test) == n // 10 and len(train) == n - 2 * (n // 10)
    assert not (train & val or train & test or val & test)
    assert train | val | test == set(range(n))
    assert man.raw["split"]["fractions"] == [0.8, 0.1, 0.1]
    protocols = {name.split("/")[0] for name in man.eval_pairs}
    assert "official" in protocols
    checked = 0
    for protocol in sorted(protocols):
        for source, episodes in (("validation", val), ("test", test)):
            entry = man.eval_pairs[f"{protocol}/{source}"]
            if entry.unavailable:  # a filter no pair of a tiny split passes: said, not drawn
                continue
            for seed in entry.seeds:
                pairs = man.pairs(protocol, seed, source)
                assert len(pairs) > 0
                # start and goal inside the split's episodes, the same episode
                assert _episodes(ds, pairs[:, 0]) <= episodes
                assert _episodes(ds, pairs[:, 1]) <= episodes
                starts = np.searchsorted(ds.ep_offset, pairs[:, 0], side="right")
                goals = np.searchsorted(ds.ep_offset, pairs[:, 1], side="right")
                assert (starts == goals).all()
                checked += 1
    assert man.eval_pairs["official/validation"].seeds and man.eval_pairs["official/test"].seeds
    assert checked >= 6  # the official pairs of both sources for the three seeds at least


def test_a_train_split_cell_never_sees_a_validation_or_test_episode(datasets, tmp_path):
    data = datasets["tworoom"]
    man = load_manifest(data / "manifest.json")
    held = set(man.split["val"]) | set(man.split["test"])
    res = train_job(out_dir=tmp_path / "t", dataset_dir=data, preset="smoke", seed=0,
                    train_overrides={"split": "train"})  # fmt: skip
    _, meta = load_checkpoint(res.checkpoints[-1].path, "cpu")
    assert meta["train"]["split"] == "train"
    assert meta["windows"] > 0
    from intact.jobs.train import task_data
    from intact.presets import SMOKE

    seen = set(task_data(data, SMOKE.model, "smoke", "train").train_episodes.tolist())
    assert seen == set(man.split["train"]) and not seen & held
    every = set(task_data(data, SMOKE.model, "smoke", "all").train_episodes.tolist())
    assert every == set(range(30))
    recs = evaluate_job(checkpoint=res.checkpoints[-1].path, dataset_dir=data, planner="direct",
                        episodes=3, pair_source="validation")  # fmt: skip
    assert {r["pair_source"] for r in recs} == {"validation"}
    assert {r["train_split"] for r in recs} == {"train"}
    want = man.pairs("official", 0, "validation")[:3]
    assert [r["start_id"] for r in recs] == [int(s) for s, _ in want]


def test_held_out_pairs_of_a_cell_trained_on_every_episode_are_refused(datasets, tmp_path):
    data = datasets["tworoom"]
    res = train_job(out_dir=tmp_path / "a", dataset_dir=data, preset="smoke", seed=0)
    _, meta = load_checkpoint(res.checkpoints[-1].path, "cpu")
    assert meta["train"]["split"] == "all"
    for source in ("validation", "test"):
        with pytest.raises(ValueError, match="trained on split 'all'"):
            evaluate_job(checkpoint=res.checkpoints[-1].path, dataset_dir=data,
                         planner="direct", episodes=2, pair_source=source)  # fmt: skip
    recs = evaluate_job(checkpoint=res.checkpoints[-1].path, dataset_dir=data, planner="direct",
                        episodes=2)  # fmt: skip
    assert {r["train_split"] for r in recs} == {"all"}


def test_an_unknown_training_split_is_refused():
    with pytest.raises(ValueError, match="split must be one of"):
        TrainConfig(split="val")


def test_a_train_split_block_may_score_held_out_pairs_and_its_id_says_so(tmp_path):
    from orchestrator.matrix.graph import expand_matrix
    from orchestrator.matrix.load import load_matrix

    text = """\
name: m
store: {store}
blocks:
  - train: {{split: train}}
    eval: {{pair_source: [validation, test]}}
  - {{}}
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
"""
    path = tmp_path / "m.yaml"
    path.write_text(text.format(store=tmp_path / "s"))
    graph = expand_matrix(load_matrix(path), "c0")
    splits = sorted(t.config["train"].get("split", "all") for t in graph.trains)
    assert splits == ["all", "train"]  # one cell each: the split is part of the id
    held = {t.id for t in graph.trains if t.config["train"].get("split") == "train"}
    sources = {(s.train_id in held, s.config.get("pair_source", "all")) for s in graph.evals}
    assert sources == {(True, "validation"), (True, "test"), (False, "all")}


def test_the_paper_pusht_manifest_sizes_come_out_of_the_split():
    from intact.data.manifest import split_episodes

    parts = split_episodes(18_685, SPLIT_FRACTIONS, [0])
    assert [len(parts[s]) for s in ("train", "val", "test")] == [14_948, 1_868, 1_869]
    assert sorted(parts["train"] + parts["val"] + parts["test"]) == list(range(18_685))
    assert [len(v) for v in split_episodes(24, SPLIT_FRACTIONS, [0]).values()] == [19, 2, 3]
    for n in (10, 30, 100, 400, 1000):
        sizes = [len(v) for v in split_episodes(n, SPLIT_FRACTIONS, [0]).values()]
        assert sizes == [n - 2 * (n // 10), n // 10, n // 10], n
