"""Code fingerprint recorded with every checkpoint and episode record."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=_ROOT, capture_output=True, check=True, timeout=10
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return out.decode("utf-8", "replace").strip()


@functools.cache
def code_version() -> str:
    """`<commit>` or `<commit>+dirty.<sha256 of the diff>[:12]`; the package version
    outside a git checkout. A dirty tree gets a hash of its diff, so two different
    uncommitted states never share a fingerprint."""
    head = _git("rev-parse", "HEAD")
    if head is None:
        try:
            return "pkg-" + metadata.version("intact-matrix")
        except metadata.PackageNotFoundError:
            return "unknown"
    diff = _git("diff", "HEAD", "--", "intact", "orchestrator", "results") or ""
    if diff:
        return f"{head}+dirty.{hashlib.sha256(diff.encode()).hexdigest()[:12]}"
    return head


@functools.cache
def code_identity() -> str:
    """What job ids rest on: a hash of the science code (every `.py` under `intact/`, by
    path and bytes). Unlike `code_version` it ignores commits that touch only docs, tests,
    the orchestrator or the analysis, which cannot change a checkpoint or an episode, so such
    a commit neither re-runs a matrix nor hides its results; any edit of the science does."""
    h = hashlib.sha256()
    pkg = _ROOT / "intact"
    for path in sorted(pkg.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        h.update(path.relative_to(_ROOT).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return "src-" + h.hexdigest()[:16]


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
