import numpy as np
import pytest
import torch

from intact.cells import get_objective
from intact.data.windows import build_windows, gather_window
from intact.train import TrainConfig, load_checkpoint, lr_factor, train


def _synthetic(n_eps=6, ep=40, res=32, seed=0):
    rng = np.random.default_rng(seed)
    n = n_eps * ep
    pixels = rng.integers(0, 255, size=(n, res, res, 3), dtype=np.uint8)
    actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    ep_len = np.full(n_eps, ep, dtype=np.int64)
    ep_offset = np.arange(n_eps, dtype=np.int64) * ep
    actions[ep_offset + ep - 1] = np.nan  # the public layout: no action on the last row
    return pixels, actions, ep_len, ep_offset


def _run(tmp, seed, tiny_cfg, objective="goal_intact", epochs=2, on_metrics=None):
    pixels, actions, ep_len, ep_offset = _synthetic()
    cfg = TrainConfig(epochs=epochs, batch_size=8, lr=1e-3, sigreg_projections=16, log_every=1)
    return train(
        pixels=pixels,
        actions=actions,
        ep_len=ep_len,
        ep_offset=ep_offset,
        train_episodes=np.arange(5),
        model_cfg=tiny_cfg,
        train_cfg=cfg,
        objective=get_objective(objective),
        seed=seed,
        out_dir=tmp,
        on_metrics=on_metrics,
    )


def test_windows_stay_inside_episodes():
    _, actions, ep_len, ep_offset = _synthetic()
    idx = build_windows(ep_len, ep_offset, np.arange(6), frames=6, block=5)
    ep_of = np.searchsorted(ep_offset, idx.starts, side="right") - 1
    assert np.all(idx.starts + 25 < ep_offset[ep_of] + ep_len[ep_of])
    px = np.arange(len(actions))[:, None, None, None] * np.ones((1, 1, 1, 3), dtype=np.int64)
    frames, acts, prev = gather_window(px, actions, idx, np.arange(len(idx.starts)), 6, 5)
    assert np.isfinite(acts).all() and np.isfinite(prev).all()
    assert np.all(frames[:, 1, 0, 0, 0] - frames[:, 0, 0, 0, 0] == 5)
    assert np.all(prev[~idx.has_prev] == 0)


def test_lr_warmup_then_cosine_to_zero():
    assert lr_factor(0, 100, 10, "cosine") == pytest.approx(0.1)
    assert lr_factor(9, 100, 10, "cosine") == pytest.approx(1.0)
    assert lr_factor(10, 100, 10, "cosine") == pytest.approx(1.0)
    assert lr_factor(99, 100, 10, "cosine") < 0.01
    assert lr_factor(50, 100, 10, "constant") == 1.0


def test_same_seed_same_checkpoint_hash(tmp_path, tiny_cfg):
    a = _run(tmp_path / "a", 0, tiny_cfg)
    b = _run(tmp_path / "b", 0, tiny_cfg)
    c = _run(tmp_path / "c", 1, tiny_cfg)
    assert [k.sha256 for k in a.checkpoints] == [k.sha256 for k in b.checkpoints]
    assert a.checkpoints[-1].sha256 != c.checkpoints[-1].sha256
    assert [k.epoch for k in a.checkpoints] == [1, 2]
    assert (tmp_path / "a" / "epoch_1.pt.sha256").read_text().split()[0] == a.checkpoints[0].sha256


def test_checkpoint_loads_weights_only_with_its_config(tmp_path, tiny_cfg):
    res = _run(tmp_path, 3, tiny_cfg, objective="lewm", epochs=1)
    model, meta = load_checkpoint(res.checkpoints[0].path)
    assert model.actor is None  # lewm: no actor at all, even though the preset had one
    assert meta["objective"]["name"] == "lewm" and meta["seed"] == 3 and meta["epoch"] == 1
    assert meta["deterministic"] and meta["attention"] == "math"
    assert torch.all(model.action_std > 0)


def test_losses_go_to_the_callback_not_stdout(tmp_path, tiny_cfg, capsys):
    seen = []
    _run(tmp_path, 0, tiny_cfg, epochs=1, on_metrics=lambda s, e, m: seen.append((s, e, m)))
    assert seen and {"forward", "sigreg", "local_nll", "goal_nll", "total", "lr"} <= set(seen[0][2])
    assert all(np.isfinite(v) for _, _, m in seen for v in m.values())
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""


def test_training_reduces_the_loss(tmp_path, tiny_cfg):
    seen = []
    _run(tmp_path, 0, tiny_cfg, epochs=4, on_metrics=lambda s, e, m: seen.append(m["forward"]))
    assert np.mean(seen[-3:]) < np.mean(seen[:3])
