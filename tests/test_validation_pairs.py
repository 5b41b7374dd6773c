"""The validation pairs a search selects on (issue 19): drawn from the episodes outside the
test split, so they never share an episode with the test pairs a confirmation reports."""

from __future__ import annotations

import numpy as np
import pytest

from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.evaluation import validation_pairs
from intact.jobs import dataset_job, evaluate_job, train_job


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    root = tmp_path_factory.mktemp("val")
    dataset_job(root / "data", preset="smoke", seed=0)
    res = train_job(out_dir=root / "ckpt", dataset_dir=root / "data", preset="smoke", seed=0)
    return res.checkpoints[-1].path, root / "data"


def _episode(ds: EpisodeDataset, rows: np.ndarray) -> set[int]:
    return set((np.searchsorted(ds.ep_offset, rows, side="right") - 1).tolist())


def test_a_pair_starting_in_a_test_episode_is_no_validation_pair():
    offsets = np.array([0, 10, 20, 30])  # four episodes of ten rows
    pairs = [(3, 8), (12, 19), (25, 29), (31, 39), (20, 22)]
    assert validation_pairs(pairs, offsets, [2]) == [(3, 8), (12, 19), (31, 39)]
    assert validation_pairs(pairs, offsets, []) == pairs


def test_validation_and_test_pairs_share_no_episode(cell):
    ckpt, data = cell
    man = load_manifest(data / "manifest.json")
    ds = EpisodeDataset(man.dataset_path)
    test_eps = set(man.split["test"])
    assert test_eps
    for seed in (0, 1, 42):
        every = [tuple(map(int, p)) for p in man.pairs("official", seed, "all")]
        val = validation_pairs(every, ds.ep_offset, man.split["test"])
        test = man.pairs("official", seed, "test")
        assert 0 < len(val) <= len(every)
        assert not _episode(ds, np.array([s for s, _ in val])) & test_eps
        assert _episode(ds, np.asarray(test)[:, 0]) <= test_eps
        assert set(val) == {p for p in every if _episode(ds, np.array([p[0]])) - test_eps}
    recs = evaluate_job(checkpoint=ckpt, dataset_dir=data, planner="direct", episodes=3,
                        pair_source="validation")  # fmt: skip
    assert {r["pair_source"] for r in recs} == {"validation"} and len(recs) == 3
    every = [tuple(map(int, p)) for p in man.pairs("official", 0, "all")]
    want = validation_pairs(every, ds.ep_offset, man.split["test"])[:3]
    assert [r["start_id"] for r in recs] == [s for s, _ in want]
