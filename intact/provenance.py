"""Code fingerprint recorded with every checkpoint and episode record."""

from __future__ import annotations

import ast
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


# What a job kind's outputs rest on: the modules its run function imports, followed through
# every import of an `intact` module (at module level or inside a function, parent packages
# included; `if TYPE_CHECKING:` imports are left out, they run nothing). Nobody keeps a file
# list: a new module joins the kinds that import it. A task is imported by name through
# `intact.tasks.REGISTRY`, which no import statement shows, so a dataset also rests on its
# task's data source and an evaluation on its task's env: an edit of Cube's simulator re-runs
# Cube's datasets (and so its cells) and nothing of TwoRoom.
KIND_ENTRIES: dict[str, tuple[str, ...]] = {
    "dataset": ("intact.jobs.dataset",),
    "train": ("intact.jobs.train",),
    "evaluate": ("intact.jobs.evaluate",),
}
TASK_ENTRIES: dict[str, str] = {"dataset": "source", "evaluate": "env"}
KIND_ORDER: tuple[str, ...] = tuple(KIND_ENTRIES)
# Modules that change no artefact, left out of every identity and not followed: the `data`
# command, the store contract (file names and columns name where artefacts go, not what is in
# them), cost estimates, this file, the library's preset-taking job functions and TwoRoom
# generator, and the presets: a preset's values reach each job resolved, in its config, so
# widening the laptop model re-ids the cells that train it (by value) and nothing else.
# Editing one of these modules re-runs nothing.
INTERFACE_MODULES: tuple[str, ...] = (
    "commands.py",
    "contract.py",
    "costs.py",
    "provenance.py",
    "presets.py",
    "jobs/__init__.py",
    "data/generate.py",
    "kinds.py",
    "builtin_kinds.py",
)


class CodeIdentity(str):
    """The identity of the whole science code, carrying one identity per job kind in
    `kinds` (`"train"`, and per task `"dataset/<task>"`, `"evaluate/<task>"`);
    `orchestrator.matrix.graph` hashes a job with its own (see `kind_identity`)."""

    kinds: dict[str, str]

    def __new__(cls, value: str, kinds: dict[str, str]) -> CodeIdentity:
        obj = super().__new__(cls, value)
        obj.kinds = kinds
        return obj


def _stamp(path: Path) -> tuple[int, int]:
    """A file's (mtime_ns, size): the cache key that lets an edited file be read again."""
    st = path.stat()
    return st.st_mtime_ns, st.st_size


@functools.cache
def _file_digest(path: Path, stamp: tuple[int, int]) -> bytes:
    return hashlib.sha256(path.read_bytes()).digest()


def _hash_files(paths: list[Path]) -> str:
    # one identity per job kind and task walks the same files again and again: each file is
    # read and hashed once per process (per version of it)
    h = hashlib.sha256()
    for path in paths:
        h.update(path.relative_to(_ROOT).as_posix().encode() + b"\0")
        h.update(_file_digest(path, _stamp(path)))
    return "src-" + h.hexdigest()[:16]


def _module_file(name: str) -> Path | None:
    """The source file of an `intact` module or package, None for anything else (a name
    imported from a module rather than a submodule, a third-party module)."""
    parts = name.split(".")
    if parts[0] != "intact":
        return None
    base = _ROOT.joinpath(*parts)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imported_modules(path: Path, module: str) -> set[str]:
    """Every module name `path` (the module `module`) may import at run time."""
    return set(_imported_modules(path, module, _stamp(path)))


@functools.cache
def _imported_modules(path: Path, module: str, stamp: tuple[int, int]) -> frozenset[str]:
    # parsed once per process (per version of the file): the kinds' closures share most files
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8"), str(path)))
    return frozenset(found)


def import_closure(entries: tuple[str, ...] | list[str]) -> list[Path]:
    """The source files of `entries` and of every `intact` module they import, transitively,
    with the packages above each (their `__init__` runs first); interface modules are left
    out and not followed. Sorted by path."""
    interface = {_ROOT / "intact" / m for m in INTERFACE_MODULES}
    seen: set[Path] = set()
    todo = list(entries)
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for i in range(1, len(parts) + 1):
            mod = ".".join(parts[:i])
            path = _module_file(mod)
            if path is None or path in seen or path in interface:
                continue
            seen.add(path)
            todo.extend(imported_modules(path, mod))
    return sorted(seen)


def science_files() -> list[Path]:
    """Every module under intact/."""
    pkg = _ROOT / "intact"
    return sorted(p for p in pkg.rglob("*.py") if "__pycache__" not in p.parts)


def kind_files(kind: str, task: str | None = None) -> list[Path]:
    """The modules a job of `kind` (for `task`, where the kind has task code) rests on."""
    entries = list(KIND_ENTRIES[kind])
    if task is not None and kind in TASK_ENTRIES:
        from intact.tasks import REGISTRY

        entries.append(f"{REGISTRY[task].package}.{TASK_ENTRIES[kind]}")
    return import_closure(entries)


def science_identity() -> str:
    """The hash of every science file: `code_identity()`'s value without the per-kind import
    closures it also walks (what `intact --version` prints)."""
    return _hash_files(science_files())


@functools.cache
def code_identity() -> CodeIdentity:
    """What job ids rest on: hashes of the science code (`.py` files under `intact/`, by path
    and bytes), one for the whole package and one per job kind (and task).

    Unlike `code_version` it ignores commits that touch only docs, tests, the orchestrator or
    the analysis, which cannot change a checkpoint or an episode, so such a commit neither
    re-runs a matrix nor hides its results. Per kind, an edit of the planners re-runs
    evaluations but keeps datasets and checkpoints; an edit of the models keeps datasets; an
    edit of one task's simulator keeps every other task's jobs."""
    from intact.tasks import REGISTRY

    kinds: dict[str, str] = {"train": _hash_files(kind_files("train"))}
    for kind in TASK_ENTRIES:
        for task in REGISTRY:
            kinds[f"{kind}/{task}"] = _hash_files(kind_files(kind, task))
    return CodeIdentity(science_identity(), kinds)


@functools.cache
def modules_identity(modules: tuple[str, ...], task: str | None = None) -> str:
    """The identity of a registered kind (`intact.kinds`): the import closure of its `code`
    modules, with `task`'s env package when it runs task code."""
    entries = list(modules)
    if task is not None:
        from intact.tasks import REGISTRY

        entries.append(f"{REGISTRY[task].package}.env")
    return _hash_files(import_closure(entries))


def kind_identity(code: str, kind: str, task: str | None = None) -> str:
    """The identity a job of `kind` (for `task`) hashes: its own when `code` carries it, else
    `code` itself (tests and callers that pass a plain string)."""
    kinds = getattr(code, "kinds", None)
    if not kinds:
        return str(code)
    return kinds.get(f"{kind}/{task}", kinds.get(kind, str(code)))


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()
