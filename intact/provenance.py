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


# What each job kind's outputs can depend on, as paths under intact/ (a directory stands for
# every module in it). A dataset rests on the tasks (each task's folder holds its simulator,
# env, expert and data source) and the data code; a checkpoint
# also on the models, objectives and training loop; an episode record on all of that plus the
# planners and the evaluator. Interface modules (the `data` command, this file)
# change no artifact and are left out, so editing them re-runs nothing.
KIND_SOURCES: dict[str, tuple[str, ...]] = {
    "dataset": (
        "__init__.py",
        "configs.py",
        "presets.py",
        "tasks",
        "data",
    ),
    "train": ("models", "objectives.py", "diagnostics.py", "train.py", "jobs.py"),
    "evaluate": ("planners", "evaluation.py"),
}
KIND_ORDER: tuple[str, ...] = ("dataset", "train", "evaluate")
# The store contract (file names, record columns) names where artifacts go, not what is in
# them: renaming a file re-finds nothing, it changes no checkpoint or episode.
INTERFACE_MODULES: tuple[str, ...] = ("commands.py", "contract.py", "costs.py", "provenance.py")


class CodeIdentity(str):
    """The identity of the whole science code, carrying one identity per job kind in
    `kinds`; `orchestrator.graph` hashes a job with its own kind's (see `KIND_SOURCES`)."""

    kinds: dict[str, str]

    def __new__(cls, value: str, kinds: dict[str, str]) -> CodeIdentity:
        obj = super().__new__(cls, value)
        obj.kinds = kinds
        return obj


def _hash_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for path in paths:
        h.update(path.relative_to(_ROOT).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return "src-" + h.hexdigest()[:16]


def science_files(kind: str | None = None) -> list[Path]:
    """The modules a job kind rests on (its own sources and those of the kinds before it);
    every module under intact/ when `kind` is None."""
    pkg = _ROOT / "intact"
    every = sorted(p for p in pkg.rglob("*.py") if "__pycache__" not in p.parts)
    if kind is None:
        return every
    upto = KIND_ORDER[: KIND_ORDER.index(kind) + 1]
    roots = [pkg / s for k in upto for s in KIND_SOURCES[k]]
    return [p for p in every if any(p == r or r in p.parents for r in roots)]


@functools.cache
def code_identity() -> CodeIdentity:
    """What job ids rest on: hashes of the science code (`.py` files under `intact/`, by path
    and bytes), one for the whole package and one per job kind.

    Unlike `code_version` it ignores commits that touch only docs, tests, the orchestrator or
    the analysis, which cannot change a checkpoint or an episode, so such a commit neither
    re-runs a matrix nor hides its results. Per kind, an edit of the planners re-runs
    evaluations but keeps datasets and checkpoints; an edit of the models keeps datasets."""
    kinds = {k: _hash_files(science_files(k)) for k in KIND_ORDER}
    return CodeIdentity(_hash_files(science_files()), kinds)


def kind_identity(code: str, kind: str) -> str:
    """The identity a job of `kind` hashes: its kind's when `code` carries them, else `code`
    itself (tests and callers that pass a plain string)."""
    kinds = getattr(code, "kinds", None)
    return kinds.get(kind, str(code)) if kinds else str(code)


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
