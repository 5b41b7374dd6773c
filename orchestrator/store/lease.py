"""The lease of a store on S3: one driver at a time on any host.

A kernel lock on a local file keeps out a second driver on the same machine only. Two
drivers on two hosts pointed at one bucket would both run. So an `s3://` store is leased
through one object, `<root>/.lease`, written only by conditional requests:

- a driver takes a free lease with `If-None-Match: *` (the write fails if the object
  exists);
- it renews the lease every `ttl / 3` seconds with `If-Match: <its ETag>` (the heartbeat);
- it releases the lease by deleting the object, once it has checked the lease is still its
  own.

A second driver finds the object and is refused with the holder's host, pid, start time
and lease age, in the words of the local lock. A lease not renewed for `ttl` seconds
belongs to a driver that died. Another driver takes it over with `If-Match` on the ETag it
read, so two drivers racing for one expired lease cannot both win. Age is the server's own
clock: the `Date` of the read against the object's `Last-Modified`, so clocks that differ
between hosts change nothing.

A holder whose renewal is refused has lost its lease, because another driver took it over
after a stall longer than `ttl`. It says so on the log and in `lost`. From then on `check()`
raises, and the store calls it before every record and row write, so that driver writes no
more results. A holder whose renewals failed for a whole `ttl` (its endpoint away) renews at
once before it writes again, waiting while the endpoint does not answer: an `If-Match` that
succeeds proves nobody else wrote the lease in between."""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from email.utils import parsedate_to_datetime
from typing import Any

from orchestrator.store.layout import StoreError
from orchestrator.store.objstore import (
    PRECONDITION_FAILED,
    display,
    s3_client,
    s3_error_code,
    s3_root,
)
from orchestrator.store.outage import patiently

logger = logging.getLogger(__name__)


def _overloaded(exc: Exception) -> bool:
    """A 5xx answer (the endpoint busy or failing): worth waiting for, like no answer."""
    status = getattr(exc, "response", {}).get("ResponseMetadata", {}).get("HTTPStatusCode", 0)
    return int(status or 0) >= 500


LEASE_OBJECT = ".lease"
TTL_VARIABLE = "INTACT_LEASE_TTL_S"  # the lease's lifetime without a renewal (tests shorten it)
DEFAULT_TTL_S = 60.0


@dataclass(frozen=True)
class Holder:
    """Who holds a lease, as its object says."""

    host: str
    pid: int
    since: str
    token: str

    def describe(self, age_s: float) -> str:
        return f"pid {self.pid} on {self.host} since {self.since}, renewed {age_s:.0f} s ago"


def _client(uri: str) -> tuple[Any, str, str]:
    """(boto3 S3 client, bucket, lease key) for an `s3://bucket/prefix?...` root, connected
    as the store's filesystem is (`objstore.s3_client`)."""
    root = s3_root(uri)
    key = f"{root.prefix}/{LEASE_OBJECT}" if root.prefix else LEASE_OBJECT
    return s3_client(uri), root.bucket, key


class BucketLease:
    """Holds `uri`'s lease while in use (`with BucketLease(uri).held(wait_s):`)."""

    def __init__(self, uri: str, ttl_s: float | None = None) -> None:
        self.uri = uri
        self.ttl_s = float(ttl_s or os.environ.get(TTL_VARIABLE) or DEFAULT_TTL_S)
        self.client, self.bucket, self.key = _client(uri)
        self.holder = Holder(
            socket.gethostname(), os.getpid(), time.strftime("%c"), uuid.uuid4().hex
        )
        self.etag: str | None = None
        self.lost: str | None = None
        self.renewed = 0.0  # time.monotonic() of the last write the server accepted
        self.took_over: str | None = None  # the dead holder whose expired lease this took
        self._stop = threading.Event()
        self._renewing = threading.Lock()  # one If-Match renewal at a time (beat or check)
        self._beat: threading.Thread | None = None

    def _body(self) -> bytes:
        h = self.holder
        return json.dumps({"host": h.host, "pid": h.pid, "since": h.since, "token": h.token,
                           "ttl_s": self.ttl_s}).encode()  # fmt: skip

    def _put(self, **condition: str) -> str:
        out = self.client.put_object(
            Bucket=self.bucket, Key=self.key, Body=self._body(), **condition
        )
        return str(out["ETag"])

    def read(self) -> tuple[Holder, str, float] | None:
        """(holder, ETag, age in seconds by the server's clock) of the lease, None if free."""
        try:
            got = self.client.get_object(Bucket=self.bucket, Key=self.key)
        except Exception as exc:
            if s3_error_code(exc) in ("NoSuchKey", "404"):
                return None
            raise
        body = json.loads(got["Body"].read())
        now = parsedate_to_datetime(got["ResponseMetadata"]["HTTPHeaders"]["date"])
        age = max(0.0, (now - got["LastModified"]).total_seconds())
        holder = Holder(str(body.get("host", "?")), int(body.get("pid", 0)),
                        str(body.get("since", "?")), str(body.get("token", "")))  # fmt: skip
        return holder, str(got["ETag"]), age

    def acquire(self, wait_s: float = 0.0) -> None:
        """Takes the lease (a free one, or an expired one over), waiting up to `wait_s`
        for a live holder to let go; refuses with the holder otherwise."""
        deadline = time.monotonic() + wait_s
        while True:
            try:
                self.etag = self._put(IfNoneMatch="*")
                self.renewed = time.monotonic()
                break
            except Exception as exc:
                if s3_error_code(exc) not in PRECONDITION_FAILED:
                    raise
            current = self.read()
            if current is None:
                continue  # released between the two requests: try again at once
            holder, etag, age = current
            if age > self.ttl_s:
                try:
                    self.etag = self._put(IfMatch=etag)
                    self.renewed = time.monotonic()
                except Exception as exc:
                    if s3_error_code(exc) not in ("PreconditionFailed", "412"):
                        raise
                    continue  # another driver took it over first: read it again
                self.took_over = holder.describe(age)
                logger.warning(
                    "store %s: took over the expired lease of %s", display(self.uri), self.took_over
                )
                break
            if time.monotonic() < deadline:
                time.sleep(0.5)
                continue
            waited = f" (waited {wait_s:g} s)" if wait_s else ""
            raise StoreError(
                f"store {display(self.uri)} is in use by another run ({holder.describe(age)})"
                f"{waited}; wait for it to finish, or give this run another store"
            )
        self._beat = threading.Thread(target=self._heartbeat, name="store-lease", daemon=True)
        self._beat.start()

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.ttl_s / 3):
            if not self._heartbeat_once():
                return

    def _heartbeat_once(self) -> bool:
        """One renewal; False once the lease is lost (another driver took it over)."""
        try:
            self._renew()
        except Exception as exc:
            if self.lost:
                return False
            logger.warning("store %s: lease renewal failed (%s); retrying",
                           display(self.uri), exc)  # fmt: skip
        return True

    def _renew(self) -> None:
        """One If-Match renewal; a refusal means another driver took the lease over."""
        with self._renewing:
            if self.lost:
                return
            try:
                self.etag = self._put(IfMatch=str(self.etag))
                self.renewed = time.monotonic()
            except Exception as exc:
                if s3_error_code(exc) in ("PreconditionFailed", "412"):
                    self.lost = "another driver took the lease over after it expired"
                    logger.error("store %s: lease lost: %s", display(self.uri), self.lost)
                raise

    def check(self) -> None:
        """Raises if the lease was lost (call before committing).

        A lease not renewed for a whole ttl (its endpoint away) may be another's by now, so
        before this driver writes again it renews at once: an If-Match that succeeds proves
        nobody else wrote the lease meanwhile. While the endpoint does not answer it waits
        with backoff, as every call of the store does (`orchestrator.store.outage`)."""
        if not self.lost and time.monotonic() - self.renewed > self.ttl_s:
            try:
                patiently("renewing the store's lease", display(self.uri), self._renew,
                          waits_out=self._unanswered)  # fmt: skip
            except Exception as exc:
                if not self.lost:
                    self.lost = (
                        f"the lease was not renewed for {self.ttl_s:g} s and may be another's "
                        f"({type(exc).__name__}: {exc})"
                    )
        if self.lost:
            raise StoreError(f"store {display(self.uri)}: {self.lost}; this run stops")

    def _unanswered(self, exc: BaseException) -> bool:
        """A renewal the endpoint did not answer (no response at all, or a 5xx), worth
        waiting for; a refusal (the lease taken over) or any other answer is not."""
        if self.lost or not isinstance(exc, Exception):
            return False
        return getattr(exc, "response", None) is None or _overloaded(exc)

    def release(self) -> None:
        """Stops the heartbeat and deletes the lease if it is still this driver's."""
        self._stop.set()
        if self._beat is not None:
            self._beat.join(timeout=10)
        if self.etag is None or self.lost:
            return
        current = self.read()
        if current is not None and current[0].token == self.holder.token:
            self.client.delete_object(Bucket=self.bucket, Key=self.key)
        self.etag = None
