"""Task-per-rank training (issue 17): two gloo ranks on loopback train the same two-task
cell as one process, with and without dropout (issue 27), and the shared-state check catches
ranks that drift apart."""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from intact.cells import get_objective
from intact.distributed import TaskRanks
from intact.jobs import dataset_job, train_job
from intact.objectives import compute_losses, skip_draws
from intact.presets import SMOKE, Preset
from orchestrator.executors.train_group import free_port

TASKS = ("pusht", "tworoom")

# The smoke preset trains without dropout; the paper's predictor drops at 0.1, and its masks
# must not depend on which rank draws them.
DROPOUT = replace(SMOKE, model=replace(SMOKE.model, pred_dropout=0.1))


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _leave() -> None:
    """A rank's exit once its work is written and its process group destroyed, without the
    interpreter's finalization. Under a loaded suite, gloo's threads once aborted that
    finalization (SIGABRT, "terminate called without an active exception") after every
    collective had returned: one crash in seven full runs, none in twelve runs of this file
    alone. What the test compares is on disk by then."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _rank(rank: int, world: int, port: int, out: str, dirs: dict[str, str], preset: Preset) -> None:
    os.environ["MASTER_ADDR"], os.environ["MASTER_PORT"] = "127.0.0.1", str(port)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    check = TaskRanks.check_shared

    def spy(self: TaskRanks, modules, epoch: int) -> str:  # noqa: ANN001
        digest = check(self, modules, epoch)  # raises unless every rank's hash is this
        with open(Path(out).with_suffix(f".rank{rank}.jsonl"), "a") as f:
            f.write(json.dumps({"epoch": epoch, "sha256": digest}) + "\n")
        return digest

    TaskRanks.check_shared = spy  # type: ignore[method-assign]
    try:
        train_job(out_dir=out, dataset_dirs=dirs, preset=preset, seed=0, threads=1,
                  ranks=TaskRanks(rank, world))  # fmt: skip
        dist.barrier()  # no rank tears gloo down while another still has work in flight
    finally:
        dist.destroy_process_group()
    _leave()


@pytest.fixture(scope="module")
def dirs(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("dist")
    for t in TASKS:
        dataset_job(root / t, task=t, preset="smoke", seed=0)
    return {t: str(root / t) for t in TASKS}


def test_skip_draws_leaves_the_generator_where_the_losses_leave_it(tiny_cfg):
    from intact.models.world import WorldModel

    for name in ("goal_intact", "lewm"):
        objective = get_objective(name)
        model = WorldModel(tiny_cfg)
        z = torch.randn(4, 4, tiny_cfg.latent_dim)
        a = torch.randn(4, 3, tiny_cfg.block_dim)
        g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        compute_losses(model, objective, z, a, torch.zeros(4, tiny_cfg.block_dim), g1, 16)
        skip_draws(objective, tuple(z.shape), g2, 16)
        assert torch.equal(g1.get_state(), g2.get_state()), name


def test_dropout_masks_follow_their_key_not_the_global_generator():
    from intact.models.attention import KeyedDropout, dropout_keyed
    from intact.models.world import WorldModel

    model = WorldModel(DROPOUT.model).train()
    drops = [m for m in model.modules() if isinstance(m, KeyedDropout)]
    assert drops  # the predictor's attention, MLP and input
    z, c = torch.randn(4, 3, DROPOUT.model.latent_dim), torch.randn(4, 3, DROPOUT.model.latent_dim)
    outs = []
    for global_seed, key in ((1, (0, 5, 1)), (2, (0, 5, 1)), (1, (0, 6, 1)), (1, (0, 5, 0))):
        torch.manual_seed(global_seed)
        with dropout_keyed(model, key, "cpu"):
            outs.append(model.predictor(z, c))
    assert torch.equal(outs[0], outs[1])  # the global generator's state does not matter
    assert not torch.equal(outs[0], outs[2]) and not torch.equal(outs[0], outs[3])
    assert all(m.generator is None for m in drops)  # back on the global generator after
    # without dropout there is nothing to key: no draw, the global generator untouched
    plain = WorldModel(SMOKE.model).train()
    assert not any(isinstance(m, KeyedDropout) for m in plain.modules())
    before = torch.get_rng_state()
    with dropout_keyed(plain, (0, 5, 1), "cpu"):
        plain.predictor(z, c)
    assert torch.equal(before, torch.get_rng_state())


@pytest.mark.parametrize("preset", [SMOKE, DROPOUT], ids=["no-dropout", "dropout-0.1"])
def test_two_ranks_train_what_one_process_trains(dirs, tmp_path, preset):
    one = train_job(out_dir=tmp_path / "one", dataset_dirs=dirs, preset=preset, seed=0, threads=1)
    args = (2, free_port(), str(tmp_path / "two"), dirs, preset)
    mp.spawn(_rank, args=args, nprocs=2, join=True)
    rows = [
        [json.loads(line) for line in Path(tmp_path, d, "metrics.jsonl").read_text().splitlines()]
        for d in ("one", "two")
    ]
    assert len(rows[0]) == len(rows[1]) > 0
    for a, b in zip(*rows, strict=True):
        assert set(a) == set(b)  # every task's terms reach rank 0's rows
        for k, v in a.items():
            assert b[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
    # the shared state was checked at every epoch's end and every rank held the same
    hashes = [_rows(tmp_path / f"two.rank{r}.jsonl") for r in (0, 1)]
    assert hashes[0] == hashes[1] and [h["epoch"] for h in hashes[0]] == [1, 2]
    # two tasks on two ranks: each shared gradient is the same sum of two, in the same order
    for ck in one.checkpoints:
        two = Path(tmp_path, "two", ck.path.name)
        assert two.read_bytes() == ck.path.read_bytes()


def test_ranks_whose_shared_state_differs_fail_with_both_hashes(tmp_path):
    mp.spawn(_drift, args=(2, free_port(), str(tmp_path)), nprocs=2, join=True)
    msgs = {p.read_text() for p in tmp_path.glob("rank*.txt")}
    assert len(msgs) == 1
    (msg,) = msgs
    assert "epoch 3: the shared state differs across ranks (rank 0: " in msg and "rank 1: " in msg


def _drift(rank: int, world: int, port: int, out: str) -> None:
    os.environ["MASTER_ADDR"], os.environ["MASTER_PORT"] = "127.0.0.1", str(port)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        torch.manual_seed(rank)  # each rank its own weights: they disagree
        try:
            TaskRanks(rank, world).check_shared([torch.nn.Linear(3, 2)], epoch=3)
        except RuntimeError as exc:
            Path(out, f"rank{rank}.txt").write_text(str(exc))
    finally:
        dist.destroy_process_group()
    _leave()
