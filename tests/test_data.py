"""Expert, dataset generator, HDF5 layout reader and manifest."""

from __future__ import annotations

import json
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from intact.data import EpisodeDataset, MissingColumnError, draw_pairs, load_manifest
from intact.data.generate import GeneratedDataset, generate_tworoom
from intact.data.hdf5 import write_dataset
from intact.data.manifest import (
    SPLIT_FRACTIONS,
    content_sha256,
    content_sha256_of_file,
    manifest_text,
    sha256_file,
    split_episodes,
)
from intact.tasks import tworoom as T
from intact.tasks.tworoom.expert import DEFAULT_NOISE_STD, TwoRoomExpert, rollout, sample_task

SMALL = {"episodes": 20, "resolution": 32, "seed": 5}


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> GeneratedDataset:
    return generate_tworoom(tmp_path_factory.mktemp("small"), **SMALL)


def test_expert_reaches_its_goal_in_90_percent_of_episodes() -> None:
    rng = np.random.default_rng(123)
    expert = TwoRoomExpert(noise_std=DEFAULT_NOISE_STD)
    results = []
    for _ in range(200):
        start, target = sample_task(rng)
        ep = rollout(start, target, rng, expert, max_steps=100)
        assert ep.states.shape == (ep.num_actions + 1, 2)
        assert ep.success == T.success(ep.states[-1], target)
        assert not any(T.success(s, target) for s in ep.states[:-1]), "must stop at first hit"
        results.append(ep.success)
    assert np.mean(results) >= 0.9


def test_expert_crosses_rooms_through_the_door_without_noise() -> None:
    rng = np.random.default_rng(0)
    ep = rollout([40.0, 190.0], [190.0, 190.0], rng, TwoRoomExpert(noise_std=0.0), 100)
    assert ep.success
    crossing = np.flatnonzero(np.diff(ep.states[:, 0] < T.WALL_X))
    assert crossing.size == 1
    assert T.PASSAGE_Y_MIN <= ep.states[crossing[0], 1] <= T.PASSAGE_Y_MAX


def test_generation_is_byte_deterministic(tmp_path: Path, small: GeneratedDataset) -> None:
    time.sleep(1.1)  # HDF5 timestamps have 1 s resolution: make a stored time visible
    again = generate_tworoom(tmp_path / "again", **SMALL)
    assert again.dataset_sha256 == small.dataset_sha256 == sha256_file(again.dataset_path)
    assert again.content_sha256 == small.content_sha256
    assert again.manifest_sha256 == small.manifest_sha256
    assert again.dataset_path.read_bytes() == small.dataset_path.read_bytes()
    other = generate_tworoom(tmp_path / "other", **(SMALL | {"seed": 6}))
    assert other.dataset_sha256 != small.dataset_sha256
    assert other.content_sha256 != small.content_sha256
    # Episodes come from per-episode streams: a shorter run is a prefix of a longer one.
    short = EpisodeDataset(
        generate_tworoom(tmp_path / "short", **(SMALL | {"episodes": 7})).dataset_path
    )
    full = EpisodeDataset(small.dataset_path)
    n = int(short.ep_len.sum())
    np.testing.assert_array_equal(short["state"], full["state"][:n])


def test_files_hashes_and_attributes(small: GeneratedDataset) -> None:
    assert content_sha256_of_file(small.dataset_path) == small.content_sha256
    sums = small.sums_path.read_text().splitlines()
    assert sorted(sums) == sorted(
        [
            f"{sha256_file(small.dataset_path)}  tworoom.h5",
            f"{sha256_file(small.manifest_path)}  manifest.json",
        ]
    )
    ds = EpisodeDataset(small.dataset_path)
    assert ds.attrs["task"] == "tworoom" and ds.attrs["resolution"] == 32
    assert ds.attrs["content_sha256"] == small.content_sha256
    assert ds.generator_config["seed"] == SMALL["seed"]
    assert ds.generator_config["noise_std"] == DEFAULT_NOISE_STD
    text = small.manifest_path.read_text()
    assert text == manifest_text(json.loads(text)), "manifest must be canonical JSON"
    assert not list(small.dataset_path.parent.glob(".*tmp*")), "temporary files left behind"


def test_layout_columns_and_dynamics_replay(small: GeneratedDataset) -> None:
    ds = EpisodeDataset(small.dataset_path)
    n = ds.num_rows
    assert ds.num_episodes == SMALL["episodes"] and int(ds.ep_len.sum()) == n
    expected = {
        "pixels": ((n, 32, 32, 3), np.uint8),
        "action": ((n, 2), np.float32),
        "state": ((n, 2), np.float32),
        "proprio": ((n, 2), np.float32),
        "goal": ((n, 2), np.float32),
        "episode_idx": ((n,), np.int64),
        "step_idx": ((n,), np.int64),
    }
    for name, (shape, dtype) in expected.items():
        assert ds.shape(name) == shape and ds.dtype(name) == dtype, name
    action, state, goal = ds["action"], ds["state"], ds["goal"]
    np.testing.assert_array_equal(ds["proprio"], state)
    episode_idx, step_idx = ds["episode_idx"], ds["step_idx"]
    for ep in range(ds.num_episodes):
        rows = ds.episode_rows(ep)
        assert np.all(episode_idx[rows] == ep)
        np.testing.assert_array_equal(step_idx[rows], np.arange(ds.ep_len[ep]))
        assert np.all(np.isnan(action[rows.stop - 1])), "last row has a NaN action"
        assert np.all(np.isfinite(action[rows.start : rows.stop - 1]))
        assert np.all(goal[rows] == goal[rows.start])
        for r in range(rows.start, rows.stop - 1):  # stored actions replay the stored states
            np.testing.assert_array_equal(T.move(state[r], action[r]), state[r + 1])
    assert np.all(np.abs(action[np.isfinite(action)]) <= 1.0)


def test_stored_frames_equal_rerendered_states(small: GeneratedDataset) -> None:
    ds = EpisodeDataset(small.dataset_path)
    pixels, state = ds["pixels"], ds["state"]
    for r in (0, 1, ds.num_rows // 2, ds.num_rows - 1):
        np.testing.assert_array_equal(pixels[r], T.render_state(state[r], 32))
    np.testing.assert_array_equal(pixels, T.render_states(state, 32))
    env = T.TwoRoomEnv(resolution=32)
    obs, _ = env.reset(options={"state": state[7], "goal_state": ds["goal"][7]})
    np.testing.assert_array_equal(obs["pixels"], pixels[7])


def test_split_is_episode_disjoint_and_complete(small: GeneratedDataset) -> None:
    m = load_manifest(small.manifest_path)
    parts = [set(m.split[k]) for k in ("train", "val", "test")]
    # the paper's 80/10/10: train, validation and test episodes
    raw = json.loads(small.manifest_path.read_text())["split"]
    assert raw["fractions"] == list(SPLIT_FRACTIONS) == [0.8, 0.1, 0.1]
    assert parts[0] and parts[1] and parts[2]
    assert not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
    assert set().union(*parts) == set(range(SMALL["episodes"]))
    big = split_episodes(1000, (0.9, 0.05, 0.05), seed=[0, 1])
    assert [len(big[k]) for k in ("train", "val", "test")] == [900, 50, 50]
    assert big != split_episodes(1000, (0.9, 0.05, 0.05), seed=[1, 1])
    with pytest.raises(ValueError):
        split_episodes(10, (0.5, 0.1), seed=0)


def test_eval_pairs_are_25_rows_apart_in_one_episode(small: GeneratedDataset) -> None:
    m = load_manifest(small.manifest_path)
    assert m.dataset_path == small.dataset_path and m.dataset_sha256 == small.dataset_sha256
    m.verify()
    official = m.eval_pairs["official"]
    assert (official.goal_offset, official.budget, official.source) == (25, 50, "all")
    assert sorted(official.seeds) == [0, 1, 42]
    ds = EpisodeDataset(small.dataset_path)
    episode_idx = ds["episode_idx"]
    for seed, pairs in official.seeds.items():
        assert pairs.shape == (100, 2)
        assert np.all(pairs[:, 1] - pairs[:, 0] == 25)
        assert np.all(episode_idx[pairs[:, 0]] == episode_idx[pairs[:, 1]])
        np.testing.assert_array_equal(
            pairs, draw_pairs(ds.ep_len, ds.ep_offset, seed=seed, n=100, goal_offset=25)
        )
    assert not np.array_equal(official.seeds[0], official.seeds[1])
    # Restricting to some episodes (e.g. the test split) draws only from them.
    test_eps = [e for e in m.split["train"] if ds.ep_len[e] > 25][:3]
    pairs = draw_pairs(ds.ep_len, ds.ep_offset, seed=0, n=50, goal_offset=25, episodes=test_eps)
    assert set(episode_idx[pairs[:, 0]]) <= set(test_eps)
    with pytest.raises(ValueError, match="no episode"):
        draw_pairs(np.array([3, 4]), np.array([0, 3]), seed=0, n=1, goal_offset=25)


def test_reader_round_trip_and_clear_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    ep_len = np.array([3, 5, 2], dtype=np.int64)
    n = int(ep_len.sum())
    columns = {
        "pixels": rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8),
        "action": rng.normal(size=(n, 2)).astype(np.float32),
        "proprio": rng.normal(size=(n, 2)).astype(np.float32),
        "ep_len": ep_len,
    }
    path = tmp_path / "public_like.h5"
    write_dataset(path, columns, {"task": "somewhere"})  # no ep_offset, no state/goal
    ds = EpisodeDataset(path)
    np.testing.assert_array_equal(ds.ep_offset, [0, 3, 8])
    assert ds.num_episodes == 3 and ds.num_rows == n
    assert ds.columns == ("action", "ep_len", "pixels", "proprio")
    for name, arr in columns.items():
        np.testing.assert_array_equal(ds[name], arr)
    assert ds.episode_rows(1) == slice(3, 8)
    np.testing.assert_array_equal(ds.read("action", [4, 0, 4]), columns["action"][[4, 0, 4]])
    assert ds.attrs["task"] == "somewhere" and ds.generator_config is None
    assert content_sha256_of_file(path) == content_sha256(columns)
    with pytest.raises(MissingColumnError, match=r"public_like\.h5.*'state' is missing"):
        ds["state"]
    with pytest.raises(KeyError):
        ds["goal"]
    bad = tmp_path / "no_ep_len.h5"
    with h5py.File(bad, "w") as f:
        f["pixels"] = columns["pixels"]
    with pytest.raises(MissingColumnError, match=r"no_ep_len\.h5.*'ep_len'"):
        EpisodeDataset(bad)
    with pytest.raises(FileNotFoundError):
        EpisodeDataset(tmp_path / "absent.h5")


def test_clean_pairs_are_episode_uniform_filtered_and_end_at_the_last_valid_row() -> None:
    from intact.data.manifest import draw_clean_pairs

    ep_len = np.array([10, 200, 30])
    ep_offset = np.concatenate([[0], np.cumsum(ep_len)[:-1]])
    odd = lambda s, g: s % 2 == 1  # noqa: E731 - any filter the task gives
    pairs = draw_clean_pairs(ep_len, ep_offset, seed=3, n=300, goal_offset=25, ok=odd)
    again = draw_clean_pairs(ep_len, ep_offset, seed=3, n=300, goal_offset=25, ok=odd)
    assert (pairs == again).all() and (pairs[:, 0] % 2 == 1).all()
    episode = np.searchsorted(ep_offset, pairs[:, 0], side="right") - 1
    last = ep_offset[episode] + ep_len[episode] - 1
    assert (pairs[:, 1] == np.minimum(pairs[:, 0] + 25, last)).all()
    assert (episode == np.searchsorted(ep_offset, pairs[:, 1], side="right") - 1).all()
    # episodes are drawn uniformly: the 10-row episode is not 20x rarer than the 200-row one
    share = np.bincount(episode, minlength=3) / len(episode)
    assert share.min() > 0.2
    with pytest.raises(ValueError, match="acceptable pairs"):
        draw_clean_pairs(ep_len, ep_offset, seed=0, n=5, goal_offset=25, ok=lambda s, g: False)


def _count_spawns(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    from intact.data import collect

    started: list[str] = []
    real = collect.mp.get_context

    def get_context(method: str):  # type: ignore[no-untyped-def]
        started.append(method)
        return real(method)

    monkeypatch.setattr(collect.mp, "get_context", get_context)
    return started


def test_worker_processes_write_the_same_bytes(
    tmp_path: Path, small: GeneratedDataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Episodes draw from their own streams and frames are collected in order, so spawning
    render/rollout workers changes nothing in the files."""
    from intact.data import collect

    monkeypatch.setattr(collect, "POOL_MIN_S", 0.0)  # the pool for any work at all
    started = _count_spawns(monkeypatch)
    par = generate_tworoom(tmp_path / "par", **(SMALL | {"workers": 2}))
    assert started == ["spawn"]  # one pool, started in the rollouts' pass, kept for the frames
    assert par.dataset_path.read_bytes() == small.dataset_path.read_bytes()
    assert par.manifest_path.read_bytes() == small.manifest_path.read_bytes()
    assert small.expert_success == par.expert_success and 0.0 < small.expert_success <= 1.0


def test_a_small_dataset_spawns_no_worker(
    tmp_path: Path, small: GeneratedDataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Workers that would cost more to start (torch and the simulator imported in each) than
    the work they take are not started: the first job, timed, says the rest is small."""
    started = _count_spawns(monkeypatch)
    same = generate_tworoom(tmp_path / "same", **(SMALL | {"workers": 2}))
    assert started == []
    assert same.dataset_path.read_bytes() == small.dataset_path.read_bytes()
