"""The shape of the code a newcomer reads: long bodies, import cycles, the store's class,
the path a matrix takes through the modules, and copied blocks.

Every figure is measured on the tree at `--root` (default: this checkout), so the same
command run on an older commit's worktree gives the "before" column:

    .venv/bin/python -m benchmarks.code_shape
    .venv/bin/python -m benchmarks.code_shape --root /tmp/before --no-trace

- functions over `--long` lines (default 80), per room (top-level folder);
- methods of every class named `Store` (or of the classes of `orchestrator/store/`);
- import cycles between modules of one package, deferred imports inside functions
  included (`if TYPE_CHECKING:` imports left out: they run nothing);
- `--trace`: a smoke matrix run by the serial executor under a profiler hook that notes
  the project module of every call that receives the loaded matrix (or one of its
  resolved blocks or its spec): how many modules it visits and how often it comes back to
  the orchestrator after a call down into the science;
- pairs of copied blocks: runs of `--min-lines` (default 6) or more equal lines (blank
  lines, comments and imports left out, white space folded) in two places outside tests.
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

ROOMS = ("intact", "orchestrator", "results", "cli", "benchmarks")


def _sources(root: Path, rooms: tuple[str, ...] = ROOMS) -> list[Path]:
    return sorted(
        p for room in rooms for p in (root / room).rglob("*.py") if "__pycache__" not in p.parts
    )


def long_functions(root: Path, limit: int) -> dict[str, list[tuple[str, int]]]:
    """room -> (module:function, lines) of every function or method longer than `limit`."""
    out: dict[str, list[tuple[str, int]]] = defaultdict(list)
    for path in _sources(root):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        rel = path.relative_to(root).as_posix()
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > limit:
                    out[rel.split("/")[0]].append((f"{rel}:{node.name}", n))
    return {room: sorted(v, key=lambda x: -x[1]) for room, v in out.items()}


def store_methods(root: Path) -> dict[str, int]:
    """class -> its methods, for every class named Store and every class in a store room."""
    out: dict[str, int] = {}
    for path in _sources(root, ("orchestrator",)):
        rel = path.relative_to(root).as_posix()
        in_room = "/store/" in f"/{rel}"
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.ClassDef) and (node.name == "Store" or in_room):
                methods = [b for b in node.body if isinstance(b, ast.FunctionDef)]
                if methods:
                    out[f"{rel}:{node.name}"] = len(methods)
    return out


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(path: Path, module: str) -> set[str]:
    """The project's own import walk (`intact.provenance`), under its older name on a tree
    from before it was public."""
    try:
        from intact.provenance import imported_modules
    except ImportError:
        from intact.provenance import _imported as imported_modules  # type: ignore[attr-defined]
    return imported_modules(path, module)


def import_cycles(root: Path) -> dict[str, list[list[str]]]:
    """package -> the strongly connected groups (two modules or more) of its import graph,
    counting only imports between modules of that package (its subpackages' modules are
    its own)."""
    modules: dict[str, Path] = {}
    for path in _sources(root, ("intact", "orchestrator", "results", "cli")):
        modules[_module_name(root, path)] = path
    edges: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = _imported(path, name)
        # a module imports itself through nothing; a package's __init__ is left out as a
        # target (importing `a.b` runs `a` first, which is not a cycle of the code's making)
        edges[name] = {t for t in targets if t in modules and t != name and not _is_parent(t, name)}
    out: dict[str, list[list[str]]] = defaultdict(list)
    for group in _strongly_connected(edges):
        if len(group) < 2:
            continue
        top = {m.split(".")[0] for m in group}
        key = "+".join(sorted(top))
        out[key].append(sorted(group))
    return dict(out)


def _is_parent(target: str, name: str) -> bool:
    return name.startswith(target + ".")


def _strongly_connected(edges: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    groups: list[list[str]] = []
    counter = 0
    for start in edges:
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    group.append(m)
                    if m == node:
                        break
                groups.append(group)
    return groups


def copied_blocks(root: Path, min_lines: int) -> list[tuple[str, str, int]]:
    """(place a, place b, lines) of every maximal run of `min_lines` or more equal lines
    found in two places of the sources outside tests."""
    norm: dict[str, list[tuple[int, str]]] = {}
    for path in _sources(root):
        rel = path.relative_to(root).as_posix()
        kept = []
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            s = " ".join(line.split())
            if not s or s.startswith("#") or s.startswith(("import ", "from ")):
                continue
            if s in {")", "]", "}", "),", "],", "},", "(", "):", "else:", "try:", '"""'}:
                continue
            kept.append((i, s))
        norm[rel] = kept
    windows: dict[str, list[tuple[str, int]]] = defaultdict(list)
    for rel, kept in norm.items():
        for k in range(len(kept) - min_lines + 1):
            text = "\n".join(s for _, s in kept[k : k + min_lines])
            windows[hashlib.sha1(text.encode()).hexdigest()].append((rel, k))
    # pairs of (file a, start a, file b, start b) windows, merged into runs along both files
    starts: set[tuple[str, int, str, int]] = set()
    for places in windows.values():
        if len(places) > 8:  # a run found in more than 8 places is boilerplate, not a copy
            continue
        for i, (fa, ka) in enumerate(places):
            for fb, kb in places[i + 1 :]:
                if fa == fb and abs(ka - kb) < min_lines:
                    continue
                starts.add((fa, ka, fb, kb))
    out = []
    for fa, ka, fb, kb in sorted(starts):
        if (fa, ka - 1, fb, kb - 1) in starts:
            continue  # inside a run that started earlier
        n = 0
        while (fa, ka + n, fb, kb + n) in starts:
            n += 1
        la, lb = norm[fa][ka][0], norm[fb][kb][0]
        out.append((f"{fa}:{la}", f"{fb}:{lb}", n + min_lines - 1))
    return out


SMOKE = """\
name: shape
store: {store}
tracking: {{enabled: false}}
tasks: [tworoom]
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
"""


def trace_matrix(root: Path) -> tuple[list[str], int]:
    """(modules visited in order of first visit, returns to the orchestrator after a call
    into the science) while the serial executor runs a smoke matrix, following every call
    that is handed the loaded matrix, one of its resolved blocks or its spec."""
    sys.path.insert(0, str(root))
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch  # noqa: F401  (before any MuJoCo context)

    from orchestrator import commands

    tmp = Path(tempfile.mkdtemp(prefix="shape-"))
    matrix = tmp / "m.yaml"
    matrix.write_text(SMOKE.format(store=tmp / "store"))
    loaded = _load(matrix)
    followed = _reachable(loaded)
    visits: list[str] = []

    def hook(frame, event, arg):  # noqa: ANN001, ANN202
        if event != "call":
            return
        path = frame.f_code.co_filename
        skip = ("/tests/", "/benchmarks/", "/.venv/", "/site-packages/")
        if not path.startswith(str(root)) or any(s in path for s in skip):
            return
        if any(id(v) in followed for v in frame.f_locals.values()):
            rel = Path(path).relative_to(root).as_posix()
            if not visits or visits[-1] != rel:
                visits.append(rel)

    run = _serial_run(commands)
    sys.setprofile(hook)
    try:
        run(loaded, tmp / "store")
    finally:
        sys.setprofile(None)
    order = list(dict.fromkeys(visits))
    returns = sum(
        1
        for a, b in zip(visits, visits[1:], strict=False)
        if a.startswith("intact/") and b.startswith("orchestrator/")
    )
    return order, returns


def _reachable(obj: object, depth: int = 6) -> set[int]:
    """The ids of the objects the loaded matrix holds (its spec, resolved blocks, their
    settings, configs and containers), primitives left out: what a call is handed when it
    is handed part of the matrix."""
    import dataclasses

    seen: dict[int, object] = {}

    def walk(o: object, d: int) -> None:
        if d < 0 or o is None or isinstance(o, str | int | float | bool | bytes | Path):
            return
        if id(o) in seen:
            return
        seen[id(o)] = o
        if isinstance(o, dict):
            children = list(o.values())
        elif isinstance(o, list | tuple | set | frozenset):
            children = list(o)
        elif dataclasses.is_dataclass(o):
            children = [getattr(o, f.name) for f in dataclasses.fields(o)]
        elif hasattr(type(o), "model_fields"):
            children = [getattr(o, n) for n in type(o).model_fields]
        else:
            return
        for c in children:
            walk(c, d - 1)

    walk(obj, depth)
    return set(seen)


def _load(matrix: Path):  # noqa: ANN202
    try:
        from orchestrator.matrix.load import load_matrix
    except ImportError:
        from orchestrator.spec import load_matrix
    return load_matrix(matrix)


def _serial_run(commands):  # noqa: ANN001, ANN202
    """The serial executor's entry, before and after the executors' room."""
    from intact.provenance import code_identity

    try:
        from orchestrator.executors import executor_for
        from orchestrator.store import Store

        def run(loaded, store):  # noqa: ANN001, ANN202
            return executor_for("serial").run(loaded, Store(store), code_identity())

    except ImportError:
        from orchestrator.local import run_matrix

        from orchestrator.store import Store

        def run(loaded, store):  # noqa: ANN001, ANN202
            return run_matrix(loaded, Store(store), code_identity())

    return run


def _trace_in(root: Path) -> tuple[list[str], int]:
    """`trace_matrix` in a fresh interpreter that imports the project from `root` (so an
    older worktree is measured with its own code)."""
    env = {**os.environ, "PYTHONPATH": str(root), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    done = subprocess.run(
        [sys.executable, __file__, "--root", str(root), "--trace-only"], cwd=root, env=env,
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    order, returns = json.loads(done.stdout.strip().splitlines()[-1])
    return order, returns


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent)
    ap.add_argument("--long", type=int, default=80)
    ap.add_argument("--min-lines", type=int, default=6)
    ap.add_argument("--trace", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--verbose", action="store_true", help="List every long body and copy.")
    ap.add_argument("--trace-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    root = args.root.resolve()
    print(f"code shape of {root}")
    longs = long_functions(root, args.long)
    print(f"\nfunctions over {args.long} lines, per room:")
    for room in ROOMS:
        found = longs.get(room, [])
        top = ", ".join(f"{n.split(':', 1)[1]} {k}" for n, k in found[:4])
        print(f"  {room:13s} {len(found):3d}  {top}")
        if args.verbose:
            for n, k in found:
                print(f"      {k:4d} {n}")
    print("\nstore classes (methods):")
    for name, n in store_methods(root).items():
        print(f"  {n:3d}  {name}")
    cycles = import_cycles(root)
    total = sum(len(g) for g in cycles.values())
    print(f"\nimport cycles between modules of one package: {total}")
    for pkg, groups in cycles.items():
        for g in groups:
            print(f"  {pkg}: {' <-> '.join(g)}")
    copies = copied_blocks(root, args.min_lines)
    print(f"\npairs of copied blocks ({args.min_lines}+ lines) outside tests: {len(copies)}")
    if args.verbose:
        for a, b, n in copies:
            print(f"  {n:3d}  {a} ~ {b}")
    if args.trace_only:
        # the project from `root` alone: an editable install would map its names elsewhere
        sys.meta_path[:] = [f for f in sys.meta_path
                            if "__editable__" not in getattr(f, "__module__", "")]  # fmt: skip
        order, returns = trace_matrix(root)
        print(json.dumps([order, returns]))
        return
    if args.trace:
        order, returns = _trace_in(root)
        print(
            f"\nthe loaded matrix, serial run of a smoke matrix: {len(order)} modules, "
            f"{returns} returns to the orchestrator after a call into the science"
        )
        for m in order:
            print(f"  {m}")


if __name__ == "__main__":
    main()
