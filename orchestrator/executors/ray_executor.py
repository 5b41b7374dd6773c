"""The Ray executor: the same store-decided semantics as the serial executor
(`orchestrator.executors.serial`), fanned out over a local Ray on 127.0.0.1 or a cluster.

This module imports no Ray. Ray reads some settings from the environment when it is
imported, and its workers inherit the driver's: the executor sets them from its own
address (`ray_environment`), then imports `orchestrator.executors.ray_driver`, which holds
the Ray tasks, actors and passes. Nothing else sets Ray's environment (`RAY_ADDRESS` is
read, a Ray Jobs driver is given one, never written).
"""

from __future__ import annotations

import os
from typing import Any

from orchestrator.executors.base import NodeLost, RunOptions, RunReport
from orchestrator.matrix.spec import LoadedMatrix
from orchestrator.store import Store

__all__ = ["NODE_RESTARTS", "NodeLost", "RayExecutor", "run_matrix_ray", "start_ray"]

NODE_RESTARTS = 2  # restarts of a lost Ray node (or reconnections to a cluster) per run


def ray_environment(address: str | None) -> None:
    """Ray's settings, before the first `import ray` of this process: no usage reports;
    and for a local Ray (no address here or in `RAY_ADDRESS`), "127.0.0.1" kept as
    loopback (Ray resolves it to the machine's reachable address unless it is told the
    cluster is this one machine, and reads that when it is imported). A process that
    imported Ray already keeps what it read."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if not (address or os.environ.get("RAY_ADDRESS")):
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


class RayExecutor:
    """Training cells as Ray tasks (Ray Train actors for cells across workers), the jobs of
    each checkpoint as Ray tasks sent as soon as it lands; a lost node is restarted (a
    cluster reconnected) `node_restarts` times."""

    name = "ray"
    can_watch = True  # evaluations land while training runs: a pruner can stop a cell

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        node_restarts: int = NODE_RESTARTS,
    ) -> None:
        self.address = address  # None: a local Ray of this run's own (or RAY_ADDRESS's)
        self.num_cpus = num_cpus  # a local Ray's CPUs; None: this machine's
        self.node_restarts = node_restarts

    def run(
        self, loaded: LoadedMatrix, store: Store, code: str, options: RunOptions | None = None
    ) -> RunReport:
        opts = options or RunOptions()
        ray_environment(self.address)
        from orchestrator.executors import ray_driver

        with store.lock(wait_s=opts.lock_wait_s):
            return ray_driver.run_with_restarts(
                loaded, store, code, address=self.address, num_cpus=self.num_cpus,
                node_restarts=self.node_restarts, log=opts.log, progress=opts.progress,
                tracker=opts.tracker, watcher=opts.watcher,
            )  # fmt: skip


def run_matrix_ray(
    loaded: LoadedMatrix, store: Store, code: str, node_restarts: int = NODE_RESTARTS,
    **options: Any,
) -> RunReport:  # fmt: skip
    """The Ray executor with the matrix's own `executor: {ray: {...}}` options (its
    defaults when the matrix names another executor) and `RunOptions(**options)`: the
    entry point tests call."""
    from orchestrator.executors import RayOptions, matrix_options

    _, chosen = matrix_options(loaded)
    ray_options = chosen if isinstance(chosen, RayOptions) else RayOptions()
    executor = RayExecutor(ray_options.address, ray_options.num_cpus, node_restarts)
    return executor.run(loaded, store, code, RunOptions(**options))


def start_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """A local Ray on 127.0.0.1 with this machine's CPUs, or the cluster at `address`."""
    ray_environment(address)
    from orchestrator.executors import ray_driver

    ray_driver.start_ray(address, num_cpus)


def __getattr__(name: str) -> Any:
    """The driver's other names (`TICK_S`, `EVAL_RETRIES`, `TrainActor`, ...) for callers
    that read them here, imported on first use, after Ray's environment is set."""
    if name.startswith("__"):
        raise AttributeError(name)
    ray_environment(None)
    from orchestrator.executors import ray_driver

    try:
        return getattr(ray_driver, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
