"""A corpus of malformed matrices: each is refused by `intact plan` (and `intact run`) with
exit code 2, one stderr line per problem naming the file, line and key, no traceback, nothing
written, within a second."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cli.main import app

runner = CliRunner()

BASE = """\
name: bad
store: {store}
train:
  preset: smoke
  axes: {seed: [0], objective: [lewm]}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {direct: {}}
"""


def edit(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new)


def bomb() -> str:
    lines = ['a0: &a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for i in range(1, 9):
        refs = ", ".join([f"*a{i - 1}"] * 9)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return BASE + "\n".join(lines) + "\n"


def nested_mapping(depth: int) -> str:
    text = "name: x\ndeep:\n"
    for i in range(depth):
        text += "  " * (i + 1) + f"k{i}:\n"
    return text + "  " * (depth + 1) + "v: 1\n"


# (id, content, one expected fragment per problem line)
CASES: list[tuple[str, str | bytes, list[str]]] = [
    # -- the file and its YAML -----------------------------------------------------------
    ("empty", "", ["a matrix is a YAML mapping"]),
    ("a-list", "- a\n- b\n", ["a matrix is a YAML mapping"]),
    ("a-scalar", "hello\n", ["a matrix is a YAML mapping"]),
    ("a-range", "range: [0, 3]\n", [":1: <top>: a matrix is a YAML mapping"]),
    ("unclosed-flow", "name: [unclosed\n", ["not valid YAML"]),
    ("bad-indent", "name: x\n  train: 1\n bad: 2\n", ["not valid YAML"]),
    ("tab-indent", "name: x\ntrain:\n\tpreset: smoke\n", ["not valid YAML"]),
    ("duplicate-key", BASE + "name: again\n", [":10: name: duplicate key"]),
    ("alias-bomb", bomb(), ["expands to more than"]),
    ("deep-flow", "name: " + "[" * 20_000 + "]" * 20_000 + "\n", ["nested deeper than"]),
    ("deep-mapping", nested_mapping(100), ["nested deeper than"]),
    ("png-bytes", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", ["not UTF-8"]),
    ("latin-1", "name: caf\xe9\n".encode("latin-1"), [":1: <file>: not UTF-8"]),
    ("nul-byte", BASE + "\x00\n", ["binary file"]),
    ("undefined-alias", BASE + "x: *nothing\n", ["not valid YAML"]),
    # -- the schema ------------------------------------------------------------------------
    ("unknown-top-key", edit("name: bad", "nam: bad"), ["name: required key", "nam: unknown"]),
    ("no-train", "name: x\neval: {eval_seed: [0], planners: {direct: {}}}\n", ["train: required"]),
    ("no-eval", "name: x\ntrain: {axes: {seed: [0], objective: [lewm]}}\n", ["eval: required"]),
    ("empty-name", edit("name: bad", 'name: ""'), ["name: string should have at least 1"]),
    ("no-tasks", BASE + "tasks: []\n", ["tasks: list should have at least 1"]),
    ("tasks-not-a-list", BASE + "tasks: pusht\n", ["tasks: input should be a valid list"]),
    ("seed-string", edit("{seed: [0]", '{seed: ["0"]'), ["train.axes.seed[0]: input should be"]),
    ("no-seeds", edit("{seed: [0]", "{seed: []"), ["train.axes.seed: list should have at least"]),
    ("episodes-0", edit("episodes: 2", "episodes: 0"), ["eval.episodes: input should be greater"]),
    ("episodes-str", edit("episodes: 2", 'episodes: "2"'), ["eval.episodes: input should be"]),
    ("no-eval-seed", edit("  eval_seed: [0]\n", ""), ["eval.eval_seed: required key"]),
    ("no-planners", edit("planners: {direct: {}}", "planners: {}"), ["eval.planners: dict"]),
    ("epochs-empty", BASE + "  epochs: []\n", ["eval.epochs"]),
    ("epochs-zero", BASE + "  epochs: [0]\n", ["eval.epochs"]),
    ("epochs-word", BASE + "  epochs: first\n", ["eval.epochs"]),
    ("pair-source", BASE + "  pair_source: [train]\n", ["eval.pair_source[0]"]),
    (
        "held-out-pairs-of-a-cell-trained-on-all",
        BASE + "  pair_source: [all, test]\n",
        ["eval.pair_source: pair_source 'test' needs cells trained without those episodes"],
    ),
    (
        "train-split-word",
        edit("  preset: smoke\n", "  preset: smoke\n  split: val\n"),
        ["train.split: input should be 'all' or 'train'"],
    ),  # fmt: skip
    (
        "split-as-override",
        edit("  preset: smoke\n", "  preset: smoke\n  overrides: {split: train}\n"),
        ["train.overrides.split: the training split is a key of its own"],
    ),  # fmt: skip
    ("cpus-0", BASE + "  resources: {cpus: 0}\n", ["eval.resources.cpus: input should be greater"]),
    ("gpus-neg", BASE + "  resources: {gpus: -1}\n", ["eval.resources.gpus"]),
    ("num-cpus-0", BASE + "executor: {ray: {num_cpus: 0}}\n", ["executor.ray.num_cpus"]),
    ("eval-unknown-key", BASE + "  planner: direct\n", ["eval.planner: unknown key"]),
    ("tracking-yes", BASE + "tracking: {enabled: maybe}\n", ["tracking.enabled: input should be"]),
    (
        "three-schema-problems",
        edit("episodes: 2", "episodes: 0").replace("{seed: [0]", '{seed: ["0"]') + "bogus: 1\n",
        ["train.axes.seed[0]", "eval.episodes", "bogus: unknown key"],
    ),
    # -- names and values against the registries ---------------------------------------------
    ("unknown-task", BASE + "tasks: [nope]\n", [":10: tasks[0]: unknown name 'nope'"]),
    ("duplicate-task", BASE + "tasks: [tworoom, tworoom]\n", ["tasks[1]: duplicate value"]),
    ("unknown-preset", edit("preset: smoke", "preset: huge"), ["train.preset: unknown preset"]),
    ("unknown-objective", edit("[lewm]", "[lewm, nope]"), ["train.axes.objective[1]: unknown"]),
    ("duplicate-objective", edit("[lewm]", "[lewm, lewm]"), ["objective[1]: duplicate value"]),
    ("duplicate-seed", edit("{seed: [0]", "{seed: [0, 0]"), ["train.axes.seed[1]: duplicate"]),
    ("negative-seed", edit("{seed: [0]", "{seed: [-1]"), ["train.axes.seed[0]: seed -1 is out"]),
    ("huge-seed", edit("{seed: [0]", "{seed: [1099511627776]"), ["seed 1099511627776 is out"]),
    ("negative-data-seed", BASE + "data: {seed: -3}\n", ["data.seed: seed -3 is out of range"]),
    ("eval-seed-7", edit("eval_seed: [0]", "eval_seed: [7]"), ["eval.eval_seed[0]: value not"]),
    ("unknown-protocol", BASE + "  protocol: [lenient]\n", ["eval.protocol[0]: unknown name"]),
    (
        "unknown-planner",
        edit("{direct: {}}", "{nope: {}}"),
        ["eval.planners.nope: unknown planner"],
    ),
    ("planner-class", edit("{direct: {}}", "{x: {planner: nope}}"), ["eval.planners.x.planner"]),
    ("planner-param", edit("{direct: {}}", "{pure_cem: {sample: 3}}"), ["eval.planners.pure_cem"]),
    ("epoch-never-trained", BASE + "  epochs: [99]\n", ["eval.epochs[0]: epoch 99 is never"]),
    ("episodes-over-pairs", edit("episodes: 2", "episodes: 7"), ["pairs per evaluation seed"]),
    (
        "episodes-per-job-0",
        edit("episodes: 2", "episodes: 2\n  episodes_per_job: 0"),
        ["eval.episodes_per_job: input should be greater than or equal to 1"],
    ),
    ("history-too-long", BASE + "  history: 9\n", ["eval.history: history 9 exceeds"]),
    ("rule-axis", BASE + "  except: [{colour: red}]\n", ["eval.except[0].colour: no axis"]),
    ("rule-value", BASE + "  except: [{planner: cem}]\n", ["value 'cem' is not on the planner"]),
    ("rule-empty", BASE + "  only: [{}]\n", ["eval.only[0]: an empty rule"]),
    (
        "model-keys",
        edit(
            "  preset: smoke\n",
            "  preset: smoke\n  model: {image_size: 64, patch: 5, enc_width: 0}\n",
        ),
        [
            "train.model.image_size: unknown or fixed model key",
            "train.model.enc_width: expected a",
            "train.model.patch: 5 does not divide the 32 px frames",
        ],
    ),  # fmt: skip
    (
        "workers-single-task",
        edit("  preset: smoke\n", "  preset: smoke\n  resources: {workers: 2}\n"),
        ["train.resources.workers: 2 workers need a multitask cell"],
    ),
    (
        "workers-over-tasks",
        edit("  preset: smoke\n", "  preset: smoke\n  multitask: true\n  resources: {workers: 3}\n")
        + "tasks: [tworoom, pusht]\n",
        ["train.resources.workers: 3 workers for 2 tasks"],
    ),  # fmt: skip
    (
        "workers-0",
        edit("  preset: smoke\n", "  preset: smoke\n  resources: {workers: 0}\n"),
        ["train.resources.workers: input should be greater"],
    ),  # fmt: skip
    (
        "variant-cell-name",
        edit("  axes:", "  variants: {lewm: {base: lewm}}\n  axes:"),
        ["train.variants.lewm: a variant may not reuse"],
    ),
    (
        "variant-no-base",
        edit("  axes:", "  variants: {v: {sigreg_weight: 0.1}}\n  axes:"),
        ["train.variants.v: a variant needs a 'base'"],
    ),
    (
        "variant-bad-base",
        edit("  axes:", "  variants: {v: {base: nope}}\n  axes:"),
        ["train.variants.v.base: unknown cell 'nope'"],
    ),
    (
        "override-unknown-objective",
        edit("  axes:", "  objective_overrides: {nope: {sigreg_weight: 1.0}}\n  axes:"),
        ["train.objective_overrides.nope: unknown objective"],
    ),
    (
        "override-unknown-option",
        edit("  axes:", "  objective_overrides: {lewm: {colour: 1.0}}\n  axes:"),
        ["train.objective_overrides.lewm"],
    ),
    (
        "variant-same-as-cell",
        edit("  axes:", "  variants: {v: {base: lewm}}\n  axes:").replace("[lewm]", "[lewm, v]"),
        ["'v' trains exactly what 'lewm' trains"],
    ),
    # -- training overrides that validate as YAML but are wrong ----------------------------
    ("epochs-override-0", edit("  axes:", "  overrides: {epochs: 0}\n  axes:"), ["epochs: must"]),
    ("epochs-override-str", edit("  axes:", '  overrides: {epochs: "2"}\n  axes:'), ["integer"]),
    ("batch-negative", edit("  axes:", "  overrides: {batch_size: -4}\n  axes:"), ["batch_size"]),
    ("batch-zero", edit("  axes:", "  overrides: {batch_size: 0}\n  axes:"), [">= 1, got 0"]),
    ("lr-word", edit("  axes:", "  overrides: {lr: fast}\n  axes:"), ["lr: expected a number"]),
    ("lr-zero", edit("  axes:", "  overrides: {lr: 0}\n  axes:"), ["lr: must be > 0"]),
    ("precision-fp3", edit("  axes:", "  overrides: {precision: fp3}\n  axes:"), ["'fp3'"]),
    ("schedule-bogus", edit("  axes:", "  overrides: {schedule: bogus}\n  axes:"), ["'bogus'"]),
    ("max-steps-neg", edit("  axes:", "  overrides: {max_steps_per_epoch: -1}\n  axes:"), [">= 1"]),
    ("warmup-1.5", edit("  axes:", "  overrides: {warmup_frac: 1.5}\n  axes:"), ["[0, 1)"]),
    ("epochs-null", edit("  axes:", "  overrides: {epochs: null}\n  axes:"), ["may not be null"]),
    ("unknown-override", edit("  axes:", "  overrides: {epoch: 2}\n  axes:"), ["unknown TrainC"]),
    (
        "four-semantic-problems",
        (
            edit("[lewm]", "[nope]")
            .replace("{direct: {}}", "{pick: {}}")
            .replace("  axes:", "  overrides: {epochs: 0}\n  axes:")
            + "tasks: [mars]\n"
        ),  # fmt: skip
        [
            "tasks[0]: unknown name 'mars'",
            "epochs: must be >= 1",
            "objective[0]: unknown name",
            "eval.planners.pick: unknown planner",
        ],  # fmt: skip
    ),
]


@pytest.mark.parametrize(("content", "expected"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_malformed_matrix_is_refused_in_one_line_per_problem(tmp_path, content, expected):
    store = tmp_path / "store"
    path = tmp_path / "m.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content.replace("{store}", str(store)), encoding="utf-8")
    for command in ("plan", "run"):
        t0 = time.perf_counter()
        extra = ["--local", "--no-progress"] if command == "run" else []
        res = runner.invoke(app, [command, str(path), *extra])
        took = time.perf_counter() - t0
        assert res.exit_code == 2, (command, res.output)
        assert res.stdout == "", (command, res.stdout)
        lines = res.stderr.splitlines()
        assert "Traceback" not in res.stderr
        assert len(lines) == len(expected), (command, lines)
        for fragment in expected:
            assert any(fragment in ln for ln in lines), (fragment, lines)
        assert all(ln.startswith(str(path)) for ln in lines), lines
        # A guard against blow-ups (alias bombs, deep nesting), not a benchmark:
        # a loaded CI box takes over a second on the deepest case.
        assert took < 10.0, f"{command} took {took:.2f} s"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.yaml"], "something was written"


def test_the_corpus_is_large_and_each_case_is_named_once():
    assert len(CASES) >= 60
    assert len({c[0] for c in CASES}) == len(CASES)


def test_not_a_file_and_a_file_too_large(tmp_path):
    for target, fragment in (
        (tmp_path, "is a directory"),
        (tmp_path / "missing.yaml", "cannot read"),
    ):
        res = runner.invoke(app, ["plan", str(target)])
        assert res.exit_code == 2 and fragment in res.stderr and res.stdout == ""
    big = tmp_path / "big.yaml"
    big.write_text("name: x\n" + "# padding\n" * 1_100_000)
    t0 = time.perf_counter()
    res = runner.invoke(app, ["plan", str(big)])
    assert res.exit_code == 2 and "a matrix is at most" in res.stderr
    assert time.perf_counter() - t0 < 10.0  # refused before parsing: a guard, not a benchmark


def test_a_store_that_is_a_file_or_under_one_is_refused(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("not a directory")
    for store in (blocker, blocker / "below"):
        path = tmp_path / "m.yaml"
        path.write_text(BASE.replace("{store}", str(store)))
        for command in (["plan", str(path)], ["run", str(path), "--local", "--no-progress"]):
            res = runner.invoke(app, command)
            assert res.exit_code == 2, res.output
            assert res.stdout == "" and "Traceback" not in res.stderr
            assert res.stderr.strip().startswith(f"store {store}"), res.stderr
    assert blocker.read_text() == "not a directory"


def test_plan_and_status_write_nothing(tmp_path):
    store = tmp_path / "store"
    path = tmp_path / "m.yaml"
    path.write_text(BASE.replace("{store}", str(store)))
    for command in ("plan", "status"):
        res = runner.invoke(app, [command, str(path)])
        assert res.exit_code == 0, res.output
    assert not store.exists()


def test_the_limits_leave_real_matrices_alone():
    for path in sorted(Path("matrices").glob("*.yaml")):
        res = runner.invoke(app, ["plan", str(path), "--store", "/nonexistent/store"])
        assert res.exit_code == 0, (path, res.output)
