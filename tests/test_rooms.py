"""The arrows between the rooms point one way (DESIGN.md): the science imports neither the
orchestrator nor the analysis, the analysis imports neither the orchestrator nor the
science (the store contract, `intact.contract`, aside: it imports nothing), and no room
imports the console script that composes them."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# room -> the top-level packages it must never import
FORBIDDEN = {
    "intact": {"orchestrator", "results", "cli"},
    "results": {"intact", "orchestrator", "cli"},
    "orchestrator": {"results", "cli"},
}
# modules any room may import: the contract of the store and the axis table, which import
# nothing but the standard library
SHARED = {"intact.contract", "intact.axes"}


def imported_packages(path: Path) -> set[tuple[str, int]]:
    """(top-level package, line) of every import in a module, lazy ones in functions too."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {(a.name, node.lineno) for a in node.names if a.name not in SHARED}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out |= {(node.module, node.lineno)} - {(m, node.lineno) for m in SHARED}
    return {(name.split(".")[0], line) for name, line in out}


def violations(room: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / room).rglob("*.py")):
        for pkg, line in sorted(imported_packages(path)):
            if pkg in FORBIDDEN[room]:
                bad.append(f"{path.relative_to(ROOT)}:{line}: imports {pkg}")
    return bad


@pytest.mark.parametrize("room", sorted(FORBIDDEN))
def test_a_room_imports_only_what_its_arrows_allow(room):
    assert violations(room) == []


def test_the_walk_sees_lazy_imports(tmp_path):
    module = tmp_path / "m.py"
    module.write_text(
        "from intact.contract import RECORDS_DIR\n"
        "def f():\n    from orchestrator.matrix.graph import expand\n    import results\n"
    )
    assert imported_packages(module) == {("orchestrator", 3), ("results", 4)}


def test_the_contract_imports_nothing():
    assert imported_packages(ROOT / "intact" / "contract.py") == {("__future__", 7)}


def test_the_axis_table_imports_only_the_standard_library():
    found = {pkg for pkg, _ in imported_packages(ROOT / "intact" / "axes.py")}
    assert found <= {"__future__", "collections", "dataclasses", "typing"}
