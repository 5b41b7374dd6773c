"""`benchmarks.code_shape` at its smallest: on a planted tree it finds the long function,
the cycle (a deferred import too), the copied block and the store's methods; on this
checkout it runs whole, the trace of a smoke matrix included, and finds no import cycle."""

from __future__ import annotations

import textwrap
from pathlib import Path

from benchmarks import code_shape

ROOT = Path(__file__).resolve().parent.parent


def _tree(tmp_path: Path) -> Path:
    pkg = tmp_path / "orchestrator"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    body = "\n".join(f"    x{i} = {i}" for i in range(85))
    (pkg / "a.py").write_text(f"import orchestrator.b\n\n\ndef long():\n{body}\n")
    (pkg / "b.py").write_text("def f():\n    from orchestrator import a\n    return a\n")
    block = textwrap.dedent(
        """
        def copied(v):
            total = 0
            for item in v:
                total += item * 2
                if total > 100:
                    total -= 7
            return total + 1
        """
    )
    (pkg / "c.py").write_text(block)
    (pkg / "d.py").write_text(block.replace("copied", "again"))
    (pkg / "store.py").write_text("class Store:\n    def a(self): ...\n    def b(self): ...\n")
    return tmp_path


def test_the_planted_tree_shows_each_figure(tmp_path):
    root = _tree(tmp_path)
    longs = code_shape.long_functions(root, 80)
    assert longs == {"orchestrator": [("orchestrator/a.py:long", 86)]}
    assert code_shape.import_cycles(root) == {
        "orchestrator": [["orchestrator.a", "orchestrator.b"]]
    }
    copies = code_shape.copied_blocks(root, 6)
    assert [(a.split(":")[0], b.split(":")[0]) for a, b, _ in copies] == [
        ("orchestrator/c.py", "orchestrator/d.py")
    ]
    assert code_shape.store_methods(root) == {"orchestrator/store.py:Store": 2}


def test_this_checkout_has_no_import_cycle_and_its_trace_runs(capsys):
    code_shape.main(["--root", str(ROOT)])
    out = capsys.readouterr().out
    assert "import cycles between modules of one package: 0" in out
    assert "the loaded matrix, serial run of a smoke matrix:" in out
    assert "orchestrator/executors/serial.py" in out
