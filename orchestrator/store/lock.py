"""The driver's lock: one driver per store, so two runs never write the same artefacts, and
`holding_lock`, which makes an executor's entry hold it for as long as it runs."""

from __future__ import annotations

import fcntl
import functools
import os
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from orchestrator.store.layout import Layout, StoreError
from orchestrator.store.lease import BucketLease
from orchestrator.store.objstore import is_s3, lock_path

LOCK_FILE = ".lock"  # held by the driver of a run

_Run = TypeVar("_Run", bound=Callable[..., Any])


class Lock(Layout):
    """The store's lock, held by the driver of a run."""

    @contextmanager
    def lock(self, wait_s: float = 0.0) -> Iterator[None]:
        """Holds the store for one driver: a second `intact run` on the same store is
        refused while the first runs (an advisory `flock`, released by the kernel when the
        holder dies, so a killed driver leaves no stale lock), after waiting up to `wait_s`
        for it (a stopped job's driver can take a while to exit). An `s3://` store is leased
        through conditional writes of one object in the bucket (`orchestrator.store.lease`),
        so a second driver on any host is refused. Another object store has no conditional
        writes here: its lock is a local file keyed by the store's URI
        (`objstore.lock_path`), which keeps out a second driver on the same machine only."""
        if is_s3(self.root):
            lease = BucketLease(self.root)
            lease.acquire(wait_s)
            self.lease = lease
            try:
                yield
            finally:
                self.lease = None
                lease.release()
            return
        path = Path(self._p(LOCK_FILE)) if self.local else lock_path(self.root)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        deadline = time.monotonic() + wait_s
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() < deadline:
                        time.sleep(0.5)
                        continue
                    holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
                    waited = f" (waited {wait_s:g} s)" if wait_s else ""
                    raise StoreError(
                        f"store {self.root} is in use by another run ({holder or 'unknown'})"
                        f"{waited}; wait for it to finish, or give this run another store"
                    ) from None
            os.ftruncate(fd, 0)
            info = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%c')}"
            os.pwrite(fd, info.encode(), 0)
            yield
        finally:
            os.close(fd)  # closing the descriptor releases the lock


def holding_lock(run: _Run) -> _Run:
    """Makes an executor's `run(loaded, store, ...)` hold the store's lock while it runs:
    one driver per store; a second one is refused with a `StoreError` naming the first."""

    @functools.wraps(run)
    def locked(
        loaded: Any, store: Lock, *args: Any, lock_wait_s: float = 0.0, **kwargs: Any
    ) -> Any:
        with store.lock(wait_s=lock_wait_s):
            return run(loaded, store, *args, **kwargs)

    return locked  # type: ignore[return-value]
