"""The job functions as workers run them, on a local store or on one without a shared disk.

Both executors call these instead of `intact.jobs` directly. On a local store each is the
job function itself, called with the same arguments (the files stay where they always
were). On a remote store (`Store.out_dir` gave a `Destination`, `Store.dataset_input` and
`Store.checkpoint` gave `Published` references):

- a dataset job generates into a node-local temporary folder and publishes it
  (`staging.publish`) under `datasets/<id>/`;
- a training job fetches the last committed epoch (its checkpoint, the ones before it,
  its state and the metrics so far), so a worker that was killed resumes where the bucket
  says it stopped; materialises its datasets from the cache; trains into a node-local work
  folder; and publishes each epoch's checkpoint, sidecar, state and metrics as
  `checkpoints/<id>/epoch_<N>/` as soon as the checkpoint exists (a thread watches the
  folder; the metrics callback and the end of training look too);
- an evaluation reads its checkpoint and dataset through the cache.

The node-local root is `$INTACT_CACHE` (or `<tmp>/intact-cache`) / `node-<ray node id>`
(`node-local` outside Ray), so two Ray nodes on one machine never share a cache or work
folder. The cache holds each content once, under its SHA-256, checked when fetched; it is
never pruned by intact (delete it between runs if disk is short).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow.fs as pafs

from intact.builtin_kinds import DATASET, EVALUATE, TRAIN
from intact.contract import (
    CHECKPOINTS_DIR,
    METRICS_FILE,
    SHA256_SUFFIX,
    checkpoint_name,
    state_name,
)
from intact.data.manifest import sha256_file
from orchestrator.monitor import MetricsTail, step_fraction
from orchestrator.store.objstore import Destination, Published, epoch_dir, open_filesystem
from orchestrator.store.staging import (
    ATTEMPTS_DIR,
    Cache,
    Commit,
    StagingError,
    publish,
    read_commit,
)

if TYPE_CHECKING:
    from orchestrator.store import Store

PUBLISH_TICK_S = 0.5  # how often a training worker looks for a new epoch checkpoint
_CHECKPOINT = re.compile(r"^epoch_(\d+)\.pt$")


# -- the node-local root --------------------------------------------------------------------
def node_root() -> Path:
    """This node's cache and work folders: one per Ray node, even on one machine."""
    base = os.environ.get("INTACT_CACHE") or str(Path(tempfile.gettempdir()) / "intact-cache")
    return Path(base) / f"node-{_node_id()}"


def _node_id() -> str:
    ray = sys.modules.get("ray")  # imported by a Ray worker; never imported here
    if ray is not None and ray.is_initialized():
        with contextlib.suppress(Exception):
            return str(ray.get_runtime_context().get_node_id())
    return "local"


def cache() -> Cache:
    return Cache(node_root() / "blobs")


def _work_dir(prefix: str) -> Path:
    """A fresh node-local folder for one attempt of a job (removed when it ends)."""
    root = node_root() / "work"
    root.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=prefix, dir=root))


def fetch_file(ref: Published) -> Path:
    """The local, hash-checked copy of one committed file (a checkpoint)."""
    if ref.name is None:
        raise ValueError(f"{ref}: a folder, not a file")
    fs, _ = open_filesystem(ref.store)
    return cache().fetch(fs, ref.remote_dir(), ref.commit, ref.name)


def materialise(ref: Published) -> Path:
    """A local folder of a committed artefact (a dataset), built once per node and attempt."""
    fs, _ = open_filesystem(ref.store)
    into = node_root() / "views" / ref.path / ref.commit.attempt
    return cache().materialise(fs, ref.remote_dir(), ref.commit, into)


def job_arg(value: Path | Published) -> str | Published:
    """How the driver hands a worker an input: a local path as text, a remote artefact as
    its reference (the worker fetches it)."""
    return value if isinstance(value, Published) else str(value)


def _as_local(value: Any) -> Any:
    """A `Published` folder as its local view; anything else (a local path) as it is."""
    return str(materialise(value)) if isinstance(value, Published) else value


def _folder_files(folder: Path) -> dict[str, Path]:
    """Every file of a finished job's folder by its name under it (hidden temporaries of
    atomic writes left out)."""
    return {
        p.relative_to(folder).as_posix(): p
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    }


# -- the job functions ---------------------------------------------------------------------
def dataset_job(out_dir: str | Destination, *, config: dict[str, Any], workers: int) -> Any:
    """The dataset kind's `run`, publishing its folder when the store is remote."""
    if not isinstance(out_dir, Destination):
        return DATASET.run(config, out_dir, workers=workers)
    work = _work_dir("dataset-")
    try:
        result = DATASET.run(config, work, workers=workers)
        fs, _ = open_filesystem(out_dir.store)
        publish(fs, out_dir.remote_dir(), _folder_files(work))
        return result
    finally:
        shutil.rmtree(work, ignore_errors=True)


def evaluate_job(
    config: dict[str, Any], *, checkpoint: Any, dataset_dir: Any, threads: int, device: str
) -> list[dict[str, Any]]:
    """The evaluation kind's `run` on local copies of a remote checkpoint and dataset."""
    if isinstance(checkpoint, Published):
        checkpoint = str(fetch_file(checkpoint))
    return EVALUATE.run(
        config, checkpoint=checkpoint, dataset_dir=_as_local(dataset_dir), threads=threads,
        device=device,
    )  # fmt: skip


def kind_job(
    kind: Any,
    config: dict[str, Any],
    *,
    checkpoint: Any,
    dataset_dir: Any,
    threads: int,
    device: str,
    peer_dirs: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """A registered checkpoint kind's `run` (`intact.kinds`) on local copies of a remote
    checkpoint and dataset (and, for a cross-task kind, of the cell's other datasets)."""
    if isinstance(checkpoint, Published):
        checkpoint = str(fetch_file(checkpoint))
    extra = {} if peer_dirs is None else {
        "peer_dirs": {t: str(_as_local(d)) for t, d in peer_dirs.items()}}  # fmt: skip
    return kind.run(
        config, checkpoint=str(checkpoint), dataset_dir=str(_as_local(dataset_dir)),
        threads=threads, device=device, **extra,
    )  # fmt: skip


def train_job(
    *,
    config: dict[str, Any],
    out_dir: str | Destination,
    dataset_dirs: dict[str, Any],
    on_metrics: Callable[[int, int, dict], None] | None = None,
    device: str = "cpu",
    ranks: Any = None,
) -> Any:
    """The training kind's `run`; on a remote store: resumed from the bucket, trained in a
    node-local folder, every epoch published as soon as its checkpoint exists. `ranks`: one
    rank of a task-per-rank group (`orchestrator.executors.train_group`); a rank other than 0 starts
    from rank 0's state and writes nothing, so on a bucket it fetches and publishes nothing."""
    extra = {} if ranks is None else {"ranks": ranks}
    if not isinstance(out_dir, Destination):
        return TRAIN.run(
            config, out_dir=out_dir, dataset_dirs=dataset_dirs, on_metrics=on_metrics,
            device=device, **extra,
        )  # fmt: skip
    fs, _ = open_filesystem(out_dir.store)
    work = _work_dir("train-")
    if ranks is not None and not ranks.writer:
        try:
            local_dirs = {t: _as_local(d) for t, d in dataset_dirs.items()}
            return TRAIN.run(config, out_dir=str(work), dataset_dirs=local_dirs, device=device,
                             ranks=ranks)  # fmt: skip
        finally:
            shutil.rmtree(work, ignore_errors=True)
    try:
        committed = fetch_resume(fs, out_dir.remote_dir(), work)
        local_dirs = {t: _as_local(d) for t, d in dataset_dirs.items()}
        publisher = EpochPublisher(fs, out_dir.remote_dir(), work, committed)

        def published(step: int, epoch: int, metrics: dict) -> None:
            publisher.poll()  # first, so what the caller then reads is in the store
            if on_metrics is not None:
                on_metrics(step, epoch, metrics)

        with publisher.watching():
            result = TRAIN.run(
                config, out_dir=str(work), dataset_dirs=local_dirs, on_metrics=published,
                device=device, **extra,
            )  # fmt: skip
        publisher.poll()
        missing = [c.epoch for c in result.checkpoints if c.epoch not in publisher.done]
        if missing:
            raise RuntimeError(f"{out_dir}: epochs {missing} trained but not published")
        return result
    finally:
        shutil.rmtree(work, ignore_errors=True)


# -- training: resume from and publish to the store -------------------------------------------
def committed_epochs(fs: pafs.FileSystem, remote_dir: str) -> dict[int, Commit]:
    """Epoch -> commit of every published epoch folder of one training job."""
    sel = pafs.FileSelector(remote_dir, allow_not_found=True)
    out: dict[int, Commit] = {}
    for info in fs.get_file_info(sel):
        m = re.fullmatch(r"epoch_(\d+)", info.base_name)
        if m and info.type == pafs.FileType.Directory:
            commit = read_commit(fs, f"{remote_dir}/{info.base_name}")
            if commit is not None and checkpoint_name(int(m[1])) in commit.files:
                out[int(m[1])] = commit
    return out


def _place(src: Path, dest: Path) -> None:
    """A cached file at `dest` in a work folder: a copy (training may rewrite its files)."""
    tmp = dest.with_name(f".{dest.name}.fetch")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dest)


def fetch_resume(fs: pafs.FileSystem, remote_dir: str, work: Path) -> set[int]:
    """Puts what resuming needs into `work`: the checkpoints of epochs 1..N (N the last of
    an unbroken run of committed epochs), epoch N's state and metrics. Returns 1..N, the
    epochs already published. Training checks all of it again before it resumes."""
    commits = committed_epochs(fs, remote_dir)
    store_cache = cache()

    def place(epoch: int, names: list[str]) -> bool:
        """Fetches the files of one epoch into `work`; False if one is missing or damaged
        in the store (that epoch then counts as not published: it is trained again)."""
        folder = f"{remote_dir}/{epoch_dir(epoch)}"
        try:
            for name in names:
                if name in commits[epoch].files:
                    _place(store_cache.fetch(fs, folder, commits[epoch], name), work / name)
        except StagingError:
            return False
        return True

    last = 0
    while last + 1 in commits and place(
        last + 1, [checkpoint_name(last + 1), checkpoint_name(last + 1) + SHA256_SUFFIX]
    ):
        last += 1
    while last and not place(last, [state_name(last), METRICS_FILE]):
        (work / state_name(last)).unlink(missing_ok=True)
        last -= 1  # its state is gone: resume from the epoch before (its checkpoint is here)
    return set(range(1, last + 1))


class EpochPublisher:
    """Publishes each epoch checkpoint that appears in a training work folder, once.

    Training writes an epoch's state, then its checkpoint, then the checkpoint's sidecar,
    each atomically: a sidecar that matches its checkpoint means all three are complete.
    The metrics are published as they are then (their complete lines); a resumed run
    trims what lies past its checkpoint."""

    def __init__(
        self, fs: pafs.FileSystem, remote_dir: str, work: Path, done: set[int] | None = None
    ) -> None:
        self.fs = fs
        self.remote_dir = remote_dir
        self.work = work
        self.done: set[int] = set(done or ())
        self._lock = threading.Lock()
        self._error: BaseException | None = None

    def poll(self) -> list[int]:
        """Publishes the epochs completed since the last call; returns them."""
        with self._lock:
            new = []
            for epoch in self._complete():
                self._publish(epoch)
                self.done.add(epoch)
                new.append(epoch)
            return new

    def _complete(self) -> list[int]:
        found = []
        for p in self.work.iterdir():
            m = _CHECKPOINT.match(p.name)
            if not m or int(m[1]) in self.done:
                continue
            epoch = int(m[1])
            side = p.with_name(p.name + SHA256_SUFFIX)
            if not (side.exists() and (self.work / state_name(epoch)).exists()):
                continue
            words = side.read_text(encoding="utf-8", errors="replace").split()
            if words and words[0] == sha256_file(p):
                found.append(epoch)
        return sorted(found)

    def _publish(self, epoch: int) -> None:
        ck = self.work / checkpoint_name(epoch)
        files = {
            ck.name: ck,
            ck.name + SHA256_SUFFIX: ck.with_name(ck.name + SHA256_SUFFIX),
            state_name(epoch): self.work / state_name(epoch),
        }
        with tempfile.TemporaryDirectory(dir=self.work.parent) as snap:
            metrics = self.work / METRICS_FILE
            if metrics.exists():
                data = metrics.read_bytes()
                copy = Path(snap) / METRICS_FILE
                copy.write_bytes(data[: data.rfind(b"\n") + 1])
                files[METRICS_FILE] = copy
            publish(self.fs, f"{self.remote_dir}/{epoch_dir(epoch)}", files)

    @contextlib.contextmanager
    def watching(self) -> Iterator[None]:
        """Polls in a thread while the block runs; a publishing error is raised at its end
        (the job fails and runs again: nothing half-published is ever visible)."""
        stop = threading.Event()

        def loop() -> None:
            while not stop.wait(PUBLISH_TICK_S):
                try:
                    self.poll()
                except BaseException as exc:  # noqa: BLE001 - handed to the job's thread
                    self._error = exc
                    return

        thread = threading.Thread(target=loop, name="intact-publish", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()
        if self._error is not None:
            raise self._error


# -- the driver's view of a remote training job ----------------------------------------------
class CommittedMetrics:
    """`monitor.MetricsTail` for a remote store: the rows of the newest committed epoch's
    metrics that are newer than the last returned (the driver's tracker and progress bar
    then move per committed epoch rather than per step)."""

    def __init__(self, fs: pafs.FileSystem, remote_dir: str) -> None:
        self.fs = fs
        self.remote_dir = remote_dir
        self.next_epoch = 1
        self.step = 0
        self.last: dict[str, Any] | None = None

    def newest(self) -> tuple[str, Commit] | None:
        """(folder, commit) of the newest epoch committed so far (epochs land in order)."""
        found = None
        while (
            commit := read_commit(self.fs, f"{self.remote_dir}/{epoch_dir(self.next_epoch)}")
        ) is not None:
            found = (f"{self.remote_dir}/{epoch_dir(self.next_epoch)}", commit)
            self.next_epoch += 1
        return found

    def poll(self) -> list[dict[str, Any]]:
        found = self.newest()
        if found is None or METRICS_FILE not in found[1].files:
            return []
        folder, commit = found
        path = f"{folder}/{ATTEMPTS_DIR}/{commit.attempt}/{METRICS_FILE}"
        try:
            with self.fs.open_input_stream(path) as f:
                lines = f.read().decode("utf-8", "replace").splitlines()
        except OSError:
            return []
        rows = []
        for line in lines:
            try:
                row = json.loads(line)
                step = int(row["step"])
            except (ValueError, KeyError, TypeError):
                continue
            if step > self.step:
                rows.append(row)
                self.step = step
        if rows:
            self.last = rows[-1]
        return rows

    @property
    def fraction(self) -> float:
        return step_fraction(self.last)


def metrics_tail(store: Store, train_id: str) -> MetricsTail | CommittedMetrics:
    """What the driver tails for a training job's metrics, on either kind of store."""
    if store.local:
        return MetricsTail(Path(store.artifact_dir(CHECKPOINTS_DIR, train_id)) / METRICS_FILE)
    return CommittedMetrics(store.fs, store.artefact_path(CHECKPOINTS_DIR, train_id))


def last_metrics(store: Store, train_id: str) -> dict[str, Any] | None:
    """The last metrics row a remote store holds for a training job (its newest epoch's)."""
    tail = CommittedMetrics(store.fs, store.artefact_path(CHECKPOINTS_DIR, train_id))
    tail.poll()
    return tail.last


def metrics_file(store: Store, train_id: str) -> Path:
    """A local file of a training job's metrics: the store's own on a local store, the
    newest committed epoch's (fetched into the cache) on a remote one; a path that does
    not exist when there is none yet."""
    if store.local:
        return Path(store.artifact_dir(CHECKPOINTS_DIR, train_id)) / METRICS_FILE
    found = CommittedMetrics(store.fs, store.artefact_path(CHECKPOINTS_DIR, train_id)).newest()
    if found is None or METRICS_FILE not in found[1].files:
        return node_root() / "missing" / train_id / METRICS_FILE
    return cache().fetch(store.fs, found[0], found[1], METRICS_FILE)
