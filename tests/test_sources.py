"""Every task's data goes through the same generator: layout, exact re-rendering of stored
rows, corrected-protocol pairs, and an evaluation on the task's own environment."""

from __future__ import annotations

import numpy as np
import pytest
import torch  # noqa: F401 - before any MuJoCo GL context (the reverse order crashed)

from intact.data.collect import generate_dataset
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.tasks import SOURCES, TASKS, make_source, source_factory

TINY = {"reacher": {}, "cube": {"style": "goal"}, "pusht": {}}


@pytest.fixture(scope="module", params=sorted(TINY))
def tiny(request, tmp_path_factory):
    task = request.param
    out = tmp_path_factory.mktemp(task)
    g = generate_dataset(
        source_factory(task, **TINY[task]),
        out,
        episodes=3,
        resolution=32,
        seed=0,
        max_steps=40,
        pairs_per_seed=2,
    )
    return task, g


def test_layout_and_stored_frames_rerender_exactly(tiny):
    task, g = tiny
    ds = EpisodeDataset(g.dataset_path)
    assert ds.attrs["task"] == task and ds["pixels"].shape[1:] == (32, 32, 3)
    n = int(ds.ep_len.sum())
    assert ds["state"].shape[0] == n and ds["action"].shape[0] == n
    last = ds.ep_offset + ds.ep_len - 1
    assert (
        np.isnan(ds["action"][last]).all() and not np.isnan(np.delete(ds["action"], last, 0)).any()
    )
    env = TASKS[task](resolution=32)
    for row in (0, n // 2, n - 1):
        assert np.array_equal(env.render_state(ds["state"][row]), ds["pixels"][row])


def test_corrected_pairs_are_not_solved_at_the_start(tiny):
    task, g = tiny
    man = load_manifest(g.manifest_path)
    states = EpisodeDataset(g.dataset_path)["state"]
    module = __import__(f"intact.tasks.{task}", fromlist=["success"])
    for protocol in ("moderate", "strict"):
        if man.eval_pairs[protocol].unavailable:
            continue
        for rows in man.eval_pairs[protocol].seeds.values():
            for s, goal in rows:
                assert not module.success(states[s], states[goal], protocol)
    assert man.raw["generator_config"]["task"] == task
    assert 0.0 <= man.raw["generator_config"]["expert_success"] <= 1.0


def test_every_registered_task_has_a_source():
    assert set(SOURCES) <= set(TASKS)
    with pytest.raises(ValueError, match="allowed"):
        make_source("nope")


def test_train_and_evaluate_on_the_task_with_its_own_action_space(tiny, toy_preset, tmp_path):
    from intact.jobs import evaluate_job, train_job
    from intact.train import load_checkpoint

    task, g = tiny
    res = train_job(
        dataset_dir=g.manifest_path.parent,
        out_dir=tmp_path / "ck",
        preset=toy_preset,
        objective="goal_intact",
        seed=0,
    )
    model, meta = load_checkpoint(res.checkpoints[-1].path)
    action_dim = TASKS[task](resolution=32).action_space.shape[0]
    assert model.cfg.action_dim == action_dim and meta["task"] == task
    recs = evaluate_job(
        checkpoint=res.checkpoints[-1].path,
        dataset_dir=g.manifest_path.parent,
        planner="direct",
        protocol="strict",
        episodes=2,
    )
    hold = TASKS[task].HOLDS["strict"]
    assert [r["hold"] for r in recs] == [hold, hold] and {r["task"] for r in recs} == {task}


def test_every_task_declares_its_protocols_and_holds():
    """The matrix validation and the evaluator read these class attributes."""
    from intact.evaluation import EVALUATOR_VERSIONS

    for name in TASKS:
        env = TASKS[name]
        assert set(env.PROTOCOLS) == set(EVALUATOR_VERSIONS), name
        assert set(env.HOLDS) == set(env.PROTOCOLS) and env.HOLDS["official"] == 1, name
