"""The lease of a store on S3 (issue 32): a second driver on any host is refused with the
holder's host, pid and lease age; the heartbeat keeps a live holder's lease; a lease whose
holder died expires and is taken over; a holder that stalled past its lease has lost it and
commits nothing more. Against moto's S3 server on 127.0.0.1, which implements the
conditional writes (`If-None-Match`, `If-Match`)."""

from __future__ import annotations

import re
import socket
import threading
import time

import pytest

from orchestrator.store import Store, StoreError
from orchestrator.store.lease import BucketLease, Holder

pytestmark = pytest.mark.waits  # leases expire and renew on the clock

TTL = 2.0  # seconds; the server's Last-Modified has a resolution of one second


def _other_host(lease: BucketLease, host: str = "host-b", pid: int = 4242) -> BucketLease:
    """The lease as a driver on another machine would hold it (its own host, pid, token)."""
    lease.holder = Holder(host, pid, time.strftime("%c"), f"token-{host}")
    return lease


@pytest.fixture
def uri(aws) -> str:
    """A store root in the test's own fresh bucket."""
    _, bucket = aws
    return f"s3://{bucket}/runs/m"


def test_a_second_driver_on_another_host_is_refused_with_the_holder(uri):
    a = BucketLease(uri, ttl_s=60)
    a.acquire()
    try:
        b = _other_host(BucketLease(uri, ttl_s=60))
        with pytest.raises(StoreError) as err:
            b.acquire()
        text = str(err.value)
        assert text.startswith(f"store {uri} is in use by another run (pid {a.holder.pid} on ")
        assert re.search(r"renewed \d+ s ago\); wait for it to finish", text), text
        t0 = time.monotonic()
        with pytest.raises(StoreError, match=r"\(waited 1 s\)"):
            b.acquire(wait_s=1.0)
        assert time.monotonic() - t0 >= 1.0
    finally:
        a.release()
    b.acquire()  # released: free at once
    b.release()


def test_the_heartbeat_keeps_a_live_holders_lease_past_its_ttl(uri):
    a = BucketLease(uri, ttl_s=TTL)
    a.acquire()
    try:
        time.sleep(2.5 * TTL)  # several renewals
        with pytest.raises(StoreError, match="in use by another run"):
            _other_host(BucketLease(uri, ttl_s=TTL)).acquire()
        a.check()  # still its own
    finally:
        a.release()


def test_a_dead_holders_lease_expires_and_is_taken_over_and_the_stalled_holder_stops(uri):
    a = BucketLease(uri, ttl_s=TTL)
    a.acquire()
    a._stop.set()  # the holder stalls (or dies): no more renewals
    a._beat.join()
    time.sleep(TTL + 1.5)
    b = _other_host(BucketLease(uri, ttl_s=TTL))
    b.acquire()
    try:
        assert b.took_over is not None and f"pid {a.holder.pid} on " in b.took_over
        holder, _, _ = b.read()
        assert holder.token == b.holder.token
        # the stalled holder wakes up: its next renewal is refused, and it commits nothing
        a._stop = threading.Event()
        a._heartbeat_once()
        assert a.lost and "took the lease over" in a.lost
        with pytest.raises(StoreError, match="this run stops"):
            a.check()
        a.release()  # not its lease any more: left alone
        assert b.read()[0].token == b.holder.token
    finally:
        b.release()
    assert b.read() is None


def test_the_store_lock_on_a_bucket_holds_across_node_caches(uri, tmp_path, monkeypatch):
    """Two drivers with their own `INTACT_CACHE` (as on two hosts): the first holds the
    store, the second is refused, and a record write after a lost lease is refused."""
    monkeypatch.setenv("INTACT_CACHE", str(tmp_path / "host-a"))
    first = Store(uri)
    with first.lock():
        assert first.lease is not None
        monkeypatch.setenv("INTACT_CACHE", str(tmp_path / "host-b"))
        with pytest.raises(StoreError, match="in use by another run"), Store(uri).lock():
            pass
        first.lease.lost = "another driver took the lease over after it expired"
        with pytest.raises(StoreError, match="this run stops"):
            first.write_records("e" * 16, [], {})
        first.lease.lost = None
    assert first.lease is None
    with Store(uri).lock():  # released on exit
        pass


def test_a_holder_whose_renewals_failed_for_a_whole_ttl_renews_before_it_writes(uri):
    """Renewals that failed (the endpoint away) for longer than the ttl: another driver may
    hold the lease by then, so `check()` renews at once; an If-Match that succeeds proves
    nobody wrote the lease in between, and the holder goes on."""
    a = BucketLease(uri, ttl_s=60)
    a.acquire()
    try:
        a._stop.set()  # no heartbeat: only check() can renew
        a.renewed -= 61  # as if every renewal of the last minute had failed
        a.check()
        assert a.lost is None
        assert time.monotonic() - a.renewed < 5  # renewed by the check itself
    finally:
        a.release()


def test_a_holder_whose_endpoint_stays_away_past_the_outage_limit_stops(uri, monkeypatch):
    """The endpoint does not answer the renewal either: the holder waits with backoff up to
    the outage limit, then counts its lease as lost and refuses to write."""
    from orchestrator.store.lease import _client

    monkeypatch.setenv("INTACT_STORE_OUTAGE_S", "2")
    a = BucketLease(uri, ttl_s=60)
    a.acquire()
    try:
        with socket.socket() as s:  # a loopback port nobody listens on
            s.bind(("127.0.0.1", 0))
            dead = s.getsockname()[1]
        monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{dead}")
        a.client = _client(uri)[0]
        a.renewed -= 61
        t0 = time.monotonic()
        with pytest.raises(StoreError, match="not renewed for 60 s"):
            a.check()
        assert 1.0 <= time.monotonic() - t0 < 30
    finally:
        a.lost = "released by the test"  # the lease object stays; the bucket is the test's
        a.release()


def test_a_stale_holder_whose_lease_was_taken_over_stops_at_its_next_write(uri):
    a = BucketLease(uri, ttl_s=TTL)
    a.acquire()
    a._stop.set()  # its heartbeat stalls
    b = _other_host(BucketLease(uri, ttl_s=TTL))
    try:
        time.sleep(TTL + 1.5)
        b.acquire()  # takes the expired lease over
        with pytest.raises(StoreError, match="took the lease over"):
            a.check()
    finally:
        b.release()
