"""The reference pages of the documentation, generated from the code at build time.

MkDocs loads this module as a hook (`mkdocs.yml`, `hooks:`). In `on_files` it adds three
pages that exist only in the build, never in `docs/` (`File.generated`):

- `reference/cli.md`: every command, subcommand, argument and option of the `intact`
  console script, read from the click command tree typer builds of `cli.main.app`;
- `reference/matrix.md`: every key of a matrix file, read from the matrix file's JSON Schema
  (`orchestrator.matrix.schema.matrix_json_schema`, generated from the models of
  `orchestrator.matrix.spec` and the registries), with an example value taken from a shipped
  matrix (`matrices/*.yaml`) wherever one uses the key, and the registered checkpoint kinds'
  own keys (`intact.kinds`);
- `reference/records.md`: the declared Arrow schema of evaluation records
  (`orchestrator.store.records.records_schema`), with how the results room treats each
  column (`intact.axes`).

A description written here that names a column the schema no longer declares is logged as
a warning, which `mkdocs build --strict` turns into a failed build: what the reference says
cannot drift from the code silently.
"""

from __future__ import annotations

import dataclasses
import html
import inspect
import json
import logging
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

log = logging.getLogger("mkdocs.hooks.reference")

ROOT = Path(__file__).resolve().parents[2]
MATRICES = ROOT / "matrices"

PAGES = {
    "reference/cli.md": "cli_page",
    "reference/matrix.md": "matrix_page",
    "reference/records.md": "records_page",
}


def on_startup(command: str, dirty: bool) -> None:
    # The project's packages from this checkout, installed or not.
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


def on_files(files: Any, config: Any) -> Any:
    from mkdocs.structure.files import File

    for uri, builder in PAGES.items():
        files.append(File.generated(config, uri, content=globals()[builder]()))
    return files


# -- markdown helpers -----------------------------------------------------------------------
def _text(part: str) -> str:
    """Plain text safe inside a markdown table cell."""
    out = html.escape(part, quote=False)
    for ch, entity in (("|", "&#124;"), ("*", "&#42;"), ("_", "&#95;"), ("[", "&#91;")):
        out = out.replace(ch, entity)
    squeezed = " ".join(out.split())
    if not squeezed:
        return " " if out else ""
    lead = " " if out[:1].isspace() else ""
    tail = " " if out[-1:].isspace() else ""
    return lead + squeezed + tail


def cell(text: Any) -> str:
    """Any text in a table cell: its `code spans` kept as code, every pipe escaped."""
    if text is None or text == "":
        return ""
    parts = str(text).split("`")
    if len(parts) % 2 == 0:  # an unmatched backtick: no code spans
        return _text(str(text))
    return "".join(f"<code>{_text(p)}</code>" if i % 2 else _text(p) for i, p in enumerate(parts))


def code(value: Any) -> str:
    return f"<code>{_text(str(value))}</code>"


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines + [""]


def anchor(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text.lower()).strip("-")


# -- the CLI -------------------------------------------------------------------------------
def _commands() -> Iterator[tuple[list[str], Any, Any]]:
    """(path, command, context) of the root and every command under it, depth first, in
    the order `--help` lists them."""
    import typer.main

    import cli.main

    root = typer.main.get_command(cli.main.app)
    context_class = root.context_class

    def walk(cmd: Any, ctx: Any, path: list[str]) -> Iterator[tuple[list[str], Any, Any]]:
        yield path, cmd, ctx
        if hasattr(cmd, "list_commands"):
            for name in cmd.list_commands(ctx):
                sub = cmd.get_command(ctx, name)
                if sub is None or sub.hidden:
                    continue
                yield from walk(sub, context_class(sub, info_name=name, parent=ctx), [*path, name])

    yield from walk(root, context_class(root, info_name="intact"), ["intact"])


def _param_row(p: Any, ctx: Any) -> list[str]:
    if p.param_type_name == "argument":
        name = code((p.metavar or p.name).upper())
        kind = "argument" + (", repeatable" if p.nargs == -1 else "")
    else:
        name = " / ".join(code(o) for o in [*p.opts, *p.secondary_opts])
        kind = "flag" if getattr(p, "is_flag", False) else "option"
        if p.multiple:
            kind += ", repeatable"
    typ = p.display_type(ctx) if hasattr(p, "display_type") else str(p.type)
    typ = typ.strip("<>")
    if getattr(p, "is_flag", False) and p.secondary_opts:
        default = code(p.opts[0] if p.default else p.secondary_opts[0])
    elif p.required:
        default = "required"
    elif p.default is None or p.default == [] or p.default == ():
        default = ""
    else:
        default = code(p.default)
    return [name, kind, code(typ), default, cell(getattr(p, "help", "") or "")]


def cli_page() -> str:
    out = [
        "# CLI reference",
        "",
        "Generated at build time from the console script itself (`cli/main.py`: the typer "
        "application and the commands each room adds). `intact COMMAND --help` prints the "
        "same text in a terminal. Every user error exits with code 2 and one line per "
        "problem on stderr; a command that ran but found failures exits with code 1.",
        "",
    ]
    entries = list(_commands())
    out += ["## Commands", ""]
    rows = []
    for path, cmd, _ in entries[1:]:
        name = " ".join(path)
        short = cmd.get_short_help_str(limit=200) if hasattr(cmd, "get_short_help_str") else ""
        rows.append([f"[{code(name)}](#{anchor(name)})", cell(short)])
    out += table(["command", "what it does"], rows)
    for path, cmd, ctx in entries:
        name = " ".join(path)
        level = "#" * min(len(path) + 1, 4)
        out += [f"{level} `{name}` {{#{anchor(name)}}}", ""]
        if cmd.help:
            out += [inspect.cleandoc(cmd.help), ""]
        usage = cmd.get_usage(ctx).strip()
        out += ["```text", usage, "```", ""]
        params = [p for p in cmd.params if not getattr(p, "hidden", False)]
        if params:
            rows = [_param_row(p, ctx) for p in params]
            out += table(["name", "kind", "type", "default", "help"], rows)
        if hasattr(cmd, "list_commands"):
            subs = [s for s in cmd.list_commands(ctx) if not cmd.get_command(ctx, s).hidden]
            out += [
                "Subcommands: "
                + ", ".join(f"[`{name} {s}`](#{anchor(name + ' ' + s)})" for s in subs),
                "",
            ]
    return "\n".join(out)


# -- the matrix language -------------------------------------------------------------------
def matrix_schema() -> dict[str, Any]:
    """The matrix file's JSON Schema, generated from the models and the registries."""
    from orchestrator.matrix.schema import matrix_json_schema

    return matrix_json_schema()


def _defs(schema: dict[str, Any]) -> dict[str, Any]:
    return schema.get("$defs") or schema.get("definitions") or {}


def _deref(node: dict[str, Any], defs: dict[str, Any]) -> tuple[dict[str, Any], str | None]:
    """The node a `$ref` points at (merged with the referring node's own keys) and its name."""
    ref = node.get("$ref")
    if not ref:
        return node, None
    name = ref.rsplit("/", 1)[-1]
    target = dict(defs.get(name, {}))
    target.update({k: v for k, v in node.items() if k != "$ref"})
    return target, name


def _members(node: dict[str, Any]) -> list[dict[str, Any]]:
    return node.get("anyOf") or node.get("oneOf") or []


def _is_range(node: dict[str, Any]) -> bool:
    """The `{range: [...]}` syntax, which the language accepts wherever a list of numbers goes."""
    return set(node.get("properties") or {}) == {"range"}


def _is_model(node: dict[str, Any]) -> bool:
    return (
        node.get("type", "object") == "object"
        and bool(node.get("properties"))
        and not _is_range(node)
    )


def _models(node: dict[str, Any], defs: dict[str, Any]) -> list[dict[str, Any]]:
    return [m for m in (_deref(m, defs)[0] for m in _members(node)) if _is_model(m)]


def _root(schema: dict[str, Any], defs: dict[str, Any]) -> tuple[dict[str, Any], set[str]]:
    """The top-level keys and the required ones: where the schema says what a whole matrix
    is (its `else` branch: a file without `include` or `blocks`), that branch's nodes, in
    the order of the file's keys."""
    props = dict(schema.get("properties") or {})
    required = set(schema.get("required") or [])
    whole = schema.get("else")
    if isinstance(whole, dict):
        whole, _ = _deref(whole, defs)
        full = whole.get("properties") or {}
        props = {k: full.get(k, v) for k, v in props.items()} | {
            k: v for k, v in full.items() if k not in props
        }
        required |= set(whole.get("required") or [])
    return props, required


SCALAR = {"integer", "number", "string", "boolean", "null"}


def type_text(node: dict[str, Any], defs: dict[str, Any]) -> str:
    node, name = _deref(node, defs)
    if _is_range(node):
        return "range"
    members = _members(node)
    if members:
        if len(_models(node, defs)) > 1 and node.get("title"):
            return f"mapping ({node['title']})"
        kinds = [type_text(m, defs) for m in members]
        if set(kinds) == SCALAR:
            return "scalar"
        if SCALAR - {"null"} <= set(kinds):  # scalars and more: name the scalars once
            kinds = ["scalar"] + [k for k in kinds if k not in SCALAR]
        return " or ".join(dict.fromkeys(kinds))
    if "const" in node:
        return json.dumps(node["const"])
    if "enum" in node:
        kinds = {type(v).__name__ for v in node["enum"]}
        return "one of the values" if len(kinds) > 1 else _json_type(node.get("type", "string"))
    typ = node.get("type")
    if isinstance(typ, list):
        return " or ".join(_json_type(t) for t in typ)
    if typ == "array":
        items = node.get("items")
        if not isinstance(items, dict):
            return "list"
        inner = type_text(items, defs)
        return f"list of ({inner})" if " or " in inner else f"list of {inner}"
    if _is_model(node) and name:
        return f"mapping ({name})"
    if typ == "object" or (typ is None and "additionalProperties" in node):
        extra = node.get("additionalProperties")
        if isinstance(extra, dict) and extra:
            return f"mapping of name to {type_text(extra, defs)}"
        return "mapping"
    if typ is None:
        return "any value"
    return _json_type(typ)


def _json_type(typ: str) -> str:
    names = {"object": "mapping", "array": "list"}
    return names.get(typ, typ)


def allowed_text(node: dict[str, Any], defs: dict[str, Any]) -> list[str]:
    node, _ = _deref(node, defs)
    if _is_range(node):
        return []
    out: list[str] = []
    for m in _members(node):
        out += [a for a in allowed_text(m, defs) if a not in out]
    if "enum" in node:
        out.append(", ".join(json.dumps(v) for v in node["enum"]))
    if "const" in node:
        out.append(json.dumps(node["const"]))
    bounds = (
        ("minimum", ">="),
        ("exclusiveMinimum", ">"),
        ("maximum", "<="),
        ("exclusiveMaximum", "<"),
    )
    for key, sign in bounds:
        if key in node:
            out.append(f"{sign} {node[key]}")
    if node.get("minItems"):
        n = node["minItems"]
        out.append(f"at least {n} item{'s' if n > 1 else ''}")
    if "maxItems" in node:
        out.append(f"at most {node['maxItems']} items")
    if node.get("uniqueItems"):
        out.append("each value once")
    if node.get("minLength"):
        out.append("non-empty")
    if node.get("minProperties"):
        n = node["minProperties"]
        out.append(f"at least {n} entr{'ies' if n > 1 else 'y'}")
    items = node.get("items")
    if isinstance(items, dict):
        out += [a if a.startswith("each") else f"each: {a}" for a in allowed_text(items, defs)]
    return out


def _default(node: dict[str, Any], required: bool) -> str:
    if required:
        return "required"
    if "default" not in node:
        return ""
    return code(json.dumps(node["default"]))


def _description(node: dict[str, Any], defs: dict[str, Any], path: tuple[str, ...]) -> str:
    target, _ = _deref(node, defs)
    text = node.get("description") or target.get("description")
    if not text:
        text = _axis_help().get(path, "")
    return " ".join(inspect.cleandoc(text).split()) if text else ""


def _axis_help() -> dict[tuple[str, ...], str]:
    import intact.axes as axes

    return {a.path: a.help for a in axes.AXES if a.help}


def _matrix_files() -> list[Path]:
    files = sorted(MATRICES.glob("*.yaml"))
    first = [f for f in files if f.name == "laptop.yaml"]
    return first + [f for f in files if f.name != "laptop.yaml"]


def _walk_values(
    data: Any,
    node: dict[str, Any],
    defs: dict[str, Any],
    path: tuple[str, ...],
    found: dict[tuple[str, ...], list[tuple[Any, str]]],
    file: str,
) -> None:
    """Records the value at every schema path a matrix file writes (`<name>` standing for a
    key of a mapping of names)."""
    node, _ = _deref(node, defs)
    if not isinstance(data, dict):
        return
    models = _models(node, defs)
    if len(models) == 1:  # a mapping or null, say
        node = models[0]
    props = node.get("properties") or {}
    extra = node.get("additionalProperties")
    for key, value in data.items():
        if key in props:
            sub, sub_path = props[key], (*path, str(key))
        elif isinstance(extra, dict):
            sub, sub_path = extra, (*path, "<name>")
        else:
            continue
        found.setdefault(sub_path, []).append((value, file))
        _walk_values(value, sub, defs, sub_path, found, file)


def matrix_examples(schema: dict[str, Any]) -> dict[tuple[str, ...], tuple[str, str]]:
    """Schema path -> (value as YAML, file) of its first short use in a shipped matrix
    (`laptop.yaml` first); a key a block writes counts as the top-level key it sets."""
    defs = _defs(schema)
    props, _ = _root(schema, defs)
    top = {"type": "object", "properties": props}
    found: dict[tuple[str, ...], list[tuple[Any, str]]] = {}
    for f in _matrix_files():
        data = yaml.safe_load(f.read_text())
        if not isinstance(data, dict):
            continue
        blocks = data.pop("blocks", None)
        for block in [data, *(blocks if isinstance(blocks, list) else [])]:
            _walk_values(block, top, defs, (), found, f.name)
    out = {}
    for path, uses in found.items():
        shown = [(_flow(v), file) for v, file in uses]
        short = [s for s in shown if len(s[0]) <= 60]
        out[path] = short[0] if short else min(shown, key=lambda s: len(s[0]))
    return out


def _flow(value: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10_000).strip()
    text = text.removesuffix("\n...").strip()
    return text if len(text) <= 90 else text[:87] + "..."


def _sections(node: dict[str, Any], defs: dict[str, Any], path: tuple[str, ...]) -> Iterator:
    """(path, model node) of the model at `path` and of every model under it; a block of
    `blocks:` lists its keys but is not walked again (its keys are the top level's)."""
    node, _ = _deref(node, defs)
    yield path, node
    if path == ("blocks",):
        return
    for key, sub in (node.get("properties") or {}).items():
        yield from _nested(sub, defs, (*path, key))
    extra = node.get("additionalProperties")
    if isinstance(extra, dict) and node.get("properties"):
        yield from _nested(extra, defs, (*path, "<name>"))


def _nested(sub: dict[str, Any], defs: dict[str, Any], path: tuple[str, ...]) -> Iterator:
    target, _ = _deref(sub, defs)
    if _is_range(target):
        return
    if _is_model(target):
        yield from _sections(target, defs, path)
        return
    models = _models(target, defs)
    if len(models) == 1:  # a mapping or null: one mapping (several: a union left as a type)
        yield from _sections(models[0], defs, path)
    for m in [target, *(_deref(m, defs)[0] for m in _members(target))]:
        items = m.get("items")
        if m.get("type") == "array" and isinstance(items, dict):
            item, _ = _deref(items, defs)
            if _is_model(item):
                yield from _sections(item, defs, path)
    extra = target.get("additionalProperties")
    if isinstance(extra, dict) and not target.get("properties"):
        extra_node, _ = _deref(extra, defs)
        models = [extra_node] if _is_model(extra_node) else _models(extra_node, defs)
        if len(models) == 1:
            yield from _sections(models[0], defs, (*path, "<name>"))


def _dotted(path: tuple[str, ...]) -> str:
    return ".".join(path) if path else "(top level)"


def _key_row(
    key: str,
    sub: dict[str, Any],
    defs: dict[str, Any],
    path: tuple[str, ...],
    required: bool,
    shown: str,
) -> list[str]:
    return [
        code(key),
        cell(type_text(sub, defs)),
        _default(sub, required),
        cell("; ".join(allowed_text(sub, defs))),
        cell(_description(sub, defs, path)),
        shown,
    ]


def matrix_page() -> str:
    from orchestrator.matrix import spec

    schema = matrix_schema()
    defs = _defs(schema)
    props, required_top = _root(schema, defs)
    examples = matrix_examples(schema)
    out = [
        "# Matrix reference",
        "",
        "Generated at build time from the matrix file's JSON Schema "
        "(`orchestrator.matrix.schema`, built from the pydantic models of "
        "`orchestrator/matrix/spec.py`, the axis table `intact/axes.py` and the registries; "
        "`intact schema` prints it for an editor's YAML language server), with an example "
        "of each key from a shipped matrix in `matrices/` "
        "wherever one writes it. [The matrix language](../guides/matrix-language.md) explains "
        "how the keys work together. Some names are checked by the job kinds when a matrix "
        "loads rather than by the schema (tasks, presets, protocols, a value against the "
        "preset); `intact plan MATRIX` reports every problem of a file at once.",
        "",
        "A key holding a mapping has its own table below, named by its dotted path; "
        "`<name>` stands for a key you choose (a planner setting, a search dimension, a "
        "comparison). A *scalar* is an integer, a number, a string, a boolean or null; a "
        "*range* is `{range: [start, stop]}` or `{range: [start, stop, step]}`, written "
        "wherever a list of numbers goes. *required* is for a whole matrix: a file with "
        "`include:` may leave any key to the files it includes, one with `blocks:` may leave "
        "all but `name` to its blocks.",
        "",
    ]
    root = {"type": "object", "properties": props, "required": sorted(required_top)}
    sections = list(_sections(root, defs, ()))
    sectioned = {p for p, _ in sections}
    seen: set[tuple[str, ...]] = set()
    for path, node in sections:
        if path in seen:
            continue
        seen.add(path)
        title = "Top-level keys" if not path else f"`{_dotted(path)}`"
        out += [f"## {title} {{#{anchor(_dotted(path))}}}", ""]
        desc = _description(node, defs, path) if path else ""
        if desc:
            out += [cell(desc), ""]
        required = set(node.get("required", []))
        rows = []
        for key, sub in (node.get("properties") or {}).items():
            sub_path = (*path, key)
            if path == ("blocks",):
                where = anchor(key) if (key,) in sectioned else "top-level"
                shown = f"as [`{key}`](#{where})"
            elif sub_path in sectioned:
                shown = f"[below](#{anchor(_dotted(sub_path))})"
            elif sub_path in examples:
                value, file = examples[sub_path]
                shown = f"{code(value)} ({file})"
            else:
                shown = ""
            rows.append(_key_row(key, sub, defs, sub_path, key in required, shown))
        extra = node.get("additionalProperties")
        if isinstance(extra, dict) and node.get("properties"):
            sub_path = (*path, "<name>")
            shown = f"[below](#{anchor(_dotted(sub_path))})" if sub_path in sectioned else ""
            rows.append(_key_row("<name>", extra, defs, sub_path, False, shown))
        out += table(["key", "type", "default", "allowed", "description", "example"], rows)
    out += _kinds_section()
    out += [
        "## Limits",
        "",
        cell(
            f"A range expands to at most {spec.MAX_RANGE:,} values. A file over "
            f"{spec.MAX_BYTES:,} bytes, nested deeper than {spec.MAX_DEPTH} levels or whose "
            f"aliases expand past {spec.MAX_NODES:,} values is refused; includes nest at most "
            f"{spec.MAX_INCLUDE_DEPTH} deep."
        ),
        "",
    ]
    return "\n".join(out)


def _kinds_section() -> list[str]:
    from intact.kinds import COMMON_KEYS, by_key

    out = [
        "## Checkpoint kinds {#checkpoint-kinds}",
        "",
        cell(
            "Each registered checkpoint kind (`intact.kinds.register`) takes a block under its "
            f"own top-level key: the common keys {', '.join(f'`{k}`' for k in COMMON_KEYS)} "
            "and the kind's own, which the kind checks itself when the matrix loads."
        ),
        "",
    ]
    for key, kind in sorted(by_key().items()):
        module = sys.modules[type(kind).__module__]
        defaults = getattr(module, "DEFAULTS", None)
        out += [f"### `{key}` (kind `{kind.name}`, `{module.__name__}`)", ""]
        if not isinstance(defaults, dict):
            out += ["The kind declares no defaults of its own keys.", ""]
            continue
        uses = _kind_examples(key)
        rows = []
        for k, v in defaults.items():
            use = uses.get(k)
            rows.append([code(k), code(json.dumps(v)), f"{code(use[0])} ({use[1]})" if use else ""])
        out += table(["own key", "default", "example"], rows)
    return out


def _kind_examples(key: str) -> dict[str, tuple[str, str]]:
    """Key of a kind's block -> (value, file) of its first use in a shipped matrix."""
    out: dict[str, tuple[str, str]] = {}
    for f in _matrix_files():
        data = yaml.safe_load(f.read_text())
        block = data.get(key) if isinstance(data, dict) else None
        if isinstance(block, dict):
            for k, v in block.items():
                out.setdefault(k, (_flow(v), f.name))
    return out


# -- the records schema --------------------------------------------------------------------
# What each declared column holds. The schema declares names and types; these say what the
# values mean. A name here that the schema lost is a warning (a failed strict build).
RECORD_MEANING: dict[str, str] = {
    "job_id": "the evaluation job's content id",
    "matrix": "the name of the matrix that ran the job",
    "matrix_hash": "a hash of the matrix's loaded spec (every block, after includes and "
    "defaults; where it ran left out)",
    "code_version": "the commit, plus a hash of uncommitted changes, of the code that evaluated",
    "task": "the task",
    "objective": "the objective cell or named variant (its records name the variant)",
    "objective_config": "every field of the objective the cell trained with",
    "train_seed": "the training seed",
    "epoch": "the checkpoint's epoch",
    "planner": "the planner setting's name (the key under `eval.planners`)",
    "planner_class": "the planner class the setting names",
    "planner_params": "the constructed planner's parameters",
    "protocol": "the evaluation protocol (`official`, `moderate`, `strict`)",
    "evaluator_version": "the versioned evaluator the protocol names (`official/1`, ...)",
    "pair_source": "which pairs: all, validation or test episodes",
    "history": "the real past latents planning conditioned on",
    "hold": "the consecutive successful steps the protocol asks on this task",
    "eval_seed": "the evaluation seed",
    "budget": "the episode's step budget",
    "checkpoint_sha256": "SHA-256 of the checkpoint file",
    "dataset_sha256": "SHA-256 of the dataset",
    "manifest_sha256": "SHA-256 of the dataset's manifest (split and pairs)",
    "preset": "the training preset's name",
    "architecture": "the network, as `intact.evaluation.architecture` writes it "
    "(`p16/i32/e48x3h4/...`)",
    "train_split": "the episodes the cell trained on: all or train",
    "device": "the device that evaluated (`cpu`, `cuda`)",
    "torch_version": "torch's version",
    "numerics_class": "the kernel set that computed it (`intact.numerics`, e.g. `cpu/avx2`)",
    "numerics": "JSON of the numerics details (kernels, pins, builds, threads, "
    "deterministic algorithms)",
    "train_code_version": "the code version the checkpoint was trained with",
    "episode": "the episode's index in the job's pair list",
    "start_id": "the dataset row of the start",
    "goal_id": "the dataset row of the goal",
    "success": "whether the episode succeeded under the protocol",
    "steps": "environment steps taken",
    "final_distance": "the protocol's progress measure at the end (`info['distance']`)",
    "planning_ms": "wall-clock milliseconds spent planning",
    "planner_calls": "planner calls (solves) in the episode",
    "candidates": "candidate sequences scored",
    "cost_calls": "batched cost evaluations",
    "sampled": "sampled sequences",
    "job_meta": "the JSON the file's metadata carries about its job (kept through compaction)",
}

_TREATMENT = {
    "design": "design column: a table axis, or refused when mixed",
    "measure": "measurement condition: never pooled unless asked (`--pool`)",
    "run": "identifies a training run",
    "seed": "replicate seed",
}


def records_page() -> str:
    import intact.axes as axes
    from intact.contract import RECORD_FIELDS
    from orchestrator.store import records

    schema = records.records_schema()
    names = set(schema.names)
    for stale in sorted(set(RECORD_MEANING) - names):
        log.warning(
            "docs/hooks/reference.py: RECORD_MEANING describes %r, which the records "
            "schema no longer declares",
            stale,
        )
    treatment = {c.name: c.treatment for c in axes.COLUMNS}
    axis_help = {a.record: a.help for a in axes.AXES if a.record}
    out = [
        "# Records schema",
        "",
        f"Generated at build time from the declared Arrow schema "
        f"(`orchestrator.store.records.records_schema`, file metadata "
        f"`{records.SCHEMA_KEY}: {records.SCHEMA_VERSION}`). Every records file the store "
        "writes has these columns, with these types, in this order; a column the evaluator "
        "adds later is kept after them with its inferred type. *contract* marks the columns "
        "every record has even outside a store (`intact.contract.RECORD_FIELDS`, what "
        "`intact results` needs from a CSV or Parquet file of your own). How tables treat a "
        "column comes from the axis table (`intact.axes.COLUMNS`).",
        "",
    ]
    rows = []
    for f in schema:
        typ = "struct" if str(f.type).startswith("struct") else str(f.type)
        meaning = cell(RECORD_MEANING.get(f.name) or axis_help.get(f.name, ""))
        if f.name in records.STRUCTS:
            meaning += f" ([fields](#{anchor(f.name)}))"
        role = (
            "identity"
            if f.name in records.IDENTITY
            else _TREATMENT.get(treatment.get(f.name, ""), "")
        )
        rows.append(
            [
                code(f.name),
                code(typ),
                "contract" if f.name in RECORD_FIELDS else "",
                cell(role),
                meaning,
            ]
        )
    out += table(["column", "Arrow type", "contract", "tables treat it as", "holds"], rows)
    out += _objective_struct(schema) + _planner_struct(schema)
    return "\n".join(out)


def _objective_struct(schema: Any) -> list[str]:
    from intact.builtin_kinds import TRAIN

    objective = TRAIN.objective_class()
    defaults = {f.name: f.default for f in dataclasses.fields(objective)}
    kind = schema.field("objective_config").type
    out = [
        "## `objective_config` {#objective-config}",
        "",
        cell(
            f"A struct of the fields of `{objective.__module__}.{objective.__name__}`; "
            "the default is the field's own (each cell of the factorial sets some)."
        ),
        "",
    ]
    rows = []
    for i in range(kind.num_fields):
        f = kind.field(i)
        d = defaults.get(f.name, dataclasses.MISSING)
        shown = "" if d is dataclasses.MISSING else code(json.dumps(d))
        rows.append([code(f.name), code(f.type), shown])
    return out + table(["field", "Arrow type", "default"], rows)


def _planner_struct(schema: Any) -> list[str]:
    from intact.builtin_kinds import EVALUATE

    classes = EVALUATE.planner_classes()
    takes: dict[str, list[str]] = {}
    for name, cls in sorted(classes.items()):
        for p in list(inspect.signature(cls.__init__).parameters.values())[1:]:
            d = "" if p.default is inspect.Parameter.empty else f" {json.dumps(p.default)}"
            takes.setdefault(p.name, []).append(f"`{name}`{d}")
    kind = schema.field("planner_params").type
    out = [
        "## `planner_params` {#planner-params}",
        "",
        cell(
            "A struct over the union of every registered planner class's constructor "
            "parameters (`intact.planners.PLANNERS`); a parameter the planner does not "
            "take is null. Beside each class, its default; a default of null is filled from "
            "another parameter (a guarded planner's `variant`, CEM's `execute_blocks` from "
            "its `horizon`)."
        ),
        "",
    ]
    rows = []
    for i in range(kind.num_fields):
        f = kind.field(i)
        rows.append([code(f.name), code(f.type), cell(", ".join(takes.get(f.name, [])))])
    return out + table(["field", "Arrow type", "taken by (default)"], rows)
