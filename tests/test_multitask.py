"""The shared four-task encoder: one encoder + projector, per-task heads at their own action
dimensions, both tasks' gradients in the shared encoder, separate clipping, one evaluable
model per task in the checkpoint, and the multitask matrix end to end."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from intact.cells import CELLS
from intact.models.multitask import MultiTaskWorldModel
from intact.objectives import compute_losses
from intact.train import TaskData, TrainConfig, load_checkpoint, train_multitask


def _cfgs(tiny_cfg):
    return {"a": replace(tiny_cfg, action_dim=2), "b": replace(tiny_cfg, action_dim=5)}


def _batch(model, cfg, seed):
    g = torch.Generator().manual_seed(seed)
    px = torch.randint(0, 255, (3, 6, 32, 32, 3), dtype=torch.uint8, generator=g)
    a = torch.randn(3, 5, cfg.block_dim, generator=g)
    prev = torch.randn(3, cfg.block_dim, generator=g)
    return px, a, prev


def test_heads_share_the_encoder_and_keep_their_action_dimension(tiny_cfg):
    model = MultiTaskWorldModel(_cfgs(tiny_cfg))
    a, b = model.head("a"), model.head("b")
    assert a.encoder is b.encoder is model.encoder
    assert a.action_embedder.block_dim == 10 and b.action_embedder.block_dim == 25
    assert a.actor.block_dim == 10 and b.actor.block_dim == 25  # never padded to one space
    names = [n for n, _ in model.named_parameters()]
    assert sum(n.startswith("encoder.") for n in names) > 0
    assert not any(".encoder." in n or ".projector." in n for n in names if n.startswith("heads"))
    shared = {id(p) for p in model.shared_parameters()}
    for t in ("a", "b"):
        assert not shared & {id(p) for p in model.task_parameters(t)}
    with pytest.raises(ValueError, match="no head"):
        model.head("c")


def test_a_two_task_step_updates_the_shared_encoder_from_both_tasks(tiny_cfg):
    torch.manual_seed(0)
    cfgs = _cfgs(tiny_cfg)
    model = MultiTaskWorldModel(cfgs)
    enc = list(model.encoder.parameters())
    grads = {}
    for seed, t in enumerate(("a", "b")):
        head = model.head(t)
        px, a, prev = _batch(model, cfgs[t], seed)
        loss = compute_losses(head, CELLS["goal_intact"], head.encode(px), a, prev).total
        grads[t] = torch.autograd.grad(loss, enc + model.task_parameters("a"), allow_unused=True)
    n = len(enc)
    for t in ("a", "b"):
        assert sum(float(g.abs().sum()) for g in grads[t][:n] if g is not None) > 0, t
    # task b's loss reaches no parameter of task a's head
    assert all(g is None or torch.all(g == 0) for g in grads["b"][n:])
    assert not all(
        torch.allclose(ga, gb) for ga, gb in zip(grads["a"][:n], grads["b"][:n], strict=True)
    )


def _task(name: str, action_dim: int, seed: int, episodes: int = 6, length: int = 30):
    rng = np.random.default_rng(seed)
    rows = episodes * length
    return TaskData(
        name=name,
        pixels=rng.integers(0, 255, (rows, 32, 32, 3), dtype=np.uint8),
        actions=rng.normal(size=(rows, action_dim)).astype(np.float32),
        ep_len=np.full(episodes, length, dtype=np.int64),
        ep_offset=np.arange(episodes, dtype=np.int64) * length,
        train_episodes=np.arange(episodes, dtype=np.int64),
        provenance={"task": name, "dataset_sha256": f"sha-{name}"},
    )


def test_multitask_training_writes_one_evaluable_model_per_task(tiny_cfg, tmp_path):
    # task "b" has four times the windows of "a": the epoch runs b's length, "a" cycles
    tasks = [_task("a", 2, 0, episodes=3), _task("b", 5, 1, episodes=12)]
    cfg = TrainConfig(epochs=2, batch_size=8, lr=1e-3, sigreg_projections=16, log_every=1)
    res = train_multitask(
        tasks=tasks,
        model_cfg=tiny_cfg,
        train_cfg=cfg,
        objective=CELLS["goal_intact"],
        seed=0,
        out_dir=tmp_path / "mt",
    )
    windows_b = 12 * (30 - 5 * 5)  # episodes x (length - (frames - 1) * block)
    assert res.steps == 2 * (windows_b // 8)
    last = res.final_metrics
    for t in ("a", "b"):
        assert {f"{t}/forward", f"{t}/local_nll", f"{t}/goal_nll", f"{t}/grad_norm"} <= set(last)
        assert {f"diag/{t}/shared_fraction", f"diag/{t}/grad_cosine"} <= set(last)
    ck = res.checkpoints[-1].path
    ma, meta_a = load_checkpoint(ck, task="a")
    mb, meta_b = load_checkpoint(ck, task="b")
    assert (ma.cfg.action_dim, mb.cfg.action_dim) == (2, 5)
    assert meta_a["dataset_sha256"] == "sha-a" and meta_b["task"] == "b"
    for pa, pb in zip(ma.encoder.parameters(), mb.encoder.parameters(), strict=True):
        assert torch.equal(pa, pb)
    fresh = MultiTaskWorldModel(_cfgs(tiny_cfg))
    moved = [
        not torch.equal(p, q)
        for p, q in zip(ma.encoder.parameters(), fresh.encoder.parameters(), strict=True)
    ]
    assert any(moved), "the shared encoder was trained"
    with pytest.raises(ValueError, match="needs a task"):
        load_checkpoint(ck)
    with pytest.raises(ValueError, match="no head"):
        load_checkpoint(ck, task="c")
    # a second run resumes from the last state and writes nothing new
    again = train_multitask(
        tasks=tasks,
        model_cfg=tiny_cfg,
        train_cfg=cfg,
        objective=CELLS["goal_intact"],
        seed=0,
        out_dir=tmp_path / "mt",
    )
    assert again.resumed_from == 2 and [c.sha256 for c in again.checkpoints] == [
        c.sha256 for c in res.checkpoints
    ]


def test_shared_and_task_parameters_are_clipped_separately(tiny_cfg, tmp_path, monkeypatch):
    groups = []
    real = torch.nn.utils.clip_grad_norm_

    def spy(params, max_norm, *a, **k):
        params = list(params)
        groups.append(len(params))
        return real(params, max_norm, *a, **k)

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    tasks = [_task("a", 2, 0, episodes=3), _task("b", 5, 1, episodes=3)]
    cfg = TrainConfig(epochs=1, batch_size=8, sigreg_projections=16, max_steps_per_epoch=1)
    train_multitask(
        tasks=tasks,
        model_cfg=tiny_cfg,
        train_cfg=cfg,
        objective=CELLS["goal_intact"],
        seed=0,
        out_dir=tmp_path / "c",
    )
    model = MultiTaskWorldModel(_cfgs(tiny_cfg))
    assert groups == [
        len(model.shared_parameters()),
        len(model.task_parameters("a")),
        len(model.task_parameters("b")),
    ]


class _Killed(Exception):
    pass


def test_a_killed_multitask_run_resumes_to_identical_checkpoints(tiny_cfg, tmp_path):
    tasks = [_task("a", 2, 0, episodes=3), _task("b", 5, 1, episodes=6)]
    cfg = TrainConfig(epochs=3, batch_size=8, sigreg_projections=16, max_steps_per_epoch=4)

    def run(out, kill_epoch=None):
        def on_checkpoint(ck):
            if ck.epoch == kill_epoch:
                raise _Killed

        return train_multitask(
            tasks=tasks,
            model_cfg=tiny_cfg,
            train_cfg=cfg,
            objective=CELLS["waypoint_intact"],
            seed=3,
            out_dir=out,
            on_checkpoint=on_checkpoint,
        )

    whole = run(tmp_path / "whole")
    with pytest.raises(_Killed):
        run(tmp_path / "cut", kill_epoch=1)
    resumed = run(tmp_path / "cut")
    assert resumed.resumed_from == 1
    assert [c.sha256 for c in resumed.checkpoints] == [c.sha256 for c in whole.checkpoints]
