"""The planning history is an explicit evaluation option recorded in every row (issue 12,
item 5): 1 is the official LeWM evaluation, the default is the model's own history."""

from __future__ import annotations

import pytest

from intact.jobs import dataset_job, evaluate_job, train_job
from intact.planners.direct import DirectPlanner


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("hist")
    dataset_job(root / "data", preset="smoke", seed=0)
    res = train_job(out_dir=root / "ckpt", dataset_dir=root / "data", preset="smoke", seed=0)
    return res.checkpoints[-1].path, root / "data"


def _run(checkpoint, monkeypatch, history):
    ckpt, data = checkpoint
    seen: list[int] = []
    original = DirectPlanner._plan

    def spying(self, ctx):
        seen.append(ctx.z_hist.shape[1])
        assert ctx.a_hist.shape[1] == ctx.z_hist.shape[1] - 1
        return original(self, ctx)

    monkeypatch.setattr(DirectPlanner, "_plan", spying)
    recs = evaluate_job(
        checkpoint=ckpt, dataset_dir=data, planner="direct", episodes=4, history=history
    )
    return recs, seen


def test_history_defaults_to_the_models_and_is_recorded(checkpoint, monkeypatch, tiny_cfg):
    recs, seen = _run(checkpoint, monkeypatch, None)
    assert {r["history"] for r in recs} == {tiny_cfg.history}
    assert max(seen) == tiny_cfg.history


def test_history_one_plans_from_the_current_latent_only(checkpoint, monkeypatch):
    recs, seen = _run(checkpoint, monkeypatch, 1)
    assert {r["history"] for r in recs} == {1}
    assert set(seen) == {1}


@pytest.mark.parametrize("bad", [0, 4, "3", True])
def test_history_outside_the_model_is_refused(checkpoint, monkeypatch, bad):
    with pytest.raises(ValueError, match="history must be an integer in \\[1, 3\\]"):
        _run(checkpoint, monkeypatch, bad)
