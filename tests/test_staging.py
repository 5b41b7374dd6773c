"""Publishing and fetching artefacts on a real S3 API (moto's server on 127.0.0.1): a commit
object makes an artefact visible in one put, two attempts never mix, and every fetched file
is checked by its hash before a job may read it."""

from __future__ import annotations

import hashlib
import uuid
from pathlib import Path

import pyarrow.fs as pafs
import pytest

from orchestrator.store.staging import (
    ATTEMPTS_DIR,
    COMMIT_FILE,
    Cache,
    Commit,
    StagingError,
    publish,
    read_commit,
)


@pytest.fixture
def s3(s3_endpoint):
    fs = pafs.S3FileSystem(
        access_key="test",
        secret_key="test",
        region="us-east-1",
        endpoint_override=s3_endpoint,
        allow_bucket_creation=True,
    )
    bucket = f"b-{uuid.uuid4().hex[:12]}"  # one server for the session: a bucket per test
    fs.create_dir(bucket)
    return fs, bucket


def _files(tmp_path: Path, **contents: bytes) -> dict[str, Path]:
    out = {}
    for name, data in contents.items():
        p = tmp_path / "src" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
        out[name] = p
    return out


def test_an_artefact_is_invisible_until_its_commit_and_then_whole(s3, tmp_path):
    fs, bucket = s3
    remote = f"{bucket}/checkpoints/train-x"
    assert read_commit(fs, remote) is None
    files = _files(tmp_path, **{"epoch_1.pt": b"weights" * 1000, "metrics.jsonl": b"{}\n"})
    commit = publish(fs, remote, files)
    found = read_commit(fs, remote)
    assert found == commit
    assert found.files["epoch_1.pt"].sha256 == hashlib.sha256(b"weights" * 1000).hexdigest()
    listed = {i.path for i in fs.get_file_info(pafs.FileSelector(remote, recursive=True))}
    assert f"{remote}/{COMMIT_FILE}" in listed
    assert f"{remote}/{ATTEMPTS_DIR}/{commit.attempt}/epoch_1.pt" in listed


def test_a_second_attempt_replaces_the_first_whole_never_mixed(s3, tmp_path):
    fs, bucket = s3
    remote = f"{bucket}/records/evaluate-y"
    first = publish(fs, remote, _files(tmp_path / "a", **{"r.parquet": b"first"}))
    second = publish(fs, remote, _files(tmp_path / "b", **{"r.parquet": b"second!"}))
    assert first.attempt != second.attempt
    cache = Cache(tmp_path / "cache")
    commit = read_commit(fs, remote)
    assert commit == second
    assert cache.fetch(fs, remote, commit, "r.parquet").read_bytes() == b"second!"
    # the first attempt's bytes are still where it put them, and never named by the commit
    old = f"{remote}/{ATTEMPTS_DIR}/{first.attempt}/r.parquet"
    assert fs.get_file_info(old).type == pafs.FileType.File


def test_fetch_checks_the_hash_and_downloads_once(s3, tmp_path):
    fs, bucket = s3
    remote = f"{bucket}/datasets/dataset-z"
    commit = publish(fs, remote, _files(tmp_path, **{"data.h5": b"x" * 5000}))
    cache = Cache(tmp_path / "cache")
    path = cache.fetch(fs, remote, commit, "data.h5")
    assert path.read_bytes() == b"x" * 5000 and path.name == commit.files["data.h5"].sha256
    # a second fetch reads the cache: deleting the remote copy does not matter
    fs.delete_file(f"{remote}/{ATTEMPTS_DIR}/{commit.attempt}/data.h5")
    assert cache.fetch(fs, remote, commit, "data.h5") == path
    # a remote file edited after its commit is refused, and nothing is cached for it
    other = publish(fs, f"{remote}-2", _files(tmp_path / "o", **{"data.h5": b"y" * 10}))
    with fs.open_output_stream(f"{remote}-2/{ATTEMPTS_DIR}/{other.attempt}/data.h5") as out:
        out.write(b"z" * 10)
    with pytest.raises(StagingError, match="does not match its commit"):
        Cache(tmp_path / "cache2").fetch(fs, f"{remote}-2", other, "data.h5")
    assert not any((tmp_path / "cache2").iterdir())


def test_materialise_builds_a_local_folder_of_the_committed_files(s3, tmp_path):
    fs, bucket = s3
    remote = f"{bucket}/datasets/dataset-m"
    files = _files(tmp_path, **{"manifest.json": b"{}", "sub/data.h5": b"h5" * 100})
    commit = publish(fs, remote, files)
    folder = Cache(tmp_path / "cache").materialise(fs, remote, commit, tmp_path / "view")
    assert (folder / "manifest.json").read_bytes() == b"{}"
    assert (folder / "sub" / "data.h5").read_bytes() == b"h5" * 100


def test_a_torn_commit_object_reads_as_not_published(s3):
    fs, bucket = s3
    remote = f"{bucket}/checkpoints/train-torn"
    fs.create_dir(remote, recursive=True)
    with fs.open_output_stream(f"{remote}/{COMMIT_FILE}") as out:
        out.write(b'{"attempt": "a", "fil')
    assert read_commit(fs, remote) is None


def test_names_must_stay_inside_the_artefact(s3, tmp_path):
    fs, bucket = s3
    with pytest.raises(ValueError, match="relative"):
        publish(fs, f"{bucket}/x", {"../escape": tmp_path})
    assert Commit.from_json(Commit("a", {}).to_json()) == Commit("a", {})


def test_a_commit_that_cannot_be_read_is_an_error_not_an_absence():
    """Only a missing commit means "not published": one whose read failed (a request the
    endpoint broke off) raises, so no job runs again over an artefact that is there."""

    class Broken:
        def __init__(self, error: OSError) -> None:
            self.error = error

        def open_input_stream(self, path: str):  # type: ignore[no-untyped-def]
            raise self.error

    gone = OSError("AWS Error NO_SUCH_KEY during GetObject operation: The key does not exist")
    assert read_commit(Broken(FileNotFoundError("x")), "b/c") is None  # type: ignore[arg-type]
    assert read_commit(Broken(gone), "b/c") is None  # type: ignore[arg-type]
    cut = OSError("AWS Error UNKNOWN during GetObject operation: curlCode: 56, Failure")
    with pytest.raises(OSError, match="curlCode: 56"):
        read_commit(Broken(cut), "b/c")  # type: ignore[arg-type]
