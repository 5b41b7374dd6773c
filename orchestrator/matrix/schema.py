"""The JSON Schema (draft 2020-12) of a matrix file, generated from the models of
`orchestrator.matrix.spec`, so that an editor with the YAML language server checks and
completes a matrix as it is typed. Every shipped matrix opens with

    # yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json

and the package ships that file beside this module. `intact schema` prints it,
`python -m orchestrator.matrix.schema` rewrites it, and a test keeps it equal to what
`matrix_json_schema()` gives now.

The models are the language; what the loader reads beside them is added from where it
reads it, never written out again here:

- the syntax above YAML: `{range: [start, stop, step]}` wherever a list of numbers goes
  (`spec._expand_ranges`), `include:` and `blocks:` at the top;
- the axes' help and "each value once" (`intact.axes`; the kinds' `each_once`), seeds in
  numpy's range (`intact.builtin_kinds.SEED_MAX`), epochs as `named_epochs` takes them;
- `executor:` from the executors' registry, each registered checkpoint kind's block at its
  key (`spec._kind_blocks`; its own keys are the kind's to check);
- the names the kinds' interface gives: training and model overrides, objective cells and
  options, planner classes and their parameters, the axes a rule or comparison may name.

One document as written. The schema describes one file before its includes are merged
and its blocks expanded: a file with `include:` may leave any key to the files it
includes, so nothing is required in it (nor inside its values); one with `blocks:` needs
only `name` at its top, the rest may come from each block (which may not set the keys all
blocks share); any other file is a whole matrix. A file written only to be included, and
not whole on its own, should not carry the schema line.

What stays the loader's: the names of the registries behind the kinds (tasks, presets,
protocols, evaluation seeds), a training override's value, and rules across keys (a value
against the preset, against another key, a rule's values against its axis);
`tests/test_matrix_schema.py` lists the cases of the bad-matrix corpus that are.

Generating the schema reads the registries, which import the science (torch among it);
importing this module imports only the standard library, so a command that does not
generate it pays nothing."""

from __future__ import annotations

import inspect
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

Schema = dict[str, Any]

SCHEMA_FILE = Path(__file__).with_name("matrix.schema.json")
DRAFT = "https://json-schema.org/draft/2020-12/schema"
SCHEMA_ID = "https://intact-matrix.invalid/matrix.schema.json"  # a name, not a download
# The key of a planner setting that names its class (`intact.planners.CLASS_KEY`, behind
# the kinds' interface).
CLASS_KEY = "planner"
# The seeds the dataset and training kinds hold to numpy's and torch's range (`seed_range`).
SEED_PATHS: tuple[tuple[str, ...], ...] = (("train", "axes", "seed"), ("data", "seed"))
# Keys whose values are data, not schemas: a walk over the schema leaves them alone.
_LITERALS = ("default", "enum", "const")


def matrix_json_schema() -> Schema:
    """The schema of one matrix file as written (see the module docstring)."""
    from orchestrator.matrix.spec import MatrixSpec

    matrix = MatrixSpec.model_json_schema()
    defs: dict[str, Schema] = matrix.pop("$defs")
    defs["Matrix"] = {**matrix, "title": "Matrix"}  # a whole matrix (the model's title: MatrixSpec)
    _axes(defs)
    _epochs(defs)
    _executors(defs)
    _kinds(defs)
    _training(defs)
    _planners(defs)
    _rules(defs)
    defs = {name: _with_ranges(d) for name, d in defs.items()}
    twins = _partial(defs)
    defs.update(_ranges())
    return _one_line_descriptions(_document(defs, twins))


def schema_text() -> str:
    """The schema as the shipped file and `intact schema` write it."""
    return json.dumps(matrix_json_schema(), indent=2, sort_keys=True) + "\n"


def write_schema(path: Path = SCHEMA_FILE) -> Path:
    """Rewrites the shipped schema file (after a change of the models or the registries)."""
    path.write_text(schema_text(), encoding="utf-8")
    return path


# -- where the models are ----------------------------------------------------------------
def _field(defs: dict[str, Schema], path: tuple[str, ...]) -> Schema:
    """The schema of the field at `path` of a matrix block, through each model's `$ref`."""
    node = defs["Matrix"]
    for i, key in enumerate(path):
        if i:
            refs = [m["$ref"] for m in (node, *node.get("anyOf", ())) if "$ref" in m]
            node = defs[refs[0].rsplit("/", 1)[1]]
        node = node["properties"][key]
    return node


def _arrays(node: Schema) -> list[Schema]:
    """The list forms of a field: itself, or the members of its union that are lists."""
    return [m for m in (node, *node.get("anyOf", ())) if m.get("type") == "array"]


def _keys(defs: dict[str, Schema], node: Schema, names: Any, value: str = "Scalar") -> None:
    """A mapping of free keys narrowed to `names`, each with the value schema it had (one
    definition, `value`, that every such mapping shares)."""
    defs.setdefault(value, {"title": value, **node.pop("additionalProperties")})
    node["properties"] = {n: {"$ref": f"#/$defs/{value}"} for n in names}
    node["additionalProperties"] = False


def _doc(obj: Any) -> str:
    """The first paragraph of an object's own docstring, else of its module's."""
    text = obj.__dict__.get("__doc__") or sys.modules[obj.__module__].__doc__ or ""
    return _first(text)


def _first(text: str | None) -> str:
    return inspect.cleandoc(text or "").split("\n\n")[0]


# -- what the loader reads beside the models ---------------------------------------------
def _axes(defs: dict[str, Schema]) -> None:
    """Each axis's help (`intact.axes`); a plain-list axis lists each value once (the kinds
    check every axis with `each_once`); seeds within numpy's range."""
    import intact.axes as axis_table
    from intact.builtin_kinds import SEED_MAX

    for a in axis_table.AXES:
        node = _field(defs, a.path)
        node["description"] = a.help
        if a.source == "list":
            for form in _arrays(node):
                form["uniqueItems"] = True
    for path in SEED_PATHS:
        node = _field(defs, path)
        for seed in [form["items"] for form in _arrays(node)] or [node]:
            seed.update(minimum=0, maximum=SEED_MAX)


def _epochs(defs: dict[str, Schema]) -> None:
    """`last`, `all` or a list of epochs >= 1, each once: what `_EvalSpec._epochs` and
    `named_epochs` accept, one definition that a checkpoint kind's block shares."""
    from orchestrator.matrix.resolve import named_epochs

    node = _field(defs, ("eval", "epochs"))
    epochs = {"anyOf": node.pop("anyOf"), "description": _first(named_epochs.__doc__)}
    for form in _arrays(epochs):
        form.update(minItems=1, uniqueItems=True)
        form["items"]["minimum"] = 1
    defs["Epochs"] = epochs
    node["$ref"] = "#/$defs/Epochs"


def _executors(defs: dict[str, Schema]) -> None:
    """`executor: {NAME: {OPTIONS}}`: exactly one registered executor, with the options its
    model takes."""
    from orchestrator.executors import EXECUTORS

    names: dict[str, Schema] = {}
    for name, entry in sorted(EXECUTORS.items()):
        options = entry.options.model_json_schema()
        defs.update(options.pop("$defs", {}))
        defs[entry.options.__name__] = options
        names[name] = {"$ref": f"#/$defs/{entry.options.__name__}"}
    defs["Executor"].update(
        properties=names, additionalProperties=False, minProperties=1, maxProperties=1
    )


def _kinds(defs: dict[str, Schema]) -> None:
    """Each registered checkpoint kind's block at its own key, where `_kind_blocks` takes it
    from: its epochs and resources as the orchestrator reads them (`resolve._kinds`), its
    own keys the kind's to check."""
    from intact.kinds import COMMON_KEYS, by_key
    from orchestrator.matrix.spec import Resources

    matrix = defs["Matrix"]["properties"]
    del matrix["checkpoint_kinds"]  # the loader's place for the blocks, not a key to write
    common = {
        "epochs": {"$ref": "#/$defs/Epochs", "default": "last"},  # resolve._kinds' default
        "resources": {"$ref": "#/$defs/Resources", "default": Resources().model_dump()},
    }
    for key, kind in sorted(by_key().items()):
        name = type(kind).__name__
        defs[name] = {
            "type": "object",
            "title": name,
            "description": _doc(type(kind)),
            "properties": {k: common[k] for k in COMMON_KEYS},
            "additionalProperties": True,
        }
        matrix[key] = {"$ref": f"#/$defs/{name}"}


def _training(defs: dict[str, Schema]) -> None:
    """The keys the training kind takes: `train.overrides` (the schedule's fields),
    `train.model` (the architecture a block may size), the objective options of
    `train.variants` and `train.objective_overrides`, and a variant's cell."""
    from dataclasses import fields

    from intact.builtin_kinds import MODEL_OVERRIDES, TRAIN

    train = defs["TrainSpec"]["properties"]
    options = [f.name for f in fields(TRAIN.objective_class()) if f.name != "name"]
    cells = TRAIN.cells()
    _keys(defs, train["overrides"], TRAIN.override_keys())
    _keys(defs, train["model"], MODEL_OVERRIDES)
    _keys(defs, train["objective_overrides"]["additionalProperties"], options)
    variant = train["variants"]["additionalProperties"]
    _keys(defs, variant, options)
    variant["properties"] = {"base": {"type": "string", "enum": cells}, **variant["properties"]}
    variant["required"] = ["base"]
    train["variants"]["propertyNames"] = {"not": {"enum": cells}}  # a cell's name is taken


def _planners(defs: dict[str, Schema]) -> None:
    """`eval.planners`: a setting named after a planner class takes that class's parameters
    (`planner:` may name another class); any other name names its class under `planner:`."""
    from intact.builtin_kinds import EVALUATE

    node = _field(defs, ("eval", "planners"))
    defs.setdefault(
        "Scalar", {"title": "Scalar", **node["additionalProperties"].pop("additionalProperties")}
    )
    classes = sorted(EVALUATE.planner_classes().items())
    for name, cls in classes:
        defs[cls.__name__] = _planner(name, cls)
    defs["PlannerSetting"] = {
        "title": "PlannerSetting",
        "description": f"A planner setting of its own name: `{CLASS_KEY}` names its class, "
        "the other keys are that class's parameters.",
        "anyOf": [
            {"$ref": f"#/$defs/{cls.__name__}", "required": [CLASS_KEY]} for _, cls in classes
        ],
    }
    setting = {"$ref": "#/$defs/PlannerSetting"}
    node["properties"] = {
        name: {"anyOf": [{"$ref": f"#/$defs/{cls.__name__}"}, setting]} for name, cls in classes
    }
    node["additionalProperties"] = setting


def _planner(name: str, cls: type) -> Schema:
    """One planner class's setting: its constructor's parameters with their defaults."""
    value = {"$ref": "#/$defs/Scalar"}
    params: dict[str, Schema] = {CLASS_KEY: {"const": name}}
    extra: Schema | bool = False
    for p in list(inspect.signature(cls.__init__).parameters.values())[1:]:
        if p.kind is p.VAR_KEYWORD:
            extra = value
        elif p.kind is not p.VAR_POSITIONAL:
            scalar = isinstance(p.default, int | float | str | bool | None)
            params[p.name] = {**value, **({"default": p.default} if scalar else {})}
    return {
        "type": "object",
        "title": cls.__name__,
        "description": _doc(cls),
        "properties": params,
        "additionalProperties": extra,
    }


def _rules(defs: dict[str, Schema]) -> None:
    """An `except` / `only` rule names one axis at least (`intact.axes`); a `decide:`
    comparison names the axes `resolve.DECIDE_AXES` allows."""
    from orchestrator.matrix.resolve import DECIDE_AXES
    from orchestrator.matrix.spec import AXES

    for key in ("except", "only"):
        rule = _field(defs, ("eval", key))["items"]
        _keys(defs, rule, AXES, "RuleValues")
        rule["minProperties"] = 1
    for side in ("a", "b"):
        _keys(defs, defs["DecideComparison"]["properties"][side], DECIDE_AXES)


# -- ranges -------------------------------------------------------------------------------
def _range_ref(node: Any) -> str | None:
    """The range a list of numbers may be written as: of integers, or of any numbers."""
    if not isinstance(node, dict) or node.get("type") != "array":
        return None
    items = node.get("items")
    if not isinstance(items, dict):
        return None
    types = {m.get("type") for m in (items, *items.get("anyOf", ()))}
    if "number" in types:
        return "#/$defs/NumberRange"
    return "#/$defs/IntegerRange" if "integer" in types else None


def _with_ranges(node: Any, member: bool = False) -> Any:
    """`node` with a `{range: ...}` allowed beside every list of numbers in it (a member of
    a union gets its range beside it in the union)."""
    if isinstance(node, list):
        return [_with_ranges(n) for n in node]
    if not isinstance(node, dict):
        return node
    out = {k: v if k in _LITERALS else _with_ranges(v) for k, v in node.items() if k != "anyOf"}
    if "anyOf" in node:
        out["anyOf"] = []
        for m in node["anyOf"]:
            ref = _range_ref(m)
            out["anyOf"] += [_with_ranges(m, member=True), *([{"$ref": ref}] if ref else [])]
    if not member and (ref := _range_ref(out)):
        meta = {k: out.pop(k) for k in ("title", "description", "default") if k in out}
        out = {"anyOf": [out, {"$ref": ref}], **meta}
    return out


def _ranges() -> dict[str, Schema]:
    """`{range: [start, stop]}` or `{range: [start, stop, step]}` (`spec._range_items`)."""
    from orchestrator.matrix.spec import _range_items

    out: dict[str, Schema] = {}
    for name, typ in (("IntegerRange", "integer"), ("NumberRange", "number")):
        number = {"type": typ}
        out[name] = {
            "type": "object",
            "title": name,
            "description": _first(_range_items.__doc__),
            "properties": {
                "range": {
                    "type": "array",
                    "prefixItems": [number, number, {**number, "not": {"const": 0}}],
                    "minItems": 2,
                    "maxItems": 3,
                }
            },
            "required": ["range"],
            "additionalProperties": False,
        }
    return out


# -- one document as written --------------------------------------------------------------
def _walk(node: Any) -> Iterator[tuple[str, Any]]:
    """Every (keyword, value) of a schema, nested ones included, data values left out."""
    if isinstance(node, list):
        for n in node:
            yield from _walk(n)
    elif isinstance(node, dict):
        for k, v in node.items():
            yield k, v
            if k not in _LITERALS:
                yield from _walk(v)


def _partial(defs: dict[str, Schema]) -> set[str]:
    """Adds `<Name>Partial`, a definition with no key required in it nor in what it refers
    to, for each that has one (what a file with `include:` may leave to its includes);
    returns the names it twinned."""
    twins = {n for n, d in defs.items() if any(k == "required" for k, _ in _walk(d))}
    while more := {n for n, d in defs.items() if n not in twins and _refers(d, twins)}:
        twins |= more
    for name in twins - {"Matrix"}:  # the document itself is the partial matrix
        defs[f"{name}Partial"] = _loose(defs[name], twins)
    return twins


def _refers(node: Any, names: set[str]) -> bool:
    return any(k == "$ref" and v.rsplit("/", 1)[1] in names for k, v in _walk(node))


def _loose(node: Any, twins: set[str]) -> Any:
    """`node` without its `required` lists, referring to the partial twins."""
    if isinstance(node, list):
        return [_loose(n, twins) for n in node]
    if not isinstance(node, dict):
        return node
    out: Schema = {}
    for k, v in node.items():
        if k == "required" and isinstance(v, list):
            continue
        if k == "$ref" and v.rsplit("/", 1)[1] in twins:
            v = f"{v}Partial"
        out[k] = v if k in _LITERALS else _loose(v, twins)
    return out


def _document(defs: dict[str, Schema], twins: set[str]) -> Schema:
    """The file: the matrix's keys with `include:` and `blocks:`; a whole matrix where it
    has neither, `name` at its top where it has blocks and no include."""
    import orchestrator.matrix.spec as spec

    keys = _loose(defs["Matrix"]["properties"], twins)
    defs["Block"] = {
        "type": "object",
        "title": "Block",
        "description": _first(spec._blocks.__doc__),
        "properties": {k: v for k, v in keys.items() if k not in spec.SHARED_KEYS},
        "additionalProperties": False,
    }
    keys["blocks"] = {"type": "array", "items": {"$ref": "#/$defs/Block"}, "minItems": 1}
    keys["include"] = {
        "description": "Matrix files (paths relative to this one) this one is merged over, "
        f"in order: {_first(spec._merge.__doc__)}",
        "anyOf": [{"type": "string"}, {"type": "array", "items": {"type": "string"}}],
    }
    return {
        "$schema": DRAFT,
        "$id": SCHEMA_ID,
        "title": "Matrix",
        "description": f"{_first(spec.__doc__)} One file as written, before its includes "
        "are merged: with `include:` it may leave any key to the files it includes; with "
        "`blocks:` it needs only `name` at its top; otherwise it is a whole matrix.",
        "type": "object",
        "properties": keys,
        "additionalProperties": False,
        "if": {"anyOf": [{"required": ["include"]}, {"required": ["blocks"]}]},
        "then": {"if": {"required": ["include"]}, "else": {"required": ["name"]}},
        "else": {"$ref": "#/$defs/Matrix"},
        "$defs": defs,
    }


def _one_line_descriptions(node: Any) -> Any:
    """Docstring line breaks folded, so an editor's hover wraps the text itself."""
    if isinstance(node, list):
        return [_one_line_descriptions(n) for n in node]
    if not isinstance(node, dict):
        return node
    return {
        k: " ".join(v.split())
        if k == "description" and isinstance(v, str)
        else v
        if k in _LITERALS
        else _one_line_descriptions(v)
        for k, v in node.items()
    }


if __name__ == "__main__":
    print(f"wrote {write_schema()}")
