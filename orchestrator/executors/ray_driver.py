"""The driver of a Ray run: the Ray tasks and actors, and the passes over a graph that send
them out (`orchestrator.executors.ray_executor.RayExecutor` is the executor; import this
module through it, which sets Ray's environment first).

Training cells run as Ray tasks in Ray's pooled workers (sent again by Ray if their process
dies; a cell spanning workers is an actor driving Ray Train), evaluation jobs as coarse Ray
tasks submitted as soon as their training cell's checkpoints are in the store
(retried a bounded number of times if a worker dies). An application error fails that job
only: it is recorded in the ledger with its traceback and the rest of the matrix goes on.
The driver resolves names to configs; workers receive resolved objects, never names to
look up, and set torch's threads to the CPUs their job holds (a training job: to the count
its config names, which `orchestrator.executors.serial` uses too, so both write the same bytes).
"""

from __future__ import annotations

import contextlib
import functools
import os
import time
from collections.abc import Callable
from typing import Any

import ray

from intact.builtin_kinds import EVALUATE, TRAIN
from intact.contract import DATASETS_DIR
from intact.kinds import CHECKPOINT_KINDS
from intact.numerics import MODE_VARIABLE, PIN_VARIABLES
from orchestrator.devices import usable_device
from orchestrator.executors import remote
from orchestrator.executors.base import (
    Log,
    NodeLost,
    RunReport,
    Schedule,
    Watcher,
    backfill_tracking,
    dataset_kwargs,
    eval_dataset_dir,
    eval_name,
    eval_params,
    follows,
    kind_inputs,
    observers,
    ready_evaluation,
    ready_slot,
    records_meta,
    slot_name,
    train_done,
    train_kwargs,
    train_name,
    train_params,
    train_tags,
)
from orchestrator.matrix.graph import (
    EvalSlot,
    Job,
    JobGraph,
    KindSlot,
    dataset_inputs,
    expand_matrix,
    longest_first,
    torch_threads,
)
from orchestrator.matrix.spec import LoadedMatrix
from orchestrator.monitor import RunProgress
from orchestrator.store import Store
from orchestrator.store.objstore import Destination
from orchestrator.store.records import matrix_identity
from orchestrator.tracking import Tracker

EVAL_RETRIES = 2
TRAIN_RESTARTS = 2
NODE_RESTARTS = 2  # restarts of a lost Ray node (or reconnections to a cluster) per run
NODE_CHECK_S = 30.0  # how long a system error waits for the cluster to report a live node
# A job lost with its host on a cluster (other nodes alive) is sent again, after a pause
# that grows with each loss: Ray marks a silent node dead only after its missed heartbeats,
# so a job sent at once may land on the dead node again.
HOST_LOSS_RESENDS = 4
HOST_LOSS_PAUSE_S = (2.0, 4.0, 8.0, 16.0)
# Jobs sent but none running while every CPU of the cluster stays free this long are stuck
# (Ray can leave a task waiting forever on a lease from a node that died unannounced) and
# are sent again; the store keeps a job's result once however many copies ran.
STALL_S = 30.0
PROBE_S = 5.0  # how often a driver on a bucket store checks that its endpoint answers
# How long an evaluation may stay pending before the store is asked whether it landed: its
# records can be committed while Ray's answer was lost (a link down as the task ended).
RECONCILE_S = 30.0

# What a job raises when the machinery under it failed rather than its own code. Ray has
# already retried the job (EVAL_RETRIES, TRAIN_RESTARTS); if no node is left, the job is
# not at fault: the run restarts the node and the job runs again.
_SYSTEM_ERRORS = (
    ray.exceptions.LocalRayletDiedError,
    ray.exceptions.NodeDiedError,
    ray.exceptions.RaySystemError,
    ray.exceptions.RayActorError,
    ray.exceptions.WorkerCrashedError,
    ray.exceptions.ObjectLostError,
    ray.exceptions.OwnerDiedError,
)


def _nodes_alive() -> bool:
    try:
        return any(n.get("Alive") for n in ray.nodes())
    except Exception:  # the GCS itself is gone
        return False


def _node_lost(exc: BaseException) -> bool:
    """Whether a job's error means the node went away: the local raylet died, or no node
    is alive within NODE_CHECK_S of the error (the cluster marks a dead node only after
    missed heartbeats, so an error can arrive before the node is known to be dead)."""
    if isinstance(exc, ray.exceptions.LocalRayletDiedError):
        return True
    if not isinstance(exc, _SYSTEM_ERRORS):
        return False
    deadline = time.monotonic() + NODE_CHECK_S
    while time.monotonic() < deadline:
        if not _nodes_alive():
            return True
        time.sleep(1.0)
    return False


def start_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """A local Ray on 127.0.0.1 with this machine's CPUs, or the cluster at `address`."""
    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        # a cluster's workers were started by its own `ray start`: they get this driver's
        # numerics mode and pins (read when a worker imports torch), so they compute the
        # class the jobs' ids ask for (intact.numerics)
        keys = (*PIN_VARIABLES, MODE_VARIABLE)
        env = {k: os.environ[k] for k in keys if os.environ.get(k)}
        extra: dict[str, Any] = {"runtime_env": {"env_vars": env}} if env else {}
        ray.init(address=address, log_to_driver=False, **extra)
    else:
        # Ray Train's workers rendezvous at the address Ray gives their node; a worker asks
        # for it without the driver's `_node_ip_address`, and would get this machine's
        # interface: on one machine Ray's own answer is loopback when this is off
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        # "local": always a new Ray of this run's own, never one that another process
        # (a `ray start`, another test's cluster) left registered on this machine
        ray.init(
            address="local",
            num_cpus=num_cpus or os.cpu_count() or 1,
            _node_ip_address="127.0.0.1",
            include_dashboard=False,
            log_to_driver=False,
        )


# Every task answers (its result, its own seconds): the driver holds the makespan against
# the jobs' own time (`Schedule`), which the time a job spent queued would overstate.


@ray.remote
def _dataset_task(threads: int, out_dir: str | Destination, **kwargs: Any) -> tuple[str, float]:
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(threads)
    sha = remote.dataset_job(out_dir, **kwargs).manifest_sha256
    return sha, time.perf_counter() - t0


@ray.remote(max_retries=TRAIN_RESTARTS)
def _train_task(threads: int, gpus: float, **kwargs: Any) -> tuple[list[tuple[int, str]], float]:
    """A training cell in one of Ray's pooled workers, which the dataset and evaluation
    tasks share: a worker that already imported torch trains the next cell instead of a new
    process importing it again. If its worker dies, Ray runs the task again and it resumes
    from the cell's last committed epoch (`remote.train_job`). `kwargs["threads"]` is the
    job's own, as in the serial executor; the device is the one this task's GPUs give it."""
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(threads)
    res = remote.train_job(device=usable_device(gpus), **kwargs)
    return [(c.epoch, c.sha256) for c in res.checkpoints], time.perf_counter() - t0


@ray.remote(num_cpus=0)
class GroupTrainActor:
    """The driver's handle on a cell that spans workers: it holds no CPU of its own and runs
    Ray Train's `TorchTrainer` over the cell's workers (`orchestrator.executors.train_group`), which
    restarts the group from the last epoch when a worker dies."""

    def train(
        self, job_id: str, workers: int, cpus: float, gpus: float, **kw: Any
    ) -> tuple[list, float]:
        from orchestrator.executors.train_group import ray_train_group

        t0 = time.perf_counter()
        ray_train_group(kw, job_id=job_id, workers=workers, cpus=cpus, gpus=gpus,
                        restarts=TRAIN_RESTARTS)  # fmt: skip
        return [], time.perf_counter() - t0


@ray.remote(max_retries=EVAL_RETRIES)
def _eval_task(
    threads: int, gpus: float, store_root: str, job_id: str, meta: dict, config: dict,
    **kwargs: Any,
) -> tuple[dict[str, float], float]:  # fmt: skip
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(threads)
    recs = remote.evaluate_job(config, threads=threads, device=usable_device(gpus), **kwargs)
    Store(store_root, waits=True).write_records(job_id, recs, meta)
    return EVALUATE.summarize(recs), time.perf_counter() - t0


@ray.remote(max_retries=EVAL_RETRIES)
def _kind_task(
    threads: int, gpus: float, store_root: str, kind: Any, name: str, job_id: str, meta: dict,
    axes: dict, config: dict, checkpoint: Any, inputs: dict[str, Any],
) -> tuple[dict[str, float], float]:  # fmt: skip
    """A job of a registered checkpoint kind; the kind object travels with it (a worker has
    no registry of its own: a kind may be registered by the driver's code only)."""
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(threads)
    rows = remote.kind_job(
        kind, config, checkpoint=checkpoint, **inputs, threads=threads, device=usable_device(gpus)
    )
    Store(store_root, waits=True).write_rows(name, job_id, rows, meta, axes)
    return kind.summarize(rows), time.perf_counter() - t0


TICK_S = 1.0  # how often the driver looks at metrics files and new checkpoints


def run_with_restarts(
    loaded: LoadedMatrix,
    store: Store,
    code: str,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    node_restarts: int = NODE_RESTARTS,
    log: Log | None = None,
    progress: RunProgress | None = None,
    tracker: Tracker | None = None,
    watcher: Watcher | None = None,
) -> RunReport:
    """Run the matrix on Ray; if the Ray node is lost under it (the OOM killer took the
    raylet, a cluster head went away), start a local node again (or reconnect to the
    cluster) up to `node_restarts` times and go on: the store decides what is done, so only
    the jobs that had not landed run again, and none is recorded as failed for it.
    `watcher(slot, job, summary)` hears of every evaluation as it lands and names training
    jobs to stop (a search's pruner): they are killed, and their jobs still to run dropped.
    The caller holds the store's lock."""
    prog, say, trk = observers(loaded.spec, store, log, progress, tracker)
    graph = expand_matrix(loaded, code)
    total = RunReport()
    cluster = bool(address or os.environ.get("RAY_ADDRESS"))
    where = "Ray cluster" if cluster else "local Ray node"
    try:
        if _all_done(graph, store, code, total, prog):
            return total
        schedule = total.schedule = Schedule()
        for attempt in range(node_restarts + 1):
            start_ray(address, num_cpus)
            report = RunReport(schedule=schedule)
            lost: NodeLost | None = None
            try:
                _run_once(loaded, graph, store, code, say, prog, trk, report, watcher)
            except NodeLost as exc:
                lost = exc
                _shutdown()
            total.ran.update(report.ran)
            if attempt == 0:
                total.skipped = report.skipped  # what was done before the run began
            if lost is None:
                total.failed, total.blocked = report.failed, report.blocked
                total.stopped = report.stopped
                return total
            if attempt == node_restarts:
                raise NodeLost(
                    f"the {where} was lost {attempt + 1} times ({lost}); finished jobs "
                    "are in the store, run the same command again to resume"
                ) from None
            say(
                f"[yellow]the {where} was lost[/] ({lost}); "
                f"{'reconnecting' if cluster else 'restarting it'} "
                f"({attempt + 1} of {node_restarts}) and going on"
            )
    finally:
        trk.close()
    raise AssertionError("unreachable")


def _all_done(
    graph: JobGraph, store: Store, code: str, report: RunReport, prog: RunProgress
) -> bool:
    """True when the store holds every job of the matrix (the report then says so): a run
    with nothing to do starts no Ray, whose local node alone costs seconds of both cores."""
    from orchestrator.status import all_done

    counts = all_done(graph, store, code)
    if counts is None:
        return False
    for kind, n in counts.items():
        report.skipped[kind] += n
        prog.stage(kind, n, n)
    return True


def _run_once(
    loaded: LoadedMatrix,
    graph: JobGraph,
    store: Store,
    code: str,
    say: Log,
    prog: RunProgress,
    trk: Tracker,
    report: RunReport,
    watcher: Watcher | None = None,
) -> None:
    """One pass over the graph on the Ray session that is up; raises NodeLost (after
    shutting Ray down) when the node goes away under it."""
    run = _Pass(loaded, graph, store, code, say, prog, trk, report)
    run.watcher = watcher
    t0 = time.perf_counter()
    try:
        run.datasets()  # every later job needs them
        prog.stage("train", len(graph.trains))
        prog.stage("evaluate", len(graph.evals))
        run.start_training()
        prog.advance("evaluate", report.skipped["evaluate"])
        backfill_tracking(trk, store, run.done_before or [], say)
        run.done_before = None
        run.drain()
    except BaseException:  # Ctrl-C, a driver crash or a lost node: stop the workers
        # Shutting Ray down ends every worker; what they had finished is already in the store
        # (atomic renames), what they had not is simply absent and runs again next time.
        # (Cancelling task by task races with tasks that are finishing and can abort Ray.)
        for train_id in run.tails:
            trk.finish_train(train_id, "KILLED")
        _shutdown(run.groups.values())
        raise
    finally:
        run.schedule.close(graph, time.perf_counter() - t0)


class _Pass:
    """The state of one pass: the jobs in flight, the Ray Train actors and the cells'
    metrics tails, and which checkpoints' jobs went out. Training cells run as tasks; the
    jobs of an epoch's checkpoint (evaluations, registered kinds) go out as soon as it
    lands, unless training cells still hold or wait for every CPU: then they are held
    (`held`) and sent, longest first, when a core would otherwise go to them first. Ray does
    not order the tasks of different functions, and an evaluation that takes the core a
    waiting cell needs delays every job of that cell (the critical path). A run with a
    watcher (a search's pruner) sends them at once: the pruner needs them early."""

    def __init__(
        self, loaded: LoadedMatrix, graph: JobGraph, store: Store, code: str, say: Log,
        prog: RunProgress, trk: Tracker, report: RunReport,
    ) -> None:  # fmt: skip
        self.loaded, self.graph, self.store, self.code = loaded, graph, store, code
        self.say, self.prog, self.trk, self.report = say, prog, trk, report
        self.pending: dict[ray.ObjectRef, tuple[str, str, Any]] = {}  # ref -> (kind, id, extra)
        self.groups: dict[str, Any] = {}  # train id -> the Ray Train actor of a group cell
        self.tails: dict[str, tuple[Job, remote.MetricsTail | remote.CommittedMetrics]] = {}
        self.identity = matrix_identity(loaded)
        self.ds_dir: dict[str, Any] = {}
        self.done_evals: set[str] = set()
        self.done_rows: dict[str, set[str]] = {}
        self.evals_of: dict[tuple[str, int], list[EvalSlot]] = {}
        for s in graph.evals:
            self.evals_of.setdefault((s.train_id, s.epoch), []).append(s)
        self.kinds_of: dict[tuple[str, int], list[KindSlot]] = {}
        for k in graph.slots:
            self.kinds_of.setdefault((k.train_id, k.epoch), []).append(k)
        self.submitted: set[tuple[str, int]] = set()
        self.watcher: Watcher | None = None
        # job id -> how to send it again (a job lost with its host), and the losses so far
        self.resend: dict[str, Callable[[], ray.ObjectRef]] = {}
        self.losses: dict[str, int] = {}
        self.deferred: list[tuple[float, str, str, Any]] = []  # (when, kind, id, extra)
        self.idle_since: float | None = None  # since when every CPU was free, jobs pending
        self.probed = time.monotonic()
        self.sent: dict[ray.ObjectRef, float] = {}  # when each pending ref was first seen
        # pending evaluations whose records the last look found in the store (`reconcile`)
        self.in_store: set[ray.ObjectRef] = set()
        self.reconciled = time.monotonic()
        self.schedule = report.schedule if report.schedule is not None else Schedule()
        self.schedule.cores = _cluster_cpus()
        self.cores_read = time.monotonic()
        self.cpus: dict[str, float] = {}  # job id -> the CPUs it holds while it runs
        self.held: list[tuple[float, str, str, Any]] = []  # (cost, kind, id, extra), unsent
        # evaluations an earlier run did, for MLflow's gaps (None once they are filled)
        self.done_before: list[tuple[EvalSlot, Job]] | None = []

    def send(self, kind: str, job_id: str, extra: Any, cost: float, hold: bool) -> None:
        """A job of a checkpoint out to Ray (`resend[job_id]` built), or held (`hold`: the
        training cells fill the cores, see the class)."""
        if hold:
            self.held.append((cost, kind, job_id, extra))
            return
        self.pending[self.resend[job_id]()] = (kind, job_id, extra)

    def holds(self) -> bool:
        """Whether a checkpoint's jobs wait now: no watcher needs them and the training
        cells fill the cores (see the class)."""
        return self.watcher is None and self.cells_fill_cores()

    def cells_fill_cores(self) -> bool:
        """Whether the training cells in flight (or about to be sent again) hold or wait for
        every CPU of the cluster."""
        now = time.monotonic()
        if now - self.cores_read > PROBE_S:  # a cluster's nodes may come and go
            self.schedule.cores = _cluster_cpus() or self.schedule.cores
            self.cores_read = now
        cells = [j for k, j, _ in self.pending.values() if k == "train"]
        cells += [j for _, k, j, _ in self.deferred if k == "train"]
        return sum(self.cpus.get(j, 1.0) for j in cells) >= self.schedule.cores > 0

    def release(self) -> None:
        """The held jobs out to Ray, longest first, once a core is free of training."""
        if not self.held or self.cells_fill_cores():
            return
        for _, kind, job_id, extra in sorted(self.held, key=lambda h: -h[0]):
            self.pending[self.resend[job_id]()] = (kind, job_id, extra)
        self.held.clear()

    def timed(self, kind: str, job_id: str, extra: Any, answer: Any) -> Any:
        """A task's result, its own seconds entered in the schedule."""
        result, seconds = answer
        after = None if kind == "train" else follows(self.graph, extra[0])
        self.schedule.add(kind, job_id, seconds, self.cpus.get(job_id, 1.0), after)
        return result

    def drop(self, ref: ray.ObjectRef) -> tuple[str, str, Any]:
        """A ref out of the pending set, and out of what is remembered about it."""
        self.sent.pop(ref, None)
        self.in_store.discard(ref)
        return self.pending.pop(ref)

    def fail(self, kind: str, job_id: str, exc: BaseException) -> None:
        if _node_lost(exc):
            raise NodeLost(f"{type(exc).__name__} in {kind} {job_id}")
        cause = getattr(exc, "cause", None) or exc
        self.store.record_failure(job_id, f"{type(cause).__name__}: {cause}", str(exc))
        self.report.failed.append(job_id)
        self.say(f"[red]failed[/] {kind} {job_id}: {type(cause).__name__}: {cause}")

    def datasets(self) -> None:
        graph, store, report = self.graph, self.store, self.report
        outs = {ds.id: store.out_dir(DATASETS_DIR, ds.id) for ds in graph.datasets}
        todo = [ds for ds in graph.datasets if not store.dataset_done(ds.id)]
        report.skipped["dataset"] += len(graph.datasets) - len(todo)
        self.prog.stage("dataset", len(graph.datasets), len(graph.datasets) - len(todo))
        refs = {
            _dataset_task.options(num_cpus=ds.resources.cpus).remote(
                torch_threads(ds.resources),
                outs[ds.id],
                **dataset_kwargs(ds),
            ): ds
            for ds in todo
        }
        for ref, ds in refs.items():
            try:
                _, seconds = ray.get(ref)
                self.schedule.add("dataset", ds.id, seconds, ds.resources.cpus)
                store.clear_failure(ds.id)
                report.ran["dataset"] += 1
            except Exception as exc:
                self.fail("dataset", ds.id, exc)
            self.prog.advance("dataset")
        self.ds_dir = {ds.id: store.dataset_input(ds.id) for ds in graph.datasets}
        self.done_evals = store.done_evals()

    def submit(self, train: Job, epoch: int) -> None:
        """Every job of one checkpoint still to run: its registered kinds' and evaluations,
        longest first, so the cheap jobs fill the cores at the end instead of one long CEM
        job running alone (the classic longest-processing-time rule)."""
        store, code = self.store, self.code
        self.submitted.add((train.id, epoch))
        hold = self.holds()
        for slot in sorted(self.kinds_of.get((train.id, epoch), []), key=lambda s: -s.cost):
            ready = ready_slot(slot, store, code, self.done_rows, self.report)
            if ready is None:
                continue
            job, checkpoint = ready
            send = functools.partial(
                _kind_task.options(
                    num_cpus=slot.resources.cpus, num_gpus=slot.resources.gpus
                ).remote,
                torch_threads(slot.resources), slot.resources.gpus, store.root,
                CHECKPOINT_KINDS[slot.kind], slot.kind, job.id,
                records_meta(slot, job, self.identity), slot.axes, slot.config,
                remote.job_arg(checkpoint),
                kind_inputs(CHECKPOINT_KINDS[slot.kind], slot, train, self.ds_dir),
            )  # fmt: skip
            self.resend[job.id] = send
            self.cpus[job.id] = slot.resources.cpus
            self.send(slot.kind, job.id, (slot, job), slot.cost, hold)
        evals = sorted(self.evals_of.get((train.id, epoch), []), key=lambda s: -s.cost)
        for slot in evals:
            ready_e = ready_evaluation(
                slot, store, code, self.done_evals, self.report, self.done_before
            )
            if ready_e is None:
                continue
            job, checkpoint = ready_e
            send = functools.partial(
                _eval_task.options(
                    num_cpus=slot.resources.cpus, num_gpus=slot.resources.gpus
                ).remote,
                torch_threads(slot.resources),
                slot.resources.gpus,
                store.root,
                job.id,
                records_meta(slot, job, self.identity),
                slot.config,
                checkpoint=remote.job_arg(checkpoint),
                dataset_dir=remote.job_arg(eval_dataset_dir(slot, train, self.ds_dir)),
            )
            self.resend[job.id] = send
            self.cpus[job.id] = slot.resources.cpus
            self.send("evaluate", job.id, (slot, job), slot.cost, hold)

    def start_training(self) -> None:
        """A task per cell still to train (an actor for a cell that spans workers), longest
        first; a trained cell's checkpoints release their jobs at once."""
        graph, store, report = self.graph, self.store, self.report
        for tr in longest_first(graph, self.loaded.blocks):
            if any(i in report.failed for i in dataset_inputs(tr).values()):
                continue
            if train_done(graph, tr, store):
                report.skipped["train"] += 1
                self.prog.cell(tr.id, 1.0)
                for epoch in graph.epochs_of(tr.id):
                    self.submit(tr, epoch)
                continue
            kw = train_kwargs(tr, self.ds_dir, store)
            self.trk.start_train(
                tr.id, train_name(tr), train_params(self.loaded.blocks[tr.block], tr), train_tags()
            )
            send = functools.partial(self._send_train, tr, kw)
            self.resend[tr.id] = send
            self.cpus[tr.id] = tr.resources.cpus * TRAIN.workers(tr.config)
            self.pending[send()] = ("train", tr.id, tr)
            self.tails[tr.id] = (tr, remote.metrics_tail(store, tr.id))

    def _send_train(self, tr: Job, kw: dict[str, Any]) -> ray.ObjectRef:
        """A cell's training sent out (from its last committed epoch, if any): a task, or for
        a cell that spans workers a new actor that runs Ray Train."""
        res, workers = tr.resources, TRAIN.workers(tr.config)
        if workers > 1:
            actor = GroupTrainActor.remote()
            ref = actor.train.remote(tr.id, workers, res.cpus, res.gpus, **kw)
            self.groups[tr.id] = actor
            return ref
        return _train_task.options(num_cpus=res.cpus, num_gpus=res.gpus).remote(
            TRAIN.threads(tr.config), res.gpus, **kw
        )

    def end_group(self, train_id: str) -> bool:
        """Kills a cell's Ray Train actor, if it has one (a single-process cell is a task,
        and its worker goes back to Ray's pool when it returns); whether it had one."""
        actor = self.groups.pop(train_id, None)
        if actor is None:
            return False
        with contextlib.suppress(Exception):  # its node may be gone with it
            ray.kill(actor)
        return True

    def watch(self) -> None:
        """Metrics to the bar and MLflow; the jobs of every epoch checkpoint that landed."""
        for train_id, (tr, tail) in list(self.tails.items()):
            rows = tail.poll()
            if rows:
                self.trk.log_metrics(train_id, rows)
                self.prog.cell(train_id, tail.fraction)
            for epoch in self.graph.epochs_of(train_id):
                if (train_id, epoch) in self.submitted:
                    continue
                if ck := self.store.checkpoint(train_id, epoch):
                    self.trk.log_checkpoint(train_id, epoch, ck[1], str(ck[0]))
                    self.submit(tr, epoch)

    def drain(self) -> None:
        """As each job lands, count it and release what it unblocks."""
        while self.pending or self.deferred or self.held:
            self.send_deferred()
            self.release()
            if not self.pending:
                time.sleep(min(TICK_S, max(0.0, self.deferred[0][0] - time.monotonic())))
                continue
            ready, _ = ray.wait(list(self.pending), num_returns=1, timeout=TICK_S)
            self.watch()
            self.trk.flush_due()  # the evaluation runs queued for MLflow
            if time.monotonic() - self.probed > PROBE_S:
                self.store.probe()  # waits (and says so) while a bucket's endpoint is away
                self.probed = time.monotonic()
            if not ready:
                self.check_stall()
                self.reconcile()
                continue
            self.idle_since = None
            kind, job_id, extra = self.drop(ready[0])
            try:
                result = ray.get(ready[0])
            except Exception as exc:
                if self.lost_with_its_host(kind, job_id, extra, exc):
                    continue
                self.fail(kind, job_id, exc)
                self.failed(kind, job_id)
                continue
            self.store.clear_failure(job_id)
            self.report.ran[kind] += 1
            self.landed(kind, job_id, extra, self.timed(kind, job_id, extra, result))

    def lost_with_its_host(self, kind: str, job_id: str, extra: Any, exc: BaseException) -> bool:
        """Whether a job's failure was its host's (a system error while other nodes of the
        cluster live on) and it will be sent again after a pause; the store decides what it
        still has to do (a cell resumes from its last committed epoch). Bounded by
        HOST_LOSS_RESENDS per job, after which it fails as any job does."""
        if not isinstance(exc, _SYSTEM_ERRORS) or isinstance(
            exc, ray.exceptions.LocalRayletDiedError
        ):
            return False
        tries = self.losses.get(job_id, 0)
        if tries >= HOST_LOSS_RESENDS or job_id not in self.resend or not _nodes_alive():
            return False
        self.losses[job_id] = tries + 1
        pause = HOST_LOSS_PAUSE_S[min(tries, len(HOST_LOSS_PAUSE_S) - 1)]
        if kind == "train":
            self.end_group(job_id)
        self.say(
            f"[yellow]lost with its host[/] {kind} {job_id} ({type(exc).__name__}); sending "
            f"it again in {pause:g} s ({tries + 1} of {HOST_LOSS_RESENDS})"
        )
        self.deferred.append((time.monotonic() + pause, kind, job_id, extra))
        self.deferred.sort(key=lambda d: d[0])
        return True

    def check_stall(self) -> None:
        """Sends again every pending job once none has run for STALL_S while the whole
        cluster's CPUs were free (see STALL_S)."""
        try:
            total = ray.cluster_resources().get("CPU", 0.0)
            free = ray.available_resources().get("CPU", 0.0)
        except Exception:  # the GCS is away: the node-loss path decides
            return
        now = time.monotonic()
        if total <= 0 or free < total:
            self.idle_since = None
            return
        if self.idle_since is None:
            self.idle_since = now
            return
        if now - self.idle_since < STALL_S:
            return
        self.idle_since = None
        stuck = [(ref, v) for ref, v in self.pending.items() if v[1] in self.resend]
        self.say(
            f"[yellow]{len(stuck)} job(s) sent but none running for {STALL_S:g} s while every "
            "CPU of the cluster is free[/]: sending them again"
        )
        for ref, (kind, job_id, extra) in stuck:
            self.drop(ref)
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
            if kind == "train":
                self.end_group(job_id)
            self.pending[self.resend[job_id]()] = (kind, job_id, extra)

    def reconcile(self) -> None:
        """Evaluations pending for RECONCILE_S whose records the store holds have landed,
        whatever Ray says: their answer was lost on the way (the store decides what is
        done). Counted once, from the committed rows; the ref is dropped.

        A task commits its records and then returns, so a look can fall between the two:
        records seen for the first time mark the ref, and it is landed only if it is still
        unanswered at the next look (RECONCILE_S / 3 or more later), never in a healthy
        run."""
        now = time.monotonic()
        if now - self.reconciled < RECONCILE_S / 3:
            return
        self.reconciled = now
        old = [
            ref for ref, (kind, _, _) in self.pending.items()
            if kind == "evaluate" and now - self.sent.setdefault(ref, now) > RECONCILE_S
        ]  # fmt: skip
        if not old:
            return
        done = self.store.done_evals()
        for ref in old:
            kind, job_id, extra = self.pending[ref]
            if job_id not in done:
                continue
            if ref not in self.in_store:
                self.in_store.add(ref)  # its answer may be on the way
                continue
            self.drop(ref)
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)
            rows = self.store.read_records({job_id}).to_pylist()
            self.say(f"[yellow]landed without Ray's answer[/] {kind} {job_id}: its records "
                     "are in the store")  # fmt: skip
            self.store.clear_failure(job_id)
            self.report.ran[kind] += 1
            self.schedule.untimed += 1
            self.landed(kind, job_id, extra, EVALUATE.summarize(rows))

    def send_deferred(self) -> None:
        now = time.monotonic()
        while self.deferred and self.deferred[0][0] <= now:
            _, kind, job_id, extra = self.deferred.pop(0)
            train_id = job_id if kind == "train" else getattr(extra[0], "train_id", None)
            if train_id in self.report.stopped:
                continue
            self.pending[self.resend[job_id]()] = (kind, job_id, extra)

    def stop(self, train_id: str) -> None:
        """Stops a training job on a watcher's word: its task cancelled (its worker killed)
        or its Ray Train actor killed, its checkpoints' jobs not sent (those in flight
        cancelled), counted as stopped, not failed."""
        if train_id in self.report.stopped:
            return
        self.report.stopped.append(train_id)
        for ref, (kind, job_id, extra) in list(self.pending.items()):
            if (kind == "train" and job_id == train_id) or (
                kind != "train" and getattr(extra[0], "train_id", None) == train_id
            ):
                self.drop(ref)
                if kind == "train":
                    self.trk.finish_train(train_id, "KILLED")
                    if self.end_group(train_id):
                        continue
                ray.cancel(ref, force=True)  # its worker killed: Ray sends it no more
        self.tails.pop(train_id, None)
        self.held = [h for h in self.held if h[3][0].train_id != train_id]
        for epoch in self.graph.epochs_of(train_id):
            self.submitted.add((train_id, epoch))

    def failed(self, kind: str, job_id: str) -> None:
        if kind == "train":
            self.trk.finish_train(job_id, "FAILED")
            left = [e for e in self.graph.epochs_of(job_id) if (job_id, e) not in self.submitted]
            self.report.blocked += sum(
                len(self.evals_of.get((job_id, e), [])) + len(self.kinds_of.get((job_id, e), []))
                for e in left
            )
            self.tails.pop(job_id, None)
            self.end_group(job_id)
        elif kind == "evaluate":
            self.prog.advance("evaluate")

    def landed(self, kind: str, job_id: str, extra: Any, result: Any) -> None:
        trk = self.trk
        if kind == "train":
            self.end_group(job_id)
            self.watch()  # the last rows and checkpoints before the cell leaves the watch list
            self.tails.pop(job_id, None)
            self.prog.cell(job_id, 1.0)
            for epoch in self.graph.epochs_of(job_id):
                if (job_id, epoch) not in self.submitted:
                    self.submit(extra, epoch)
            trk.finish_train(job_id, "FINISHED")
        elif kind == "evaluate":
            slot, job = extra
            self.prog.advance("evaluate")
            trk.log_eval(slot.train_id, job_id, eval_name(slot), eval_params(slot, job), result)
            if self.watcher is not None:
                for train_id in self.watcher(slot, job, result):
                    self.stop(train_id)
        else:  # a registered checkpoint kind's job
            slot, job = extra
            trk.log_eval(
                slot.train_id, job_id, slot_name(slot), eval_params(slot, job), result, kind=kind
            )


def _cluster_cpus() -> float:
    try:
        return float(ray.cluster_resources().get("CPU", 0.0))
    except Exception:  # the GCS is away: the node-loss path decides
        return 0.0


def _shutdown(actors: Any = ()) -> None:
    """End this driver's Ray session, killing its actors first where Ray still can."""
    for actor in actors:
        with contextlib.suppress(Exception):  # its node may be gone with it
            ray.kill(actor)
    ray.shutdown()
