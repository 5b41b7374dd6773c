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


def test_each_job_kind_rests_on_its_own_sources(tmp_path, monkeypatch):
    root = Path(P.__file__).resolve().parent.parent
    shutil.copytree(root / "intact", tmp_path / "intact", ignore=shutil.ignore_patterns("*.pyc"))
    monkeypatch.setattr(P, "_ROOT", tmp_path)

    def kinds() -> dict[str, str]:
        P.code_identity.cache_clear()
        return dict(P.code_identity().kinds)

    def edit(rel: str) -> None:
        f = tmp_path / "intact" / rel
        f.write_text(f.read_text() + "\n# edited\n")

    base = kinds()
    edit("planners/cem.py")
    after = kinds()
    assert after["dataset"] == base["dataset"] and after["train"] == base["train"]
    assert after["evaluate"] != base["evaluate"]
    edit("models/actor.py")
    again = kinds()
    assert again["dataset"] == base["dataset"] and again["train"] != base["train"]
    edit("tasks/pusht/sim.py")
    assert kinds()["dataset"] != base["dataset"]
    before_commands = kinds()
    edit("commands.py")
    assert kinds() == before_commands, "the data command changes no artifact"
    P.code_identity.cache_clear()


def test_every_science_module_belongs_to_a_job_kind():
    """A new module must be classified: it either feeds an artifact or is interface."""
    every = {p.relative_to(P._ROOT / "intact").as_posix() for p in P.science_files()}
    covered = {p.relative_to(P._ROOT / "intact").as_posix() for p in P.science_files("evaluate")}
    assert every - covered == set(P.INTERFACE_MODULES)


def test_graph_ids_use_the_kinds_identity():
    from orchestrator.graph import job_id

    code = P.CodeIdentity("all", {"dataset": "d1", "train": "t1", "evaluate": "e1"})
    other_eval = P.CodeIdentity("all2", {"dataset": "d1", "train": "t1", "evaluate": "e2"})
    assert job_id("dataset", {}, {}, code) == job_id("dataset", {}, {}, other_eval)
    assert job_id("train", {}, {}, code) == job_id("train", {}, {}, other_eval)
    assert job_id("evaluate", {}, {}, code) != job_id("evaluate", {}, {}, other_eval)
    assert job_id("train", {}, {}, "plain") == job_id("train", {}, {}, "plain")
