"""Job ids rest on the science code's identity: it changes with any edit under intact/ and
with nothing else (docs, tests, orchestrator), unlike the commit-based code version; per job
kind it follows what the kind's run function imports, not a hand-kept file list."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

import intact.provenance as P


@pytest.fixture
def tree(tmp_path, monkeypatch):
    """A copy of intact/ that the identity is computed over (edits stay in the copy)."""
    root = Path(P.__file__).resolve().parent.parent
    shutil.copytree(root / "intact", tmp_path / "intact", ignore=shutil.ignore_patterns("*.pyc"))
    monkeypatch.setattr(P, "_ROOT", tmp_path)
    P.code_identity.cache_clear()
    yield tmp_path
    P.code_identity.cache_clear()


def _kinds() -> dict[str, str]:
    P.code_identity.cache_clear()
    return dict(P.code_identity().kinds)


def _edit(tree: Path, rel: str, text: str = "\n# edited\n") -> None:
    f = tree / "intact" / rel
    f.write_text(f.read_text() + text)


def test_code_identity_follows_the_science_code_only(tree):
    def ident() -> str:
        P.code_identity.cache_clear()
        return P.code_identity()

    (tree / "README.md").write_text("docs\n")
    base = ident()
    assert base.startswith("src-") and ident() == base
    (tree / "README.md").write_text("other docs\n")
    (tree / "intact" / "__pycache__").mkdir(exist_ok=True)
    (tree / "intact" / "__pycache__" / "x.py").write_text("cache\n")
    assert ident() == base
    _edit(tree, "planners/cem.py")
    assert ident() != base


def test_each_job_kind_rests_on_what_it_imports(tree):
    base = _kinds()
    _edit(tree, "planners/cem.py")
    after = _kinds()
    assert all(after[k] == base[k] for k in base if not k.startswith("evaluate/"))
    assert all(after[k] != base[k] for k in base if k.startswith("evaluate/"))
    _edit(tree, "models/actor.py")
    again = _kinds()
    assert again["train"] != base["train"]
    assert all(again[k] == base[k] for k in base if k.startswith("dataset/"))


def test_a_tasks_edit_touches_that_tasks_jobs_only(tree):
    base = _kinds()
    _edit(tree, "tasks/cube/sim.py")
    after = _kinds()
    changed = {k for k in base if after[k] != base[k]}
    assert changed == {"dataset/cube", "evaluate/cube"}


def test_presets_are_values_not_code(tree):
    """Widening a preset's model re-ids training by value (the config), never a dataset or an
    evaluation by code: presets.py is in no kind's closure."""
    base = _kinds()
    _edit(tree, "presets.py", "\nWIDER = 1\n")
    assert _kinds() == base
    files = {p.relative_to(tree / "intact").as_posix() for k in P.KIND_ENTRIES
             for p in P.kind_files(k, "tworoom" if k in P.TASK_ENTRIES else None)}  # fmt: skip
    assert "presets.py" not in files and "jobs/__init__.py" not in files


def test_a_new_import_joins_the_closure(tree):
    """No file list to keep: a module a kind starts importing (here inside a function, as
    lazy imports are written) is part of its identity from then on."""
    (tree / "intact" / "helper_x.py").write_text("VALUE = 1\n")
    assert "helper_x.py" not in {p.name for p in P.kind_files("train")}
    base = _kinds()
    _edit(
        tree,
        "train.py",
        "\n\ndef _late():\n    from intact import helper_x\n\n    return helper_x\n",
    )
    assert "helper_x.py" in {p.name for p in P.kind_files("train")}
    mid = _kinds()
    (tree / "intact" / "helper_x.py").write_text("VALUE = 2\n")
    assert _kinds()["train"] != mid["train"] != base["train"]


def test_type_checking_imports_and_interface_modules_are_not_followed(tree):
    _edit(tree, "jobs/train.py", "\nfrom typing import TYPE_CHECKING\n"
          "if TYPE_CHECKING:\n    from intact import evaluation  # noqa\n")  # fmt: skip
    assert "evaluation.py" not in {p.name for p in P.kind_files("train")}
    base = _kinds()
    for module in P.INTERFACE_MODULES:
        _edit(tree, module)
    after = _kinds()
    assert after == base, "interface modules change no artifact"


def test_every_science_module_belongs_to_a_job_kind():
    """A module in no kind's closure is dead code or an unclassified interface module."""
    from intact.kinds import CHECKPOINT_KINDS
    from intact.tasks import REGISTRY

    every = {p.relative_to(P._ROOT / "intact").as_posix() for p in P.science_files()}
    covered = {
        p.relative_to(P._ROOT / "intact").as_posix()
        for kind in P.KIND_ENTRIES
        for task in REGISTRY
        for p in P.kind_files(kind, task)
    } | {  # and the registered checkpoint kinds' (analyze)
        p.relative_to(P._ROOT / "intact").as_posix()
        for k in CHECKPOINT_KINDS.values()
        for p in P.import_closure(list(k.code))
    }
    assert every - covered == set(P.INTERFACE_MODULES)


def test_graph_ids_use_the_kinds_identity():
    from orchestrator.matrix.graph import job_id

    code = P.CodeIdentity("all", {"dataset/a": "d1", "train": "t1", "evaluate/a": "e1"})
    other = P.CodeIdentity("all2", {"dataset/a": "d1", "train": "t1", "evaluate/a": "e2"})
    assert job_id("dataset", {}, {}, code, "a") == job_id("dataset", {}, {}, other, "a")
    assert job_id("train", {}, {}, code) == job_id("train", {}, {}, other)
    assert job_id("evaluate", {}, {}, code, "a") != job_id("evaluate", {}, {}, other, "a")
    assert job_id("train", {}, {}, "plain") == job_id("train", {}, {}, "plain")
