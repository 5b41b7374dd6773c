"""Object storage, in one place: whether a store root is a local directory or a bucket
(`is_local`, `is_uri`, `local_path`, `canonical`: the rest of the orchestrator asks these
rather than looking for `://`), the filesystem a root names, opened so that a mistake costs
one clear line in seconds, and the references a driver hands its workers instead of paths.

`s3://bucket/prefix` reads its endpoint, region and credentials from the standard AWS
environment (`AWS_ENDPOINT_URL_S3` or `AWS_ENDPOINT_URL`, `AWS_REGION` or
`AWS_DEFAULT_REGION`, `AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`,
`~/.aws/...`) or from URI query options (`?endpoint_override=host:port&scheme=http`, see
`S3_OPTIONS`). pyarrow itself ignores `AWS_ENDPOINT_URL`, and its defaults retry an
unreachable endpoint for many seconds, so both are set here: a short connect timeout and
`retries` attempts (default 3).

A path in a store on object storage means nothing to another machine, so the driver hands
workers a `Destination` (where a job publishes) or a `Published` artefact (what a job
reads: the store's URI, the artefact's folder and its commit);
`orchestrator.executors.remote` turns them into node-local files. Both pickle (Ray sends
them to workers)."""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import pyarrow.fs as pafs

from orchestrator.store.staging import ATTEMPTS_DIR, Commit

# query options of an s3:// root -> how each is parsed
S3_OPTIONS: dict[str, type] = {
    "endpoint_override": str,
    "scheme": str,
    "region": str,
    "access_key": str,
    "secret_key": str,
    "session_token": str,
    "anonymous": bool,
    "force_virtual_addressing": bool,
    "allow_bucket_creation": bool,
    "connect_timeout": float,
    "request_timeout": float,
    "retries": int,
}
CONNECT_TIMEOUT_S = 3.0
RETRIES = 3
LOCAL_SCHEMES = ("file", "local")  # what pyarrow's `from_uri` opens as the local disk
_URI = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


class StoreURIError(ValueError):
    """A store URI that cannot be opened as written (an unknown option, a bad value)."""


def _flag(text: str) -> bool:
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


@dataclass(frozen=True)
class S3Root:
    """An `s3://bucket/prefix?...` root as written, its options checked, with the endpoint
    and region from the URI or else the AWS environment: what the store's filesystem and
    its lease (`orchestrator.store.lease`) both connect with."""

    bucket: str
    prefix: str
    endpoint: str | None
    region: str
    connect_timeout: float
    retries: int
    # the other options, as pyarrow's `S3FileSystem` names them (scheme, keys, ...)
    options: dict[str, object]


def s3_root(uri: str) -> S3Root:
    parts = urlsplit(uri)
    if not parts.netloc:
        raise StoreURIError(f"{uri}: no bucket (write s3://bucket/prefix)")
    opts: dict[str, object] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        kind = S3_OPTIONS.get(key)
        if kind is None:
            raise StoreURIError(f"{uri}: unknown option {key!r}; allowed: {sorted(S3_OPTIONS)}")
        try:
            opts[key] = _flag(value) if kind is bool else kind(value)
        except ValueError as exc:
            raise StoreURIError(f"{uri}: option {key}: {exc}") from None
    endpoint = opts.pop("endpoint_override", None) or os.environ.get(
        "AWS_ENDPOINT_URL_S3", os.environ.get("AWS_ENDPOINT_URL")
    )
    region = opts.pop("region", None) or os.environ.get(
        "AWS_REGION", os.environ.get("AWS_DEFAULT_REGION", "us-east-1")
    )
    return S3Root(
        bucket=parts.netloc,
        prefix=parts.path.strip("/"),
        endpoint=str(endpoint) if endpoint else None,
        region=str(region),
        connect_timeout=float(opts.pop("connect_timeout", CONNECT_TIMEOUT_S)),  # type: ignore[arg-type]
        retries=max(1, int(opts.pop("retries", RETRIES))),  # type: ignore[call-overload]
        options=opts,
    )


def s3_client(uri: str) -> Any:
    """A boto3 S3 client for an `s3://` root, connected as the store's filesystem is: for
    the conditional writes pyarrow does not make (the lease, the parts manifest)."""
    import boto3
    from botocore.config import Config

    root = s3_root(uri)
    endpoint = root.endpoint
    if endpoint and "://" not in endpoint:  # pyarrow's host:port, with its `scheme` option
        endpoint = f"{root.options.get('scheme', 'https')}://{endpoint}"
    names = {"access_key": "aws_access_key_id", "secret_key": "aws_secret_access_key",
             "session_token": "aws_session_token"}  # fmt: skip
    keys = {boto: str(root.options[ours]) for ours, boto in names.items() if ours in root.options}
    timeouts = {"read_timeout": float(root.options["request_timeout"])} if (
        "request_timeout" in root.options
    ) else {}  # fmt: skip
    config = Config(connect_timeout=root.connect_timeout, retries={"max_attempts": root.retries},
                    **timeouts)  # fmt: skip
    return boto3.client("s3", endpoint_url=endpoint, region_name=root.region, config=config,
                        **keys)  # fmt: skip


def s3_error_code(exc: Exception) -> str:
    """The S3 error code of a boto3 `ClientError` (`PreconditionFailed`, `NoSuchKey`), or ''."""
    response = getattr(exc, "response", None) or {}  # some errors carry `response=None`
    return str(response.get("Error", {}).get("Code", ""))


# the codes of a conditional write refused: the object changed since it was read, or another
# conditional write to it is in flight
PRECONDITION_FAILED = ("PreconditionFailed", "412", "ConditionalRequestConflict")


def _s3(uri: str) -> tuple[pafs.FileSystem, str]:
    root = s3_root(uri)
    fs = pafs.S3FileSystem(
        endpoint_override=root.endpoint,
        region=root.region,
        connect_timeout=root.connect_timeout,
        retry_strategy=pafs.AwsStandardS3RetryStrategy(max_attempts=root.retries),
        **root.options,  # type: ignore[arg-type]
    )
    from orchestrator.store.outage import patient

    # every call waits out an outage of the endpoint (the store's first check does not:
    # `Layout`); pyarrow's own few retries stay for each attempt
    return patient(fs, display(uri)), f"{root.bucket}/{root.prefix}".rstrip("/")


ENV_KEYS = ("AWS_ENDPOINT_URL_S3", "AWS_ENDPOINT_URL", "AWS_REGION", "AWS_DEFAULT_REGION")


def open_filesystem(uri: str) -> tuple[pafs.FileSystem, str]:
    """(filesystem, base path) of a store root: a local path or `file://` as pyarrow reads
    it, `s3://` as described above, any other scheme as pyarrow's `from_uri` reads it.
    Opened once per process, root and environment (a worker opens the root of every job it
    runs)."""
    return _open(uri, tuple(os.environ.get(k, "") for k in ENV_KEYS))


@functools.lru_cache(maxsize=16)
def _open(uri: str, _env: tuple[str, ...]) -> tuple[pafs.FileSystem, str]:
    if uri.startswith("s3://"):
        return _s3(uri)
    try:
        return pafs.FileSystem.from_uri(uri)
    except (ValueError, OSError) as exc:
        raise StoreURIError(f"{uri}: {exc}") from None


def _scheme(root: str) -> str | None:
    """The scheme of a root written as a URI (`s3`, `file`), lower-cased; None for a path."""
    found = _URI.match(root)
    return found.group(1).lower() if found else None


def is_uri(root: str) -> bool:
    """Whether a root is written as a URI (`scheme://...`, `file://` too) rather than as a
    path: a URI is kept as written, a path is made absolute."""
    return _scheme(root) is not None


def is_local(root: str) -> bool:
    """Whether a root names the local disk (a path, or a URI pyarrow opens as the local
    filesystem) rather than object storage: the one test of local-or-bucket."""
    scheme = _scheme(root)
    return scheme is None or scheme in LOCAL_SCHEMES


def is_s3(root: str) -> bool:
    """Whether a root is an `s3://` bucket store (the one kind leased by conditional
    writes, `orchestrator.store.lease`)."""
    return _scheme(root) == "s3"


def local_path(root: str) -> Path | None:
    """The absolute directory a local root names; None for a store on object storage,
    which has no directory on this machine."""
    if not is_local(root):
        return None
    return Path(root.split("://", 1)[1] if is_uri(root) else root).resolve()


def canonical(root: str | os.PathLike[str]) -> str:
    """A store root as a store keeps it: a path made absolute, so that every process of a
    run names the same folder; a URI as written (its query may carry options)."""
    text = str(root)
    return text if is_uri(text) else str(Path(text).resolve())


def display(uri: str) -> str:
    """A store URI as it may be printed: without the query (it may carry credentials)."""
    return uri.split("?", 1)[0]


@dataclass(frozen=True)
class Destination:
    """Where a job on a store without a shared disk publishes its outputs: the folder
    `path` (relative to the root) of the store at `store` (its URI)."""

    store: str
    path: str

    def remote_dir(self) -> str:
        return "/".join([open_filesystem(self.store)[1], self.path])

    def __str__(self) -> str:
        return f"{display(self.store).rstrip('/')}/{self.path}"


@dataclass(frozen=True)
class Published:
    """A committed artefact on such a store: its folder, its commit, and `name` when the
    reader wants one file of it (a checkpoint) rather than the folder (a dataset)."""

    store: str
    path: str
    commit: Commit
    name: str | None = None

    def remote_dir(self) -> str:
        return "/".join([open_filesystem(self.store)[1], self.path])

    @property
    def sha256(self) -> str | None:
        return self.commit.files[self.name].sha256 if self.name else None

    def __str__(self) -> str:
        where = f"{display(self.store).rstrip('/')}/{self.path}"
        if self.name is None:
            return where
        return f"{where}/{ATTEMPTS_DIR}/{self.commit.attempt}/{self.name}"


def epoch_dir(epoch: int) -> str:
    """`checkpoints/<train-id>/epoch_<N>/`: one published folder per epoch checkpoint."""
    return f"epoch_{int(epoch)}"


def lock_path(uri: str) -> Path:
    """The local file a driver holds for a store that has no local disk to lock on."""
    import hashlib
    import tempfile

    root = Path(os.environ.get("INTACT_CACHE") or Path(tempfile.gettempdir()) / "intact-cache")
    key = hashlib.sha256(display(uri).encode()).hexdigest()[:24]
    path = root / "locks" / f"{key}.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path
