"""Job ids rest on the science code's identity: it changes with any edit under intact/ and
with nothing else (docs, tests, orchestrator), unlike the commit-based code version."""

from __future__ import annotations

import shutil
from pathlib import Path

import intact.provenance as P


def test_code_identity_follows_the_science_code_only(tmp_path, monkeypatch):
    root = Path(P.__file__).resolve().parent.parent
    shutil.copytree(root / "intact", tmp_path / "intact", ignore=shutil.ignore_patterns("*.pyc"))
    (tmp_path / "README.md").write_text("docs\n")
    monkeypatch.setattr(P, "_ROOT", tmp_path)

    def ident() -> str:
        P.code_identity.cache_clear()
        return P.code_identity()

    base = ident()
    assert base.startswith("src-") and ident() == base
    (tmp_path / "README.md").write_text("other docs\n")
    (tmp_path / "intact" / "__pycache__").mkdir(exist_ok=True)
    (tmp_path / "intact" / "__pycache__" / "x.py").write_text("cache\n")
    assert ident() == base
    planners = tmp_path / "intact" / "planners" / "cem.py"
    planners.write_text(planners.read_text() + "\n# an edit of the science\n")
    assert ident() != base
    P.code_identity.cache_clear()
