"""The shared projector's BatchNorm under multitask training: each task head keeps its own
running statistics, so eval mode normalises a task's latents as training did.

Why it matters: training calls the shared projector once per task per step, so every task
trains under its own batch statistics; one running average blended over TwoRoom and
Reacher put the eval latents more than 100x their norm away from the train-mode ones.
The measure here is ||z_eval - z_train|| / ||z_train|| on a fixed batch of a task's
training frames, against the same measure of a single-task cell trained the same way."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch  # before any MuJoCo GL context (the reverse order crashed)

from intact.cells import CELLS
from intact.data.collect import generate_dataset
from intact.jobs.train import task_data
from intact.models.multitask import MultiTaskWorldModel, head_config
from intact.presets import SMOKE
from intact.tasks import source_factory
from intact.train import TrainConfig, load_checkpoint, train, train_multitask

TASKS = ("reacher", "tworoom")
# 6 epochs of the longest loader at 8 windows: 120 steps (TwoRoom's 60 single-task), long
# enough for BatchNorm's running statistics (momentum 0.1) to settle
TRAIN = TrainConfig(
    epochs=6, batch_size=8, lr=1e-3, sigreg_projections=32, log_every=1000, diagnostics=False
)
# multitask relative norm <= FACTOR x the single-task one + SLACK, per task; measured
# (one thread) multitask / single-task 0.081 / 0.184 on Reacher and 0.241 / 0.792 on
# TwoRoom; 114.07 and 211.50 multitask with one running average blended over both tasks
FACTOR, SLACK = 1.5, 0.05


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("bn")
    datas = {}
    for task in TASKS:
        d = root / "data" / task
        generate_dataset(
            source_factory(task), d, episodes=12, resolution=32, seed=0, max_steps=40,
            pairs_per_seed=2,
        )  # fmt: skip
        datas[task] = task_data(d, SMOKE.model, SMOKE.name)
    # one thread: on shared cores two contending threads made these runs 5x slower
    common = dict(
        model_cfg=SMOKE.model, train_cfg=TRAIN, objective=CELLS["goal_intact"], seed=0, threads=1
    )
    threads = torch.get_num_threads()
    try:
        multi = train_multitask(tasks=list(datas.values()), out_dir=root / "mt", **common)
        single = {
            t: train(
                pixels=d.pixels,
                actions=d.actions,
                ep_len=d.ep_len,
                ep_offset=d.ep_offset,
                train_episodes=d.train_episodes,
                out_dir=root / f"st_{t}",
                **common,
            )
            for t, d in datas.items()
        }
    finally:
        torch.set_num_threads(threads)  # training sets it process-wide
    return datas, multi, single


def _frames(d, count: int = 64) -> torch.Tensor:
    """A fixed batch of training frames spread over the task's train episodes."""
    rows = np.concatenate(
        [np.arange(d.ep_offset[e], d.ep_offset[e] + d.ep_len[e]) for e in d.train_episodes]
    )
    rows = np.sort(rows[:: max(1, len(rows) // count)][:count])
    return torch.from_numpy(np.asarray(d.pixels[rows]))


def _relative_gap(model, px: torch.Tensor) -> float:
    """||z_eval - z_train|| / ||z_train||, on a copy so the train-mode pass moves no buffer."""
    model = copy.deepcopy(model)
    with torch.no_grad():
        z_eval = model.eval().encode(px)
        z_train = model.train().encode(px)
    return float((z_eval - z_train).norm() / z_train.norm())


def test_each_task_evaluates_under_its_own_batchnorm_statistics(trained):
    datas, multi, single = trained
    ck = multi.checkpoints[-1].path
    blob = torch.load(ck, weights_only=True)
    meta = load_checkpoint(ck, task=TASKS[0])[1]
    cfgs = {t: head_config({t: v["model"] for t, v in meta["tasks"].items()}, t) for t in TASKS}
    in_memory = MultiTaskWorldModel(cfgs)
    in_memory.load_state_dict(blob["state_dict"], strict=True)
    in_memory.eval()
    gaps = {}
    for t in TASKS:
        px = _frames(datas[t])
        head, _ = load_checkpoint(ck, task=t)
        plain, _ = load_checkpoint(single[t].checkpoints[-1].path)
        gaps[t] = (_relative_gap(head, px), _relative_gap(plain, px))
        with torch.no_grad():  # the loaded head is the in-memory one, bit for bit
            assert torch.equal(head.encode(px), in_memory.head(t).encode(px)), t
    for t, (mt, st) in gaps.items():
        print(f"{t}: relative eval/train gap multitask {mt:.4f}, single-task {st:.4f}")
        assert mt <= FACTOR * st + SLACK, f"{t}: multitask {mt:.4f} vs single-task {st:.4f}"


def test_each_head_counts_only_its_own_batches(trained):
    _, multi, _ = trained
    state = torch.load(multi.checkpoints[-1].path, weights_only=True)["state_dict"]
    for t in TASKS:  # one projector call per task per step
        assert int(state[f"heads.{t}.projector.num_batches_tracked"]) == multi.steps
    a, b = (state[f"heads.{t}.projector.running_mean"] for t in TASKS)
    assert not torch.allclose(a, b)
    assert not any(k.startswith("projector.bn.running") for k in state)


def test_a_head_matches_a_plain_batchnorm_model_in_train_and_eval(tiny_cfg):
    """TaskProjector computes what nn.BatchNorm1d does: a plain WorldModel given the
    head's state gives the same latents and the same buffer updates, step after step."""
    from intact.models.multitask import TaskProjector, head_state_dict
    from intact.models.world import WorldModel

    torch.manual_seed(0)
    cfgs = {"a": tiny_cfg, "b": tiny_cfg}
    model = MultiTaskWorldModel(cfgs)
    head = model.head("a")
    assert isinstance(head.projector, TaskProjector)
    plain = WorldModel(tiny_cfg)
    plain.load_state_dict(head_state_dict(model.state_dict(), "a"), strict=True)
    g = torch.Generator().manual_seed(1)
    model.train()
    plain.train()
    with torch.no_grad():
        for _ in range(3):
            px = torch.randint(0, 255, (12, 32, 32, 3), dtype=torch.uint8, generator=g)
            assert torch.equal(head.encode(px), plain.encode(px))
        for name in ("running_mean", "running_var", "num_batches_tracked"):
            assert torch.equal(getattr(head.projector, name), getattr(plain.projector.bn, name))
        assert int(model.head("b").projector.num_batches_tracked) == 0  # b saw no batch
        model.eval()
        plain.eval()
        assert torch.equal(head.encode(px), plain.encode(px))
    # buffers are not parameters: the shared projector's appear once, under projector.*
    names = [n for n, _ in model.named_parameters()]
    assert len(names) == len(set(id(p) for p in model.parameters()))
    assert not any(n.startswith("heads.") and ".projector." in n for n in names)
    shared = {id(p) for p in model.shared_parameters()}
    assert {id(p) for p in model.projector.parameters()} <= shared
    assert not shared & {id(p) for p in model.task_parameters("a")}
    assert head.backbone_parameters() == plain.backbone_parameters()


def test_a_checkpoint_with_blended_statistics_still_loads(tiny_cfg):
    """A multitask state dict from before the heads had their own statistics keeps its
    shared `projector.bn.*` buffers."""
    from intact.models.multitask import BN_STATS, head_state_dict
    from intact.models.world import WorldModel

    state = MultiTaskWorldModel({"a": tiny_cfg, "b": tiny_cfg}).state_dict()
    old = {
        k: v for k, v in state.items() if not k.endswith(tuple(f"projector.{n}" for n in BN_STATS))
    }
    old |= {f"projector.bn.{n}": state[f"heads.a.projector.{n}"] + 1 for n in BN_STATS}
    WorldModel(tiny_cfg).load_state_dict(head_state_dict(old, "b"), strict=True)
    assert torch.equal(
        head_state_dict(old, "b")["projector.bn.running_mean"], torch.ones(tiny_cfg.proj_hidden)
    )
