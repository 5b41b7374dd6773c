import io
import json
import logging
import os
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from benchmarks.startup import loaded_modules
from cli.main import app

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]


def test_bad_options_exit_2_on_stderr_all_at_once_and_write_nothing(tmp_path):
    out = tmp_path / "data"
    res = runner.invoke(
        app, ["data", "nope", "--out", str(out), "--preset", "huge", "--episodes", "0"]
    )
    assert res.exit_code == 2
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert any("TASK: unknown task 'nope'" in ln and "tworoom" in ln for ln in lines)
    assert any("--preset: unknown preset 'huge'" in ln and "laptop" in ln for ln in lines)
    assert any("--episodes: must be >= 1" in ln for ln in lines)
    assert not out.exists()


def test_click_usage_errors_are_one_line_on_stderr():
    res = runner.invoke(app, ["plan", "--no-such-option"])
    assert res.exit_code == 2 and res.stdout == ""
    assert res.stderr.strip().splitlines() == ["intact plan: No such option: --no-such-option"]


def test_plan_counts_the_laptop_matrix():
    res = runner.invoke(app, ["plan", "matrices/laptop.yaml"])
    assert res.exit_code == 0, res.output
    assert re.search(r"│ evaluate\s+│\s+36 │", res.output), res.output  # 18 in two shards


def test_plan_rejects_a_malformed_matrix_with_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: x\n"
        "train: {axes: {seed: [0], objective: [nope]}}\n"
        "eval: {eval_seed: [0], planners: {direct: {}}}\n"
    )
    res = runner.invoke(app, ["plan", str(bad)])
    assert res.exit_code == 2 and res.stdout == ""
    assert "bad.yaml:2: train.axes.objective[0]: unknown name 'nope'" in res.stderr


def test_data_command_generates_a_task_dataset_with_progress(tmp_path):
    out = tmp_path / "pt"
    res = runner.invoke(
        app, ["data", "pusht", "--out", str(out), "--preset", "smoke", "--workers", "1"]
    )
    assert res.exit_code == 0, res.output
    assert (out / "pusht.h5").exists() and (out / "manifest.json").exists()
    assert "expert success" in res.output
    bad = runner.invoke(app, ["data", "nope", "--out", str(out)])
    assert bad.exit_code == 2 and "allowed" in bad.output


def _records_file(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = [
        dict(task=t, objective="g", planner=p, protocol="official", epoch=1, train_seed=s,
             eval_seed=0, episode=e, start_id=e, goal_id=e + 25,
             success=(e + 2 * s + (p == "direct")) % 4 > 0, final_distance=float(e % 4 + s),
             planning_ms=1.0 + e)
        for t in ("a", "b") for p in ("direct", "random") for s in (0, 1) for e in range(6)
    ]  # fmt: skip
    path = tmp_path / "episodes.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    return path


def test_results_commands_on_a_records_file(tmp_path):
    path = str(_records_file(tmp_path))
    res = runner.invoke(app, ["results", "table", path, "--format", "latex"])
    assert res.exit_code == 0, res.output
    assert r"\begin{tabular}{llrrrr}" in res.output and r"\textbf{" in res.output
    res = runner.invoke(app, ["results", "table", path, "--rows", "planner", "--columns",
                              "task", "-f", "objective=g", "--format", "json"])  # fmt: skip
    assert res.exit_code == 0 and '"row_axes": [\n    "planner"' in res.output
    res = runner.invoke(app, ["results", "compare", path, "--a", "planner=direct", "--b",
                              "planner=random", "--format", "markdown"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "| direct | random | 24 |" in res.output
    res = runner.invoke(app, ["results", "mcnemar", path, "--a", "planner=direct", "--b",
                              "planner=random", "--boot", "100", "--format", "json"])  # fmt: skip
    assert res.exit_code == 0 and '"pairs": 24' in res.output
    res = runner.invoke(app, ["results", "correlate", path, "--metric", "final_distance",
                              "--center", "task,planner", "--boot", "100"])  # fmt: skip
    assert res.exit_code == 0 and "Pearson" in res.output
    out = tmp_path / "fig" / "bars"
    res = runner.invoke(app, ["results", "plot", path, "bars", "--out", str(out)])
    assert res.exit_code == 0 and (tmp_path / "fig" / "bars.png").exists()
    res = runner.invoke(app, ["results", "report", path, "--out", str(tmp_path / "rep")])
    assert res.exit_code == 0, res.output
    assert "## Fingerprints" in (tmp_path / "rep" / "report.md").read_text()


def test_results_bad_input_exits_2_naming_the_problem(tmp_path):
    path = str(_records_file(tmp_path))
    cases = [
        (["results", "table", path, "--rows", "nope"], "no column 'nope'"),
        (["results", "table", path, "--format", "yaml"], "allowed"),
        (["results", "table", str(tmp_path / "missing.parquet")], "missing.parquet"),
        (["results", "table", path, "-f", "epoch"], "KEY=VALUE"),
        (["results", "compare", path, "--a", "planner=direct", "--b", "task=a"], "same columns"),
        (["results", "plot", path, "pie", "--out", str(tmp_path / "x")], "allowed"),
        (["results", "correlate", path, "--metric", "nope"], "no column 'nope'"),
    ]
    for args, message in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert message in res.output, (args, res.output)


def test_results_table_of_a_matrix_without_records(tmp_path):
    res = runner.invoke(app, ["results", "table", "matrices/laptop.yaml", "--store",
                              str(tmp_path / "store")])  # fmt: skip
    assert res.exit_code == 0 and "no records yet" in res.output


def test_version_short_help_and_completion_follow_click_conventions():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.startswith("intact-matrix ")
    for args in (["-h"], ["plan", "-h"], ["results", "table", "-h"]):
        res = runner.invoke(app, args)
        assert res.exit_code == 0 and "Usage:" in res.stdout, args
    res = runner.invoke(app, ["--help"])
    assert "--install-completion" in res.stdout


def test_plan_explain_shows_where_a_job_comes_from(tmp_path):
    args = ["plan", "matrices/laptop.yaml", "--store", str(tmp_path / "s"), "--explain"]
    res = runner.invoke(app, [*args, "kind=train,objective=goal_intact,seed=42"])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].startswith("train train-") and lines[0].endswith("0/1 checkpoints")
    assert "  seed = 42  (matrices/laptop.yaml:15: train.axes.seed[1])" in lines
    assert "  objective = goal_intact  (matrices/laptop.yaml:16: train.axes.objective[1])" in lines
    train_id = lines[0].split()[1].rstrip(":")
    res = runner.invoke(app, [*args, train_id[:12]])
    # the cell, then its 6 evaluations of 50 episodes, each as two jobs of 25
    assert res.stdout.startswith(f"train {train_id}: ")
    assert res.stdout.count(f"evaluate (after {train_id} epoch 7)") == 12
    res = runner.invoke(app, [*args, "planner=nope"])
    assert res.exit_code == 0 and "no job of this matrix matches" in res.stdout
    assert not (tmp_path / "s").exists()


def test_plan_explain_names_the_block_that_declared_a_job(tmp_path):
    """In a matrix of blocks, a job's task comes from its own block's line, and the shared
    axes from the file's: not the first block's (which knows nothing of PushT)."""
    args = ["plan", "matrices/laptop-4task.yaml", "--store", str(tmp_path / "s"), "--explain"]
    res = runner.invoke(app, [*args, "kind=train,task=pusht,objective=lewm,seed=42"])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    text = Path("matrices/laptop-4task.yaml").read_text().splitlines()

    def line(prefix: str) -> int:
        return next(i for i, t in enumerate(text, 1) if t.startswith(prefix))

    pusht = line("  - tasks: [pusht")
    block = sum(t.startswith("  - tasks:") for t in text[: pusht - 1])
    where = f"matrices/laptop-4task.yaml:{pusht}: blocks[{block}].tasks[0]"
    assert f"  task = pusht  ({where})" in lines
    seed = line("    seed: [0, 42]")
    assert f"  seed = 42  (matrices/laptop-4task.yaml:{seed}: train.axes.seed[1])" in lines
    assert '"epochs": 12' in res.stdout  # the block's own training override
    assert '"patch": 8' in res.stdout  # and its own model size
    res = runner.invoke(app, [*args, "kind=train,task=cube,objective=lewm,seed=0"])
    cube = line("  - tasks: [cube")
    assert f"  task = cube  (matrices/laptop-4task.yaml:{cube}: blocks[0].tasks[0])" in res.stdout
    assert '"epochs": 9' in res.stdout
    assert not (tmp_path / "s").exists()


# What `import cli.main` (so `intact --help` and `--version`) must not load: each costs from
# a tenth of a second (pydantic, h5py) to two (torch). numpy and gymnasium are not in it:
# `import intact` registers the tasks with gymnasium (intact/tasks/__init__.py), and that
# file and intact/__init__.py are in every job kind's code identity, so moving the import
# would give every job of every store a new id.
HEAVY = ("torch", "ray", "mlflow", "optuna", "matplotlib", "duckdb", "pyarrow", "pydantic",
         "h5py")  # fmt: skip
INTACT = Path(sys.executable).with_name("intact")  # the console script of this environment


def test_the_console_script_imports_no_heavy_library_until_a_command_needs_it():
    """The import budget of `intact --help` and `--version`: torch, Ray, MLflow, Optuna,
    matplotlib, DuckDB, Arrow and pydantic load only inside the commands that use them."""
    code = (
        "import sys, json; import cli.main; "
        f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)  # fmt: skip
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


# What reading a matrix must not load: `intact plan` and a refused matrix resolve every
# job (planners, objectives, model and training configurations) without torch, Ray, MLflow
# or Optuna; each of those would cost from half a second to two (issue 31's budgets: a
# refusal <= 1 s, the demo's plan <= 1.5 s).
MATRIX_HEAVY = ("torch", "ray", "mlflow", "optuna", "matplotlib")


@pytest.mark.parametrize("case", ["plan", "refusal"])
def test_reading_a_matrix_imports_no_torch_ray_or_mlflow(tmp_path, case):
    """The import budget of the commands that only read a matrix: the demo's `plan`, and a
    matrix refused for an unknown key, load none of MATRIX_HEAVY."""
    if case == "plan":
        args = ["plan", str(ROOT / "matrices" / "laptop.yaml"), "--store", str(tmp_path / "s")]
        want_rc = 0
    else:
        bad = tmp_path / "bad.yaml"
        bad.write_text((ROOT / "matrices" / "laptop.yaml").read_text() + "bogus: 1\n")
        args, want_rc = ["plan", str(bad)], 2
    rc, loaded = loaded_modules(args, MATRIX_HEAVY, cwd=tmp_path)
    assert rc == want_rc
    assert loaded == []


def _wall_s(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(INTACT), *args], capture_output=True, check=True, timeout=60)
    return time.perf_counter() - t0


def test_version_and_help_answer_at_once():
    """The goal is 0.3 s each (issue 31, on a 2-core laptop); the bound here is 1.5 s on the
    best of three runs, so a machine busy with a training run does not fail the test while
    an import of torch or DuckDB at start-up (a second or more) still does."""
    for args in (["--version"], ["--help"]):
        best = min(_wall_s(args) for _ in range(3))
        assert best < 1.5, (args, best)


def test_version_prints_the_science_identity_jobs_rest_on():
    from intact.provenance import code_identity, science_identity

    assert science_identity() == str(code_identity())
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and f"science {science_identity()})" in res.stdout


def test_bash_completion_completes_commands_and_installs_its_script(tmp_path):
    """Click's protocol: the script bash sources runs `intact` with `_INTACT_COMPLETE=
    complete_bash`, the words typed and the cursor's word; `--install-completion` (from bash)
    writes that script under a HOME of the test's own (never the user's ~/.bashrc)."""
    typed = [("intact pl", "1", ["plan"]), ("intact results ta", "2", ["table"]),
             ("intact run --qu", "2", ["--quiet"])]  # fmt: skip
    for words, cword, want in typed:
        env = {**os.environ, "_INTACT_COMPLETE": "complete_bash", "COMP_WORDS": words,
               "COMP_CWORD": cword}  # fmt: skip
        got = subprocess.run([str(INTACT)], env=env, capture_output=True, text=True, timeout=60)
        assert got.returncode == 0 and got.stdout.split() == want, (words, got)
    # typer detects the shell from the process tree (the option takes no value): run from
    # bash, as a user types it (under `make` the parent is sh, which typer does not support)
    # (`; exit $?` keeps bash from exec'ing the command in its own place)
    show = ["bash", "-c", f"'{INTACT}' --show-completion; exit $?"]
    shown = subprocess.run(show, capture_output=True, text=True, timeout=60)
    assert shown.returncode == 0, (shown.stdout, shown.stderr)
    assert "_INTACT_COMPLETE=complete_bash" in shown.stdout
    assert "complete -o default -F _intact_completion intact" in shown.stdout
    home = tmp_path / "home"
    home.mkdir()
    install = ["bash", "-c", f"'{INTACT}' --install-completion; exit $?"]
    env = {**os.environ, "HOME": str(home)}
    done = subprocess.run(install, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, (done.stdout, done.stderr)
    script = home / ".bash_completions" / "intact.sh"
    assert script.read_text() == shown.stdout.rstrip("\n")
    assert f"source '{script}'" in (home / ".bashrc").read_text()
    # and bash itself completes through the installed script
    bash = (f"source '{script}'; COMP_WORDS=(intact pl); COMP_CWORD=1; "
            '_intact_completion intact; echo "${COMPREPLY[@]}"')  # fmt: skip
    path = f"{INTACT.parent}{os.pathsep}{os.environ.get('PATH', '')}"
    got = subprocess.run(["bash", "-c", bash], env={**os.environ, "PATH": path},
                         capture_output=True, text=True, check=True, timeout=60)  # fmt: skip
    assert got.stdout.split() == ["plan"]


def test_no_color_leaves_every_escape_code_out_of_the_help():
    """Forced to a terminal (FORCE_COLOR), the help is styled; with NO_COLOR it carries no
    ANSI code at all (rich alone would keep bold and dim)."""
    env = {k: v for k, v in os.environ.items() if k != "NO_COLOR"}
    env.update(FORCE_COLOR="1", TERM="xterm-256color")
    styled = subprocess.run([str(INTACT), "--help"], env=env, capture_output=True, text=True,
                            check=True, timeout=60)  # fmt: skip
    assert "\x1b[" in styled.stdout
    plain = subprocess.run([str(INTACT), "--help"], env={**env, "NO_COLOR": "1"},
                           capture_output=True, text=True, check=True, timeout=60)  # fmt: skip
    assert "\x1b[" not in plain.stdout and "Usage: intact" in plain.stdout


def test_no_color_leaves_every_escape_code_out_of_the_console(monkeypatch):
    """The console every command prints to, forced to a terminal: styled tables and markup,
    and not one escape code under NO_COLOR."""
    from rich.table import Table

    from cli.main import _console

    def printed() -> str:
        console = _console()
        console.file = io.StringIO()
        table = Table("kind", title="jobs")
        table.add_row("[red]failed[/] train")
        console.print(table)
        console.print("[bold]ran[/] {}")
        return console.file.getvalue()

    monkeypatch.setenv("FORCE_COLOR", "1")
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.delenv("NO_COLOR", raising=False)
    assert "\x1b[" in printed()
    monkeypatch.setenv("NO_COLOR", "1")
    text = printed()
    assert "\x1b[" not in text and "failed train" in text and "ran {}" in text


TINY = """\
name: tiny
store: {store}
tasks: [tworoom]
tracking: {{enabled: false}}
train: {{preset: smoke, axes: {{seed: [0], objective: [goal_intact]}}}}
eval: {{eval_seed: [0], episodes: 2, planners: {{direct: {{}}}}}}
"""


class Chatty:
    """An executor that runs nothing and says what a run says (a stage, two finished jobs, a
    failure, a debug record of an intact logger): the cheapest `intact run` there is."""

    name = "chatty"
    can_watch = False

    def run(self, loaded, store, code, options=None):
        from orchestrator.executors.base import RunReport

        prog = options.progress
        prog.stage("evaluate", 2)
        prog.advance("evaluate")
        prog.advance("evaluate")
        (options.log or prog.log)("[red]failed[/] evaluate e-1: RuntimeError: boom")
        logging.getLogger("orchestrator.chatty").debug("a debug record of chatty")
        return RunReport(ran=Counter(evaluate=1), failed=["e-1"])


@pytest.fixture
def chatty(monkeypatch):
    from orchestrator.executors import EXECUTORS, Registered, SerialOptions

    monkeypatch.setitem(EXECUTORS, "chatty", Registered("chatty", SerialOptions,
                                                        lambda _: Chatty()))  # fmt: skip


def test_run_quiet_prints_errors_and_the_final_table_verbose_adds_the_debug_log(
    tmp_path, chatty, caplog
):
    matrix = tmp_path / "m.yaml"
    matrix.write_text(TINY.format(store=tmp_path / "s"))
    args = ["run", str(matrix), "--executor", "chatty"]
    level = logging.getLogger("orchestrator").level
    normal = runner.invoke(app, args)
    assert normal.exit_code == 1, normal.output  # the failure
    assert "evaluate: 1/2" in normal.stdout and "ran {'evaluate': 1}" in normal.stdout
    assert "a debug record" not in caplog.text
    quiet = runner.invoke(app, [*args, "-q"])
    assert quiet.exit_code == 1
    assert "evaluate: 1/2" not in quiet.stdout and "ran {" not in quiet.stdout
    assert "failed evaluate e-1: RuntimeError: boom" in quiet.stdout  # errors are printed
    assert "no records yet for this matrix" in quiet.stdout  # and the final table
    assert "failures are listed by" in quiet.stdout
    verbose = runner.invoke(app, [*args, "--verbose"])
    assert verbose.exit_code == 1
    assert f"matrix 'tiny' ({matrix}), store {tmp_path / 's'}, executor chatty" in verbose.stdout
    assert "evaluate: 1/2" in verbose.stdout and "ran {'evaluate': 1}" in verbose.stdout
    assert "a debug record of chatty" in caplog.text
    assert "code identity per job kind" in caplog.text
    assert logging.getLogger("orchestrator").level == level  # as it was before the command
    both = runner.invoke(app, [*args, "-q", "-v"])
    assert both.exit_code == 2 and "--quiet and --verbose: one or the other" in both.stderr


def test_verbose_progress_is_lines_on_a_terminal_too():
    """On a terminal `run` draws bars; `-v` prints the lines a log gets instead, and `-q`
    nothing."""
    from rich.console import Console

    from orchestrator.commands import progress_for

    terminal = Console(file=io.StringIO(), force_terminal=True)
    assert progress_for(terminal, 0, bars=True).plain is False  # bars
    assert progress_for(terminal, 1, bars=True).plain is True  # a line per event
    assert progress_for(terminal, 1, bars=False).plain is True
    assert progress_for(terminal, -1, bars=True).enabled is False


SEARCH = (
    TINY
    + """\
data: {{episodes: 40}}
search:
  space:
    objective.goal_weight: {{categorical: [0.1]}}
  sampler: {{name: grid}}
  trials: 1
  objective: {{planner: direct}}
  confirm: {{top: 1, seeds: [7]}}
"""
)


def test_search_quiet_prints_the_study_only_verbose_adds_progress_lines(tmp_path, chatty):
    """Each call on a store of its own: a second call on one store finds its grid visited."""
    matrix = tmp_path / "m.yaml"
    matrix.write_text(SEARCH.format(store=tmp_path / "s"))

    def search(*flags: str) -> str:
        store = tmp_path / f"s{'-'.join(flags)}"
        args = ["search", str(matrix), "--store", str(store), "--executor", "chatty"]
        res = runner.invoke(app, [*args, "--no-confirm", *flags])
        assert res.exit_code == 0, res.output
        return res.stdout

    normal = search()
    assert "trials 0-0: " in normal and "trial 0 failed" in normal
    assert "search: 0 trials scored, 0 pruned, 1 failed" in normal
    assert "evaluate: 1/2" not in normal  # a search draws no progress
    assert "failed evaluate e-1" in normal and "study " in normal
    quiet = search("-q")
    assert "trials 0-0" not in quiet and "search: " not in quiet
    assert "failed evaluate e-1" in quiet  # a job's error
    assert "study " in quiet and "│ fail " in quiet  # and the study: trial 0 failed
    verbose = search("-v")
    assert "evaluate: 1/2" in verbose and "search: 0 trials scored" in verbose


def test_schema_prints_the_matrix_json_schema():
    from orchestrator.matrix.schema import matrix_json_schema

    res = runner.invoke(app, ["schema"])
    assert res.exit_code == 0, res.output
    assert res.stdout == json.dumps(matrix_json_schema(), indent=2, sort_keys=True) + "\n"
    assert "Print the matrix file's JSON Schema" in runner.invoke(app, ["--help"]).stdout


def test_plan_notes_cells_that_train_bf16_on_cpus(tmp_path):
    """bf16 autocast without a GPU, under the portable kernels (emulated bf16), gets one note
    line saying the cost and the three ways out; fp32, a GPU or the native mode get none."""
    base = (
        "name: p\nstore: {store}\ntrain:\n  preset: smoke\n"
        "  axes: {{seed: [0], objective: [lewm]}}\n"
        "{extra}eval: {{eval_seed: [0], episodes: 2, planners: {{direct: {{}}}}}}\n"
    )

    def plan(extra: str, env: dict[str, str] | None = None) -> str:
        path = tmp_path / f"m{abs(hash(extra))}.yaml"
        path.write_text(base.format(store=tmp_path / "s", extra=extra))
        res = runner.invoke(app, ["plan", str(path)], env=env)
        assert res.exit_code == 0, res.output
        return res.output

    bf16 = "  overrides: {precision: bf16}\n"
    note = "note: the smoke cells train under bf16 autocast on CPUs"
    out = plan(bf16)
    assert note in out and "INTACT_NUMERICS=native" in out and "precision: fp32" in out
    assert note not in plan("")
    assert note not in plan(bf16 + "  resources: {gpus: 1}\n")
    assert note not in plan(bf16, env={"INTACT_NUMERICS": "native"})
