"""Riding out an object store that goes away: every call a store on S3 makes waits with
backoff while the endpoint does not answer, says so on the log, and goes on when it does.

pyarrow's own retries last seconds (`objstore.RETRIES` attempts), which is right for a
mistyped endpoint at start-up, where one clear line beats a minute of waiting, and wrong
for an endpoint that stops answering mid-run: every evaluation that ends in that minute
would fail its write, be retried by Ray, and fail again. So once a store has answered, its
filesystem is wrapped in `PatientFileSystem`, whose every call is retried while the error is
a network one (`transient`), with exponential backoff up to `OUTAGE_VARIABLE` seconds in
all (default 900).

What cannot be half-written is never half-written: an output stream is buffered and PUT
whole when it is closed (a retry sends it again from the start), and an input file is read
whole before its first byte is handed out, so a read that fails mid-way starts over rather
than returning part of an object. Store objects are small (records, checkpoints of a few
MB, manifests); datasets are read once per node into its cache.
"""

from __future__ import annotations

import io
import logging
import os
import time
from collections.abc import Callable
from typing import TypeVar

import pyarrow as pa
import pyarrow.fs as pafs

logger = logging.getLogger(__name__)

OUTAGE_VARIABLE = "INTACT_STORE_OUTAGE_S"  # how long a run waits for its object store
DEFAULT_OUTAGE_S = 900.0
FIRST_WAIT_S = 1.0
LONGEST_WAIT_S = 15.0

# What the AWS SDK says when the endpoint does not answer or answers "try later"; any other
# error (a missing key, a denied request, a bad bucket) is the caller's to handle at once.
TRANSIENT = (
    "NETWORK_CONNECTION",
    "SERVICE_UNAVAILABLE",
    "SLOW_DOWN",
    "INTERNAL_FAILURE",
    "REQUEST_TIMEOUT",
    "Could not connect",
    "Couldn't connect",
    "Connection refused",
    "Connection reset",
    "Timeout was reached",
    "curlCode",  # any failure of the HTTP exchange itself (28 timeout, 52 empty reply, 56 ...)
)

T = TypeVar("T")


def transient(exc: BaseException) -> bool:
    """True for an error an unreachable or overloaded endpoint gives (not a missing key)."""
    if isinstance(exc, FileNotFoundError | PermissionError) or not isinstance(exc, OSError):
        return False
    text = str(exc)
    return any(marker in text for marker in TRANSIENT)


def missing(exc: BaseException) -> bool:
    """True for a key that is not there: pyarrow raises FileNotFoundError for most calls,
    and a plain OSError naming NO_SUCH_KEY for a copy (the first half of a move on S3)."""
    return isinstance(exc, FileNotFoundError) or (
        isinstance(exc, OSError) and "NO_SUCH_KEY" in str(exc)
    )


def outage_limit_s() -> float:
    return float(os.environ.get(OUTAGE_VARIABLE) or DEFAULT_OUTAGE_S)


def patiently(
    what: str,
    where: str,
    call: Callable[[], T],
    limit_s: float | None = None,
    waits_out: Callable[[BaseException], bool] = transient,
) -> T:
    """`call()`, retried with backoff (1, 2, 4 ... 15 s) while it fails with an error
    `waits_out` accepts (pyarrow's network errors by default), for up to `limit_s` in all;
    then the last error is raised. Each wait is logged with what was being done and how long
    the run has waited so far, and the recovery too."""
    limit = outage_limit_s() if limit_s is None else limit_s
    start = time.monotonic()
    pause = FIRST_WAIT_S
    waited = False

    def answered() -> None:
        if waited:
            logger.warning(
                "object store %s answers again after %.0f s; going on (%s)",
                where, time.monotonic() - start, what,
            )  # fmt: skip

    while True:
        try:
            out = call()
        except Exception as exc:
            if not waits_out(exc):
                answered()  # an answer all the same (a key not there is one)
                raise
            spent = time.monotonic() - start
            if spent + pause > limit:
                logger.error(
                    "object store %s: still unreachable after %.0f s (%s); giving up",
                    where, spent, what,
                )  # fmt: skip
                raise
            reason = str(exc).strip().splitlines()[0][:160]
            logger.warning(
                "object store %s unreachable while %s (%s); waiting %.0f s (%.0f s so far, "
                "at most %.0f)", where, what, reason, pause, spent, limit,
            )  # fmt: skip
            time.sleep(pause)
            pause = min(pause * 2.0, LONGEST_WAIT_S)
            waited = True
            continue
        answered()
        return out


class _WholeUpload(io.RawIOBase):
    """An output stream buffered in memory and PUT whole, patiently, when closed."""

    def __init__(self, handler: PatientHandler, path: str, metadata: object) -> None:
        super().__init__()
        self.handler, self.path, self.metadata = handler, path, metadata
        self.buf = io.BytesIO()

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:  # type: ignore[no-untyped-def,override]
        return self.buf.write(data)

    def close(self) -> None:
        if self.closed:
            return
        data = self.buf.getvalue()
        inner = self.handler.inner

        def put() -> None:
            with inner.open_output_stream(self.path, metadata=self.metadata) as out:
                out.write(data)

        try:
            self.handler.patient(f"writing {self.path}", put)
        finally:
            super().close()


class PatientHandler(pafs.FileSystemHandler):
    """Every call of `inner` through `patiently` (see the module docstring)."""

    def __init__(self, inner: pafs.FileSystem, where: str) -> None:
        self.inner = inner
        self.where = where

    def patient(self, what: str, call: Callable[[], T]) -> T:
        return patiently(what, self.where, call)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PatientHandler) and other.inner.equals(self.inner)

    def __ne__(self, other: object) -> bool:
        return not self == other

    def get_type_name(self) -> str:
        return f"patient-{self.inner.type_name}"

    def normalize_path(self, path: str) -> str:
        return self.inner.normalize_path(path)

    def get_file_info(self, paths: list[str]) -> list[pafs.FileInfo]:
        what = f"looking at {paths[0] if paths else '?'}"
        return self.patient(what, lambda: self.inner.get_file_info(paths))

    def get_file_info_selector(self, selector: pafs.FileSelector) -> list[pafs.FileInfo]:
        what = f"listing {selector.base_dir}"
        return self.patient(what, lambda: self.inner.get_file_info(selector))

    def create_dir(self, path: str, recursive: bool) -> None:
        self.patient(f"creating {path}", lambda: self.inner.create_dir(path, recursive=recursive))

    def delete_dir(self, path: str) -> None:
        self.patient(f"deleting {path}", lambda: self.inner.delete_dir(path))

    def delete_dir_contents(self, path: str, missing_dir_ok: bool = False) -> None:
        def empty() -> None:
            self.inner.delete_dir_contents(path, missing_dir_ok=missing_dir_ok)

        self.patient(f"emptying {path}", empty)

    def delete_root_dir_contents(self) -> None:
        self.patient("emptying the root", lambda: self.inner.delete_dir_contents("/"))

    def delete_file(self, path: str) -> None:
        self._once(f"deleting {path}", lambda: self.inner.delete_file(path), lambda: True)

    def move(self, src: str, dest: str) -> None:
        def landed() -> bool:  # on S3 a move is a copy, then a delete
            return self.inner.get_file_info(dest).type != pafs.FileType.NotFound

        self._once(f"moving {src}", lambda: self.inner.move(src, dest), landed)

    def _once(self, what: str, call: Callable[[], None], went_through: Callable[[], bool]) -> None:
        """`call`, patiently, where a retry that finds its source gone means the first try
        went through before its answer was lost (when `went_through()` agrees); a first
        try that finds nothing is the caller's error."""
        tries = 0

        def attempt() -> None:
            nonlocal tries
            tries += 1
            try:
                call()
            except OSError as exc:
                if tries == 1 or not missing(exc) or not went_through():
                    raise

        self.patient(what, attempt)

    def copy_file(self, src: str, dest: str) -> None:
        self.patient(f"copying {src}", lambda: self.inner.copy_file(src, dest))

    def _read(self, path: str) -> pa.Buffer:
        def whole() -> pa.Buffer:
            with self.inner.open_input_stream(path) as src:
                return src.read_buffer()

        return self.patient(f"reading {path}", whole)

    def open_input_stream(self, path: str) -> pa.NativeFile:
        return pa.BufferReader(self._read(path))

    def open_input_file(self, path: str) -> pa.NativeFile:
        return pa.BufferReader(self._read(path))

    def open_output_stream(self, path: str, metadata: object = None) -> pa.NativeFile:
        return pa.PythonFile(_WholeUpload(self, path, metadata), mode="w")

    def open_append_stream(self, path: str, metadata: object = None) -> pa.NativeFile:
        raise pa.ArrowNotImplementedError("object stores cannot append")


def patient(fs: pafs.FileSystem, where: str) -> pafs.FileSystem:
    """`fs` with every call waiting out an outage of its endpoint."""
    return pafs.PyFileSystem(PatientHandler(fs, where))


def impatient(fs: pafs.FileSystem) -> pafs.FileSystem:
    """The filesystem `patient` wrapped (any other one as it is): for a first contact, where
    one clear line in seconds beats waiting on a mistyped endpoint."""
    if isinstance(fs, pafs.PyFileSystem) and isinstance(fs.handler, PatientHandler):
        return fs.handler.inner
    return fs
