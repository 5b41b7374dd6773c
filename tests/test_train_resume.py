"""Training restarts from its last epoch checkpoint and ends byte-identical to one
uninterrupted run: checkpoints (whose hashes name evaluations) and metrics rows alike."""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from intact.cells import get_objective
from intact.contract import METRICS_FILE
from intact.train import TrainConfig, state_path, train

EPOCHS = 3


class Killed(Exception):
    """Stands in for the process dying (a Ray task sent again)."""


def _synthetic(n_eps=6, ep=40, res=32, seed=0):
    rng = np.random.default_rng(seed)
    n = n_eps * ep
    pixels = rng.integers(0, 255, size=(n, res, res, 3), dtype=np.uint8)
    actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    ep_len = np.full(n_eps, ep, dtype=np.int64)
    ep_offset = np.arange(n_eps, dtype=np.int64) * ep
    actions[ep_offset + ep - 1] = np.nan
    return pixels, actions, ep_len, ep_offset


DATA = _synthetic()


@pytest.fixture(scope="module")
def model_cfg(tiny_cfg):
    # Dropout on: its masks are drawn from generators keyed by (seed, step, task)
    # (`intact.models.attention.dropout_keyed`), so a resume that restores the wrong step
    # ends with other weights.
    return replace(tiny_cfg, pred_dropout=0.1)


def _run(out, model_cfg, *, seed=0, lr=1e-3, kill_after_epoch=None, kill_at_step=None):
    """A 3 x 3-step run; records which checkpoints and metrics the callbacks were told of."""
    told = {"checkpoints": [], "steps": []}

    def on_checkpoint(ckpt):
        told["checkpoints"].append(ckpt.epoch)
        if ckpt.epoch == kill_after_epoch:
            raise Killed

    def on_metrics(step, epoch, metrics):
        told["steps"].append(step)
        if step == kill_at_step:
            raise Killed

    pixels, actions, ep_len, ep_offset = DATA
    cfg = TrainConfig(
        epochs=EPOCHS,
        batch_size=8,
        lr=lr,
        sigreg_projections=16,
        log_every=1,
        max_steps_per_epoch=3,
    )
    res = train(
        pixels=pixels,
        actions=actions,
        ep_len=ep_len,
        ep_offset=ep_offset,
        train_episodes=np.arange(5),
        model_cfg=model_cfg,
        train_cfg=cfg,
        objective=get_objective("goal_intact"),
        seed=seed,
        out_dir=out,
        provenance={"dataset_sha256": "test"},
        on_metrics=on_metrics,
        on_checkpoint=on_checkpoint,
    )
    return res, told


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / METRICS_FILE).read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, model_cfg):
    """One uninterrupted run: the bytes every resumed run must reproduce."""
    out = tmp_path_factory.mktemp("reference")
    res, told = _run(out, model_cfg)
    assert res.resumed_from == 0 and told["checkpoints"] == [1, 2, 3]
    return out, res


def _assert_same_as_reference(out: Path, res, reference) -> None:
    ref_out, ref = reference
    assert [(c.epoch, c.sha256) for c in res.checkpoints] == [
        (c.epoch, c.sha256) for c in ref.checkpoints
    ]
    for e in range(1, EPOCHS + 1):
        assert _sha(out / f"epoch_{e}.pt") == _sha(ref_out / f"epoch_{e}.pt")
    assert _rows(out) == _rows(ref_out)
    assert res.steps == ref.steps and res.final_metrics == ref.final_metrics


def test_interrupted_run_resumes_to_identical_checkpoints(tmp_path, model_cfg, reference):
    with pytest.raises(Killed):
        _run(tmp_path, model_cfg, kill_after_epoch=1)
    assert not (tmp_path / "epoch_2.pt").exists()
    res, told = _run(tmp_path, model_cfg)
    assert res.resumed_from == 1
    assert told["checkpoints"] == [2, 3]  # only the new ones are announced
    assert told["steps"] == [4, 5, 6, 7, 8, 9]
    _assert_same_as_reference(tmp_path, res, reference)
    # The checkpoint keeps its format: weights and meta only, no optimizer state.
    blob = torch.load(tmp_path / "epoch_3.pt", weights_only=True)
    assert set(blob) == {"format", "state_dict", "meta"}
    state = torch.load(state_path(tmp_path, 3), weights_only=True)
    assert state["step"] == 9 and state["optimizer"]["state"]


@pytest.mark.parametrize("damage", ["truncated_state", "corrupt_checkpoint", "no_sidecar"])
def test_damaged_latest_epoch_falls_back_to_the_previous_one(
    tmp_path, model_cfg, reference, damage
):
    with pytest.raises(Killed):
        _run(tmp_path, model_cfg, kill_after_epoch=2)
    if damage == "truncated_state":
        p = state_path(tmp_path, 2)
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    elif damage == "corrupt_checkpoint":
        p = tmp_path / "epoch_2.pt"
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 0xFF
        p.write_bytes(bytes(data))
    else:
        (tmp_path / "epoch_2.pt.sha256").unlink()
    # What atomic writes of a killed process leave behind.
    (tmp_path / ".epoch_3.pt.tmp-99999").write_bytes(b"half a checkpoint")
    (tmp_path / ".epoch_3.state.pt.tmp-99999").write_bytes(b"half a state")
    res, told = _run(tmp_path, model_cfg)
    assert res.resumed_from == 1
    assert told["checkpoints"] == [2, 3]
    _assert_same_as_reference(tmp_path, res, reference)


@pytest.mark.parametrize("other", [{"seed": 1}, {"lr": 2e-3}])
def test_state_of_another_configuration_is_not_resumed(tmp_path, model_cfg, reference, other):
    with pytest.raises(Killed):
        _run(tmp_path, model_cfg, kill_after_epoch=2, **other)
    res, told = _run(tmp_path, model_cfg)
    assert res.resumed_from == 0
    assert told["checkpoints"] == [1, 2, 3]
    _assert_same_as_reference(tmp_path, res, reference)


def test_finished_run_returns_at_once_with_every_checkpoint(tmp_path, model_cfg, reference):
    ref_out, ref = reference
    out = tmp_path / "done"
    shutil.copytree(ref_out, out)
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    res, told = _run(out, model_cfg)
    assert res.resumed_from == EPOCHS
    assert told == {"checkpoints": [], "steps": []}
    assert [(c.epoch, c.sha256, c.path) for c in res.checkpoints] == [
        (c.epoch, c.sha256, out / c.path.name) for c in ref.checkpoints
    ]
    assert res.steps == ref.steps and res.final_metrics == ref.final_metrics
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before  # nothing written


def test_metrics_rows_of_a_killed_attempt_are_not_duplicated(tmp_path, model_cfg, reference):
    with pytest.raises(Killed):
        _run(tmp_path, model_cfg, kill_at_step=5)  # mid epoch 2, after checkpoint 1 (step 3)
    assert [r["step"] for r in _rows(tmp_path)] == [1, 2, 3, 4, 5]
    with open(tmp_path / METRICS_FILE, "a") as f:
        f.write('{"step": 6, "forw')  # killed in the middle of a line
    res, told = _run(tmp_path, model_cfg)
    assert res.resumed_from == 1 and told["steps"] == [4, 5, 6, 7, 8, 9]
    rows = _rows(tmp_path)
    assert [r["step"] for r in rows] == list(range(1, 10))
    assert all(r["total_steps"] == 9 and r["epoch"] == (r["step"] - 1) // 3 + 1 for r in rows)
    assert {"forward", "sigreg", "total", "lr", "grad_norm"} <= set(rows[0])
    _assert_same_as_reference(tmp_path, res, reference)
