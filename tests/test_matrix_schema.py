"""The matrix file's JSON Schema (`orchestrator.matrix.schema`) against the loader: every
shipped matrix opens with the schema line and validates, the shipped schema file is what
the models and registries give now, and on the bad-matrix corpus (`test_bad_matrices.py`)
and the cases below what one refuses the other refuses, but for the cases listed as the
loader's alone, each with its reason."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from jsonschema import Draft202012Validator
from test_bad_matrices import BASE, CASES

from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.schema import CLASS_KEY, SCHEMA_FILE, matrix_json_schema
from orchestrator.matrix.spec import MatrixError, _line_map, _parse, _read_text

ROOT = Path(__file__).resolve().parent.parent
MATRICES = sorted((ROOT / "matrices").glob("*.yaml"))
MODELINE = "# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json"
REGENERATE = (
    ".venv/bin/python -m orchestrator.matrix.schema "
    "(or: intact schema > orchestrator/matrix/matrix.schema.json)"
)

# Refused before there is a document (bytes that are not UTF-8 text, YAML that does not
# parse, or parses past the loader's limits or with a key twice): an editor's YAML parser
# reports these itself, and a schema only ever sees a parsed document.
NOT_A_DOCUMENT = {
    "unclosed-flow", "bad-indent", "tab-indent", "duplicate-key", "alias-bomb", "deep-flow",
    "deep-mapping", "png-bytes", "latin-1", "nul-byte", "undefined-alias",
}  # fmt: skip

# Refused by the loader, accepted by the schema, and why JSON Schema cannot say it here.
REGISTRY = (
    "a name of a registry behind the kinds' interface (tasks, presets, protocols, evaluation "
    "seeds), which the matrix room may not import (test_builtin_kinds.py: INTERFACE)"
)
OVERRIDE = (
    "a training override's type, range or choice: TrainConfig's, checked by the training "
    "kind (intact.builtin_kinds.check_train_overrides) behind the kinds' interface"
)

OVERRIDE_VALUES = (
    "epochs-override-0", "epochs-override-str", "batch-negative", "batch-zero", "lr-word",
    "lr-zero", "precision-fp3", "schedule-bogus", "max-steps-neg", "warmup-1.5", "epochs-null",
)  # fmt: skip


def across(what: str) -> str:
    return f"a rule across keys: valid or not with {what}"


LOADER_ONLY: dict[str, str] = {
    "unknown-task": REGISTRY,
    "unknown-preset": REGISTRY,
    "unknown-protocol": REGISTRY,
    "eval-seed-7": REGISTRY,
    "unknown-objective": across("the variants the matrix, or a file it includes, declares"),
    "override-unknown-objective": across("the variants the matrix, or its includes, declares"),
    "variant-same-as-cell": across("the cell and options another objective resolves to"),
    "epoch-never-trained": across("the epochs of the preset and train.overrides"),
    "episodes-over-pairs": across("the pairs per evaluation seed of the preset"),
    "history-too-long": across("the model history of the preset"),
    "rule-value": across("the values the block gives the rule's axis"),
    "workers-single-task": across("train.multitask (or the preset's)"),
    "workers-over-tasks": across("the number of tasks"),
    "held-out-pairs-of-a-cell-trained-on-all": across("train.split"),
    **dict.fromkeys(OVERRIDE_VALUES, OVERRIDE),
}


def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new)


# Matrices the loader accepts, in the syntax the models alone do not know: each file of a
# case, by name (the first is the matrix loaded).
GOOD: list[tuple[str, dict[str, str]]] = [
    ("the-corpus-base", {"m.yaml": BASE}),
    (
        "ranges-and-a-bare-history",
        {
            "m.yaml": edit("{seed: [0]", "{seed: {range: [0, 3]}").replace(
                "eval_seed: [0]", "eval_seed: {range: [0, 2]}"
            )
            + "  history: 1\n  epochs: {range: [1, 3]}\n"
            + "  only: [{eval_seed: {range: [0, 2]}}]\n"
        },
    ),
    (
        "planner-settings-naming-their-class",
        {
            "m.yaml": edit(
                "{direct: {}}",
                "{direct: {horizon: 3}, fast: {planner: pure_cem, samples: 8, iterations: 2, "
                "elites: 2}, pure_cem: {planner: plan_cem, sigma0: 0.5}}",
            )
            + "executor: {serial: {}}\ntracking: {enabled: false}\n"
        },
    ),
    (
        "variants-overrides-and-rules",
        {
            "m.yaml": edit("[lewm]", "[lewm, light]").replace(
                "  axes:",
                "  variants: {light: {base: lewm, sigreg_weight: 0.05}}\n"
                "  objective_overrides: {lewm: {sigreg_weight: 0.03}}\n"
                "  overrides: {epochs: 1, lr: 0.001}\n  model: {pred_dropout: 0.1}\n  axes:",
            )
            + "  except: [{objective: light, planner: direct, eval_seed: [0]}]\n"
            + "  only: [{objective: [lewm, light]}]\n"
        },
    ),
    (
        "blocks",
        {
            "m.yaml": BASE + "tables: [t1]\nblocks:\n  - tasks: [tworoom]\n"
            "  - tasks: [pusht]\n    eval: {episodes: 1}\n"
        },
    ),
    (
        "an-include-and-a-kind-block",
        {
            "m.yaml": "include: base.yaml\nname: other\ntrain: {overrides: {epochs: 1}}\n"
            "analyze: {epochs: [1], families: [geometry], resources: {cpus: 1}}\n",
            "base.yaml": BASE,
        },
    ),
    (
        "an-include-of-an-include",
        {
            "m.yaml": "include: [mid.yaml]\neval: {planners: {random: {}}}\n",
            "mid.yaml": "include: base.yaml\nstore: elsewhere\n",
            "base.yaml": BASE,
        },
    ),
]

# Refused by both, in the same syntax (`include:`, `blocks:`, ranges, kinds, executors).
BAD: list[tuple[str, dict[str, str]]] = [
    ("include-a-number", {"m.yaml": BASE + "include: 3\n"}),
    ("include-a-missing-file", {"m.yaml": BASE + "include: nowhere.yaml\n"}),
    ("blocks-empty", {"m.yaml": BASE + "blocks: []\n"}),
    ("block-of-a-shared-key", {"m.yaml": BASE + "blocks: [{name: other}]\n"}),
    ("block-not-a-mapping", {"m.yaml": BASE + "blocks: [tworoom]\n"}),
    ("range-step-0", {"m.yaml": edit("{seed: [0]", "{seed: {range: [0, 3, 0]}")}),
    ("range-of-names", {"m.yaml": BASE + "tasks: {range: [0, 2]}\n"}),
    ("range-of-halves-for-seeds", {"m.yaml": edit("{seed: [0]", "{seed: {range: [0, 1, 0.5]}")}),
    ("range-with-a-key-more", {"m.yaml": edit("{seed: [0]", "{seed: {range: [0, 2], by: 1}")}),
    ("range-of-one-number", {"m.yaml": edit("{seed: [0]", "{seed: {range: [3]}")}),
    ("range-for-a-number", {"m.yaml": edit("episodes: 2", "episodes: {range: [1, 2]}")}),
    ("kind-resources", {"m.yaml": BASE + "analyze: {resources: {cpus: 0}}\n"}),
    ("kind-epochs", {"m.yaml": BASE + "analyze: {epochs: [0]}\n"}),
    ("kind-not-a-mapping", {"m.yaml": BASE + "analyze: last\n"}),
    ("executor-unknown", {"m.yaml": BASE + "executor: {slurm: {}}\n"}),
    ("executor-two", {"m.yaml": BASE + "executor: {ray: {}, serial: {}}\n"}),
    ("executor-option", {"m.yaml": BASE + "executor: {serial: {num_cpus: 2}}\n"}),
    ("epochs-twice", {"m.yaml": BASE + "  epochs: [1, 1]\n"}),
    ("history-twice", {"m.yaml": BASE + "  history: [1, 1]\n"}),
    (
        "decide-on-a-seed",
        {
            "m.yaml": BASE + "decide: {rungs: [[0]], comparisons: "
            "{c: {a: {eval_seed: 0}, b: {eval_seed: 1}}}}\n"
        },
    ),
]
BAD_LOADER_ONLY = {"include-a-missing-file": "the file system, not the document"}

# Accepted by the loader, refused by the schema, and why the schema keeps it out.
STRICTER: list[tuple[str, dict[str, str], str]] = [
    (
        "checkpoint-kinds-spelt-out",
        {"m.yaml": BASE + "checkpoint_kinds: {analyze: {epochs: last}}\n"},
        "the loader's own place for the kinds' blocks (spec._kind_blocks writes it), which its "
        "messages never list as a key: a kind's block is written at the kind's key",
    ),
]


@pytest.fixture(scope="module")
def schema() -> dict[str, Any]:
    return matrix_json_schema()


@pytest.fixture(scope="module")
def validator(schema: dict[str, Any]) -> Draft202012Validator:
    return Draft202012Validator(schema)


def written(path: Path) -> Any:
    """The document one file writes (before its ranges and includes), read as the loader
    reads it; a `MatrixError` where the loader refuses it before there is a document."""
    node, data = _parse(_read_text(path, str(path)), str(path))
    if node is not None:
        _line_map(node, str(path))  # a key written twice
    return data


def write(tmp_path: Path, files: dict[str, str | bytes]) -> list[Path]:
    paths = []
    for name, content in files.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content.replace("{store}", str(tmp_path / "store")), encoding="utf-8")
        paths.append(path)
    return paths


def loader_refuses(path: Path) -> bool:
    try:
        load_matrix(path)
    except MatrixError:
        return True
    return False


def test_the_schema_is_a_draft_2020_12_schema(schema):
    Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["$id"] and schema["title"] and schema["description"]


def test_the_shipped_schema_file_is_current(schema):
    text = json.dumps(schema, indent=2, sort_keys=True) + "\n"
    shipped = SCHEMA_FILE.read_text(encoding="utf-8") if SCHEMA_FILE.is_file() else ""
    if shipped != text:  # the file is long: the message, not a diff
        pytest.fail(f"{SCHEMA_FILE} is stale: regenerate it with {REGENERATE}")


@pytest.mark.parametrize("path", MATRICES, ids=[p.stem for p in MATRICES])
def test_every_shipped_matrix_names_the_schema_and_validates(path, validator):
    first = path.read_text(encoding="utf-8").splitlines()[0]
    assert first == MODELINE, f"{path.name}: its first line is not {MODELINE!r}"
    target = (path.parent / first.split("$schema=", 1)[1]).resolve()
    assert target == SCHEMA_FILE.resolve()
    errors = [f"{'.'.join(map(str, e.absolute_path))}: {e.message}"
              for e in validator.iter_errors(written(path))]  # fmt: skip
    assert errors == [], path.name


def test_the_lists_name_cases_of_the_corpus():
    ids = {c[0] for c in CASES}
    assert not (NOT_A_DOCUMENT | set(LOADER_ONLY)) - ids
    assert not NOT_A_DOCUMENT & set(LOADER_ONLY)
    assert not set(BAD_LOADER_ONLY) - {c[0] for c in BAD}


def agree(validator: Draft202012Validator, case: str, paths: list[Path], only: dict[str, str]):
    """The loader refuses the matrix (`paths[0]`); the schema refuses one of its files
    unless the case is the loader's alone, and then it refuses none."""
    assert loader_refuses(paths[0]), f"{case}: the loader accepts it"
    refused = [p.name for p in paths if not validator.is_valid(written(p))]
    if case in only:
        assert refused == [], f"{case}: the schema refuses it now; take it out of the list"
    else:
        assert refused, f"{case}: the loader refuses it and the schema accepts it"


@pytest.mark.parametrize(("case", "content"), [c[:2] for c in CASES], ids=[c[0] for c in CASES])
def test_the_schema_and_the_loader_agree_on_the_bad_matrix_corpus(
    tmp_path, validator, case, content
):
    (path,) = write(tmp_path, {"m.yaml": content})
    if case in NOT_A_DOCUMENT:
        with pytest.raises(MatrixError):
            written(path)
        assert loader_refuses(path)
        return
    agree(validator, case, [path], LOADER_ONLY)


@pytest.mark.parametrize(("case", "files"), BAD, ids=[c[0] for c in BAD])
def test_both_refuse_the_syntax_the_models_do_not_know(tmp_path, validator, case, files):
    agree(validator, case, write(tmp_path, files), BAD_LOADER_ONLY)


@pytest.mark.parametrize(("case", "files"), GOOD, ids=[c[0] for c in GOOD])
def test_what_the_loader_accepts_the_schema_accepts(tmp_path, validator, case, files):
    paths = write(tmp_path, files)
    load_matrix(paths[0])
    for path in paths:
        errors = [e.message for e in validator.iter_errors(written(path))]
        assert errors == [], (case, path.name)


@pytest.mark.parametrize(("case", "files", "why"), STRICTER, ids=[c[0] for c in STRICTER])
def test_what_only_the_schema_refuses(tmp_path, validator, case, files, why):
    (path,) = write(tmp_path, files)
    load_matrix(path)  # if the loader refuses it now, move the case to BAD
    assert not validator.is_valid(written(path)), (case, why)


def test_the_key_naming_a_planner_class_is_the_planners_own():
    import intact.planners

    assert intact.planners.CLASS_KEY == CLASS_KEY


def test_importing_the_schema_module_imports_nothing_heavy():
    code = (
        "import sys, orchestrator.matrix.schema\n"
        "heavy = {'torch', 'ray', 'mlflow', 'numpy', 'pydantic', 'yaml', 'intact'}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
