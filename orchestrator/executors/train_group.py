"""A training cell that spans workers: one task-per-rank group (`intact.distributed`), on Ray
Train's `TorchTrainer` under the Ray executor, on local processes under `--local`.

Every rank runs the training kind with its place in the group; rank 0 writes the store's
files (checkpoints, resume state, metrics) exactly where a one-process cell writes them, so
the driver watches them and fans evaluations out per epoch as before. A killed worker makes
Ray Train restart the group (up to `restarts` times); each rank then starts from rank 0's
last epoch. Process groups rendezvous on loopback for a local Ray (`start_ray`)."""

from __future__ import annotations

import os
import socket
import tempfile
from typing import Any

from intact.builtin_kinds import TRAIN
from orchestrator.executors import remote


def run_rank(rank: int, world: int, kw: dict[str, Any], device: str) -> None:
    """One rank's share of the cell, over an initialised default process group. Ranks other
    than 0 write nothing of the store's (on a bucket they publish nothing either)."""
    import torch

    torch.set_num_threads(TRAIN.threads(kw["config"]))
    remote.train_job(device=device, ranks=TRAIN.ranks(rank, world), **kw)


def _ray_train_loop(cfg: dict[str, Any]) -> None:
    import ray.train

    from orchestrator.devices import usable_device

    ctx = ray.train.get_context()
    run_rank(ctx.get_world_rank(), ctx.get_world_size(), cfg["kw"], usable_device(cfg["gpus"]))


def ray_train_group(
    kw: dict[str, Any], *, job_id: str, workers: int, cpus: float, gpus: float, restarts: int
) -> None:
    """Trains the cell on `workers` Ray Train workers of `cpus` (and `gpus`) each: gloo on
    CPU, NCCL on GPU. Raises what the group last raised once its restarts are spent."""
    from ray.train import FailureConfig, RunConfig, ScalingConfig
    from ray.train.torch import TorchConfig, TorchTrainer

    resources: dict[str, float] = {"CPU": cpus}
    if gpus > 0:
        resources["GPU"] = gpus
    trainer = TorchTrainer(
        _ray_train_loop,
        train_loop_config={"kw": kw, "gpus": gpus},
        scaling_config=ScalingConfig(
            num_workers=workers, use_gpu=gpus > 0, resources_per_worker=resources
        ),
        torch_config=TorchConfig(backend="nccl" if gpus > 0 else "gloo"),
        run_config=RunConfig(
            name=job_id,
            # Ray Train's own bookkeeping only: the cell's files go to the store
            storage_path=os.path.join(tempfile.gettempdir(), "intact-ray-train"),
            failure_config=FailureConfig(max_failures=restarts),
        ),
    )
    result = trainer.fit()
    if result.error is not None:
        raise result.error


def free_port() -> int:
    """A free TCP port on loopback, for a process group's rendezvous."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _local_rank(rank: int, world: int, port: int, kw: dict[str, Any], device: str) -> None:
    import torch.distributed as dist

    os.environ["MASTER_ADDR"], os.environ["MASTER_PORT"] = "127.0.0.1", str(port)
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        run_rank(rank, world, kw, device)
        dist.barrier()  # no rank tears gloo down while another still has work in flight
    finally:
        dist.destroy_process_group()


def local_train_group(kw: dict[str, Any], *, workers: int, device: str = "cpu") -> None:
    """Trains the cell on `workers` local processes (gloo on 127.0.0.1), for `--local`."""
    import torch.multiprocessing as mp

    mp.spawn(_local_rank, args=(workers, free_port(), kw, device), nprocs=workers, join=True)
