"""A store on S3 waits out an endpoint that stops answering (`orchestrator.store.outage`):
every call is retried with backoff while the error is a network one, says so on the log,
and goes on; a missing key is not an outage; an output stream is PUT whole. Against a moto
server in a process of its own, which the test stops (SIGSTOP) and resumes with its data."""

from __future__ import annotations

import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pyarrow.fs as pafs
import pytest

from benchmarks.hosts import MOTO
from orchestrator.store import Store, StoreError
from orchestrator.store.objstore import open_filesystem
from orchestrator.store.outage import PatientHandler, patiently, transient

pytestmark = pytest.mark.waits  # the endpoint is stopped and waited out

QUICK = "request_timeout=1&connect_timeout=1&retries=1"  # each attempt fails within seconds


@pytest.fixture
def endpoint(monkeypatch):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-c", MOTO, "127.0.0.1", str(port)])
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            time.sleep(0.1)
    for k, v in (("AWS_ACCESS_KEY_ID", "test"), ("AWS_SECRET_ACCESS_KEY", "test"),
                 ("AWS_DEFAULT_REGION", "us-east-1"),
                 ("AWS_ENDPOINT_URL", f"http://127.0.0.1:{port}")):  # fmt: skip
        monkeypatch.setenv(k, v)
    raw = pafs.S3FileSystem(endpoint_override=f"127.0.0.1:{port}", scheme="http",
                            allow_bucket_creation=True)  # fmt: skip
    raw.create_dir("outage")
    try:
        yield proc
    finally:
        os.kill(proc.pid, signal.SIGCONT)
        proc.kill()
        proc.wait(timeout=10)


def test_a_write_during_an_outage_waits_and_lands_whole(endpoint, caplog):
    fs, base = open_filesystem(f"s3://outage/store?{QUICK}")
    data = os.urandom(3_000_000)  # more than one part of a multipart upload
    os.kill(endpoint.pid, signal.SIGSTOP)
    threading.Timer(5.0, os.kill, (endpoint.pid, signal.SIGCONT)).start()
    t0 = time.monotonic()
    with (
        caplog.at_level(logging.WARNING, logger="orchestrator.store.outage"),
        fs.open_output_stream(f"{base}/blob") as out,
    ):
        out.write(data[:1000])
        out.write(data[1000:])
    assert time.monotonic() - t0 >= 4.5
    with fs.open_input_stream(f"{base}/blob") as f:
        assert f.read() == data
    said = caplog.text
    assert "unreachable while writing" in said and "answers again" in said, said


def test_a_missing_key_is_an_answer_not_an_outage(endpoint):
    fs, base = open_filesystem(f"s3://outage/store?{QUICK}")
    t0 = time.monotonic()
    with pytest.raises(FileNotFoundError):
        fs.open_input_stream(f"{base}/nothing-here").read()
    assert time.monotonic() - t0 < 5
    assert not transient(FileNotFoundError("x"))
    assert transient(OSError("AWS Error NETWORK_CONNECTION during HeadObject operation"))


class _AnswerLost:
    """A local filesystem whose first move or delete goes through and then loses its
    answer (a timeout), as an endpoint stopped mid-request does; later tries answer as S3
    does for a key gone: a move (a copy first) with a plain OSError, a delete with
    FileNotFoundError."""

    def __init__(self) -> None:
        self.fs = pafs.LocalFileSystem()
        self.calls: list[str] = []

    def get_file_info(self, paths):  # type: ignore[no-untyped-def]
        return self.fs.get_file_info(paths)

    def move(self, src: str, dest: str) -> None:
        self.calls.append("move")
        if len(self.calls) == 1:
            self.fs.move(src, dest)
            raise OSError("AWS Error NETWORK_CONNECTION: curlCode: 28, Timeout was reached")
        raise OSError(f"When copying key '{src}': AWS Error NO_SUCH_KEY during CopyObject")

    def delete_file(self, path: str) -> None:
        self.calls.append("delete")
        if len(self.calls) == 1:
            self.fs.delete_file(path)
            raise OSError("AWS Error NETWORK_CONNECTION: curlCode: 28, Timeout was reached")
        self.fs.delete_file(path)


@pytest.mark.parametrize("call", ["move", "delete"])
def test_a_retry_whose_first_try_went_through_counts_as_done(tmp_path, call):
    inner = _AnswerLost()
    fs = PatientHandler(inner, "s3://x")  # type: ignore[arg-type]
    src, dest = tmp_path / "a.tmp", tmp_path / "a.parquet"
    src.write_text("rows")
    if call == "move":
        fs.move(str(src), str(dest))
        assert dest.read_text() == "rows" and not src.exists()
    else:
        fs.delete_file(str(src))
        assert not src.exists()
    assert inner.calls == [call, call]
    # a first try that finds nothing is an answer, not a success
    with pytest.raises(OSError, match="NO_SUCH_KEY|No such file|not found"):
        if call == "move":
            PatientHandler(_AnswerLost(), "s3://x").move(str(src), str(dest))  # type: ignore[arg-type]
        else:
            PatientHandler(_AnswerLost(), "s3://x").delete_file(str(src))  # type: ignore[arg-type]


def test_a_missing_key_after_an_outage_is_an_answer_and_says_so(caplog):
    """The endpoint back with "no such key" (the next epoch's commit, not written yet) has
    answered: the recovery is logged and the caller gets its FileNotFoundError."""
    calls = []

    def looking() -> None:
        calls.append(1)
        if len(calls) == 1:
            raise OSError("AWS Error NETWORK_CONNECTION: curlCode: 28, Timeout was reached")
        raise FileNotFoundError("epoch_2/COMMIT.json")

    with caplog.at_level(logging.WARNING), pytest.raises(FileNotFoundError):
        patiently("reading epoch_2/COMMIT.json", "s3://x", looking, limit_s=10)
    said = [r.getMessage() for r in caplog.records]
    assert len(calls) == 2 and any("unreachable while" in m for m in said), said
    assert any("answers again" in m for m in said), said


def test_waiting_gives_up_after_the_outage_limit():
    calls = []

    def never() -> None:
        calls.append(time.monotonic())
        raise OSError("AWS Error NETWORK_CONNECTION: curlCode: 7, Could not connect to server")

    t0 = time.monotonic()
    with pytest.raises(OSError, match="NETWORK_CONNECTION"):
        patiently("testing", "s3://x", never, limit_s=3.5)
    assert 3 <= len(calls) <= 4  # tried at 0, 1, 3 s: backoff 1, 2 (then 4 > the limit)
    assert time.monotonic() - t0 < 5


def test_a_drivers_first_contact_with_a_dead_endpoint_fails_in_seconds(monkeypatch):
    """The store's first check answers at once: a mistyped endpoint must not wait for the
    outage limit (the worker's stores wait, the driver's first look does not)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{port}")
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "test")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "test")
    t0 = time.monotonic()
    with pytest.raises(StoreError, match="cannot reach it"):
        Store(f"s3://nowhere/store?{QUICK}")
    assert time.monotonic() - t0 < 10
