"""Shared fixtures: a tiny model configuration that trains in seconds on a CPU."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
# Local Ray clusters in tests stay on 127.0.0.1 (Ray reads this when it is imported).
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
# The portable kernels, before anything imports torch, as `intact` sets them: the suite then
# computes the same bytes on AVX2 and AVX-512 machines (intact.numerics).
from intact import numerics  # noqa: E402

numerics.pin_portable()

from intact.models.config import ModelConfig  # noqa: E402


@pytest.fixture(scope="session")
def tiny_cfg() -> ModelConfig:
    """The `smoke` preset's model: trains in seconds."""
    from intact.presets import SMOKE

    return SMOKE.model


@pytest.fixture(scope="session")
def toy_preset(tiny_cfg):
    """The laptop preset shrunk to seconds: tiny model, 24 episodes at 32 px, 2 x 3 steps."""
    from dataclasses import replace

    from intact.presets import LAPTOP

    return replace(
        LAPTOP,
        name="toy",
        model=tiny_cfg,
        train=replace(LAPTOP.train, epochs=2, batch_size=16, max_steps_per_epoch=3),
        data=replace(LAPTOP.data, episodes=24, resolution=32, pairs_per_seed=6),
    )


@pytest.fixture(scope="session")
def s3_endpoint():
    """A real S3 API on loopback for the session: moto's standalone server on 127.0.0.1
    at a free port (a dev dependency: its absence is an error, not a skip)."""
    import socket

    from moto.server import ThreadedMotoServer

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.stop()


@pytest.fixture
def aws(s3_endpoint, monkeypatch, tmp_path, toy_preset):
    """The standard AWS environment pointing at the moto server, a fresh bucket, and a
    node-local cache under the test's folder; returns (filesystem, bucket)."""
    import uuid

    import pyarrow.fs as pafs

    from intact.presets import PRESETS

    monkeypatch.setitem(PRESETS, "toy", toy_preset)
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "test")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "test")
    monkeypatch.setenv("AWS_DEFAULT_REGION", "us-east-1")
    monkeypatch.setenv("AWS_ENDPOINT_URL", s3_endpoint)
    monkeypatch.setenv("INTACT_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)  # a store path mangled into a local folder would land here
    fs = pafs.S3FileSystem(endpoint_override=s3_endpoint, allow_bucket_creation=True)
    bucket = f"b-{uuid.uuid4().hex[:12]}"
    fs.create_dir(bucket)
    return fs, bucket


@pytest.fixture
def killer():
    """`with killer([(pattern, after), ...]) as killed:` kills -9, once each, the first of
    this test's Ray workers whose title holds `pattern` as soon as `after()` holds; on exit
    `killed[i]` lists the pids the i-th rule killed. Only descendants of this process (which
    started the local Ray) are candidates: another Ray on the machine never loses a worker."""
    import contextlib
    import threading
    import time

    psutil = pytest.importorskip("psutil")

    def kill_once(pattern, after, killed, stop) -> None:  # type: ignore[no-untyped-def]
        me = psutil.Process()
        while not stop.is_set():
            if after():
                for p in me.children(recursive=True):
                    try:
                        if pattern in " ".join(p.cmdline()):
                            p.kill()
                            killed.append(p.pid)
                            return
                    except psutil.Error:
                        continue
            time.sleep(0.05)

    @contextlib.contextmanager
    def killing(rules):  # type: ignore[no-untyped-def]
        stop = threading.Event()
        killed: list[list[int]] = [[] for _ in rules]
        threads = [
            threading.Thread(target=kill_once, args=(pattern, after, out, stop))
            for (pattern, after), out in zip(rules, killed, strict=True)
        ]
        for t in threads:
            t.start()
        try:
            yield killed
        finally:
            stop.set()
            for t in threads:
                t.join()

    return killing


def pytest_collection_modifyitems(config, items) -> None:  # type: ignore[no-untyped-def]
    """The order xdist hands tests out in: the tests of an xdist group first, then every
    other test in file order, with those marked `waits` spread evenly among them. A group is
    one unit of work on one worker (the separate hosts' cluster is two minutes of it, much of
    it waiting out its faults), and a test that waits leaves its core idle: at the end of the
    run either would leave the other core idle too, and two waiting side by side leave both
    idle; beside tests that compute, the cores stay busy."""
    groups = [i for i in items if i.get_closest_marker("xdist_group") is not None]
    rest = [i for i in items if i.get_closest_marker("xdist_group") is None]
    waits = [i for i in rest if i.get_closest_marker("waits") is not None]
    computes = [i for i in rest if i.get_closest_marker("waits") is None]
    spread, placed = [], 0
    for k, item in enumerate(computes, start=1):
        spread.append(item)
        # the waiting tests whose even share of the file order ends here
        while placed < len(waits) and (placed + 1) * len(computes) <= k * (len(waits) + 1):
            spread.append(waits[placed])
            placed += 1
    spread += waits[placed:]
    items[:] = groups + spread
