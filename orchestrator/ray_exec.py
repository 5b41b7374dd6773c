"""The Ray executor: the same store-decided semantics as `orchestrator.local`, fanned out.

Training cells run as Ray actors (restarted by Ray if their process dies), evaluation jobs
as coarse Ray tasks submitted as soon as their training cell's checkpoints are in the store
(retried a bounded number of times if a worker dies). An application error fails that job
only: it is recorded in the ledger with its traceback and the rest of the matrix goes on.
The driver resolves names to configs; workers receive resolved objects, never names to
look up, and set torch's threads to the CPUs their job holds.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

# Ray resolves "127.0.0.1" to the machine's reachable address unless it is told the cluster
# is this one machine, and it reads that setting when it is imported. A local run (no
# RAY_ADDRESS; `intact run` sets it from the matrix's executor address) stays on loopback.
if not os.environ.get("RAY_ADDRESS"):
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

import ray  # noqa: E402

from orchestrator.graph import EvalSlot, Job, expand  # noqa: E402
from orchestrator.local import (  # noqa: E402
    RunReport,
    dataset_kwargs,
    ready_evaluation,
    records_meta,
    train_done,
    train_kwargs,
)
from orchestrator.spec import LoadedMatrix, Resources  # noqa: E402
from orchestrator.store import Store  # noqa: E402

Log = Callable[[str], None]
EVAL_RETRIES = 2
TRAIN_RESTARTS = 2


def start_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """A local Ray on 127.0.0.1 with this machine's CPUs, or the cluster at `address`."""
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(
            num_cpus=num_cpus or os.cpu_count() or 1,
            _node_ip_address="127.0.0.1",
            include_dashboard=False,
            log_to_driver=False,
        )


def _threads(res: Resources) -> int:
    return max(1, int(res.cpus))


@ray.remote
def _dataset_task(threads: int, out_dir: str, **kwargs: Any) -> str:
    import torch

    from intact.jobs import dataset_job

    torch.set_num_threads(threads)
    return dataset_job(out_dir, **kwargs).manifest_sha256


@ray.remote(max_restarts=TRAIN_RESTARTS, max_task_retries=TRAIN_RESTARTS)
class TrainActor:
    def __init__(self, threads: int) -> None:
        import torch

        torch.set_num_threads(threads)
        self.threads = threads

    def train(self, **kwargs: Any) -> list[tuple[int, str]]:
        from intact.jobs import train_job

        res = train_job(threads=self.threads, **kwargs)
        return [(c.epoch, c.sha256) for c in res.checkpoints]


@ray.remote(max_retries=EVAL_RETRIES)
def _eval_task(threads: int, store_root: str, job_id: str, meta: dict, **kwargs: Any) -> int:
    import torch

    from intact.jobs import evaluate_job

    torch.set_num_threads(threads)
    recs = evaluate_job(threads=threads, **kwargs)
    Store(store_root).write_records(job_id, recs, meta)
    return len(recs)


def run_matrix_ray(
    loaded: LoadedMatrix, store: Store, code: str, log: Log | None = None
) -> RunReport:
    say = log or (lambda _m: None)
    spec = loaded.spec
    start_ray(spec.executor.ray.address, spec.executor.ray.num_cpus)
    graph = expand(spec, code)
    report = RunReport()
    pending: dict[ray.ObjectRef, tuple[str, str, Any]] = {}  # ref -> (kind, job id, extra)

    def fail(kind: str, job_id: str, exc: BaseException) -> None:
        cause = getattr(exc, "cause", None) or exc
        store.record_failure(job_id, f"{type(cause).__name__}: {cause}", str(exc))
        report.failed.append(job_id)
        say(f"[red]failed[/] {kind} {job_id}: {type(cause).__name__}: {cause}")

    # 1. datasets (every later job needs them)
    ds_dir = {ds.id: store.local_dir("datasets", ds.id) for ds in graph.datasets}
    refs = {}
    for ds in graph.datasets:
        if store.dataset_done(ds.id):
            report.skipped["dataset"] += 1
            continue
        ref = _dataset_task.options(num_cpus=ds.resources.cpus).remote(
            _threads(ds.resources), str(ds_dir[ds.id]), **dataset_kwargs(ds)
        )
        refs[ref] = ds
    for ref, ds in refs.items():
        try:
            ray.get(ref)
            store.clear_failure(ds.id)
            report.ran["dataset"] += 1
        except Exception as exc:
            fail("dataset", ds.id, exc)

    done_evals = store.done_evals()
    slots_of: dict[str, list[EvalSlot]] = {}
    for s in graph.evals:
        slots_of.setdefault(s.train_id, []).append(s)

    def submit_evals(train: Job) -> None:
        for slot in slots_of.get(train.id, []):
            ready = ready_evaluation(slot, store, code, done_evals, report)
            if ready is None:
                continue
            job, checkpoint = ready
            ref = _eval_task.options(
                num_cpus=slot.resources.cpus, num_gpus=slot.resources.gpus
            ).remote(
                _threads(slot.resources),
                store.root,
                job.id,
                records_meta(slot, job),
                checkpoint=str(checkpoint),
                dataset_dir=str(ds_dir[train.inputs["dataset"]]),
                **slot.evaluate_kwargs(),
            )
            pending[ref] = ("evaluate", job.id, None)

    # 2. training cells as actors; evaluations of finished cells go out at once
    for tr in graph.trains:
        if tr.inputs["dataset"] in report.failed:
            continue
        if train_done(graph, tr, store):
            report.skipped["train"] += 1
            submit_evals(tr)
            continue
        actor = TrainActor.options(num_cpus=tr.resources.cpus, num_gpus=tr.resources.gpus).remote(
            _threads(tr.resources)
        )
        ref = actor.train.remote(**train_kwargs(tr, ds_dir[tr.inputs["dataset"]], store))
        pending[ref] = ("train", tr.id, (tr, actor))

    # 3. drain: as each job lands, count it and release what it unblocks
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        ref = ready[0]
        kind, job_id, extra = pending.pop(ref)
        try:
            ray.get(ref)
        except Exception as exc:
            fail(kind, job_id, exc)
            continue
        finally:
            if kind == "train":  # an actor holds its CPUs until it is gone: free them now
                ray.kill(extra[1])
        store.clear_failure(job_id)
        report.ran[kind] += 1
        if kind == "train":
            submit_evals(extra[0])
    return report
