"""Every shell command printed in the README, the getting-started page and the tutorials is
extracted from its fenced block and accounted for here, so none can rot: it is run at smoke
size (the substitution that makes it cheap written beside it), or covered by a named test
that runs the same thing for real (a cluster, a bucket, a recursion), or, where this machine
cannot run it at all (no docker daemon, no Kubernetes), validated by a named test. A command
the docs gain, or one they drop, fails `test_every_docs_command_is_classified` until the
table below says how it is exercised. The smoke runs share one store per matrix and run on
the serial executor (no Ray, nothing off 127.0.0.1)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
PAGES: tuple[Path, ...] = (
    ROOT / "README.md",
    ROOT / "docs" / "getting-started.md",
    *sorted((ROOT / "docs" / "tutorials").glob("*.md")),
)
SHELL = {"bash", "sh", "shell"}
TIMEOUT_S = 180  # per command; the slowest here takes about 10 s on 2 cores


# -- extraction ---------------------------------------------------------------------------

FENCE = re.compile(r"^(\s*)(```+|~~~+)\s*([\w+-]*)")


def _one_line(line: str) -> str:
    """A shell line without its trailing `# comment`, whitespace collapsed."""
    return " ".join(re.sub(r"(^|\s)#.*$", "", line).split())


def extract(text: str) -> list[str]:
    """Every command of a ```bash/sh/shell block (continuations joined, comments and blank
    lines dropped) and every `$ ` line of a ```console block, in page order."""
    commands: list[str] = []
    fence = lang = indent = ""
    pending = ""
    for raw in text.splitlines():
        m = FENCE.match(raw)
        if not fence:
            if m:
                indent, fence, lang = m[1], m[2], m[3].lower()
            continue
        if m and m[2].startswith(fence) and not m[3]:
            fence = ""
            continue
        line = raw[len(indent) :] if raw.startswith(indent) else raw.lstrip()
        if lang == "console":
            if line.startswith("$ "):
                commands.append(_one_line(line[2:]))
        elif lang in SHELL:
            if line.rstrip().endswith("\\"):
                pending += line.rstrip()[:-1] + " "
                continue
            command = _one_line(pending + line)
            pending = ""
            if command:
                commands.append(command)
    return commands


def docs_commands() -> dict[str, list[str]]:
    """command -> the pages (relative to the checkout) that print it."""
    out: dict[str, list[str]] = {}
    for page in PAGES:
        for command in extract(page.read_text(encoding="utf-8")):
            out.setdefault(command, []).append(str(page.relative_to(ROOT)))
    return out


# -- the table: every docs command and how it is exercised ---------------------------------


@dataclass(frozen=True)
class Run:
    """Run here: `argv` is the command after `how`'s substitution. Placeholders: {intact}
    the console script; {tutorial} the console script with the tutorials' task and job kind
    registered (as their steps say); {laptop}/{search}/{weights} the smoke copies of
    matrices/laptop.yaml, matrices/laptop-search.yaml and docs/tutorials/weights-demo.yaml
    ({..._store} their stores); {tmp} a scratch folder. Commands of one `group` share a store
    and run in table order. `shows`: regular expressions the output must match; `writes`:
    files that must exist after; `same_table_as`: a command whose printed table this one
    must print again; `wrong`: where the docs' promise does not hold as printed (asserted
    as it is, and reported)."""

    how: str
    argv: str
    group: str = ""
    status: int = 0
    shows: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    same_table_as: str = ""
    wrong: str = ""


@dataclass(frozen=True)
class Covered:
    """Run for real by the named tests (`tests/test_x.py::test_name`)."""

    tests: tuple[str, ...]
    why: str


@dataclass(frozen=True)
class NotHere:
    """Cannot run on this machine (`reason`); the named tests validate what it applies."""

    reason: str
    validated_by: tuple[str, ...]


LAPTOP_SMOKE = (
    "matrices/laptop.yaml -> a copy of it in tmp with `train.preset: smoke`, 1 epoch instead "
    "of 7, `eval.episodes: 2`, a tmp store and the serial executor (substituted for the local "
    "Ray)"
)
SEARCH_SMOKE = (
    "matrices/laptop-search.yaml -> the tutorial's own rehearsal (smoke preset, 6 episodes, "
    "2 trials, confirm top 1 on seed 100) as a copy in tmp, a tmp store, the serial executor "
    "(substituted for the local Ray)"
)
TABLE_ROWS = (
    r"objective\s+planner\s+tworoom\s+macro",
    r"goal_intact\s+direct\s+[\d.]+ ± [\d.]+",
    r"goal_intact\s+random\s+[\d.]+ ± [\d.]+",
    r"lewm\s+pure_cem\s+[\d.]+ ± [\d.]+",
)
EPISODE_TABLE = "tests/test_docs.py::test_the_episode_table_tutorial_prints_what_its_page_shows"
TWO_NODES = "tests/test_ray_run.py::test_two_node_cluster"
SUBMIT = "tests/test_submit.py::test_a_matrix_runs_as_one_job_and_a_second_submit_starts_nothing"
KUBERAY = (
    "tests/test_deploy.py::"
    "test_kuberay_manifests_have_a_head_and_a_gpu_worker_group_on_the_project_image"
)
S3_SERIAL = (
    "tests/test_s3_store.py::test_the_serial_executor_on_a_bucket_writes_what_a_local_store_holds"
)
RUN_LAPTOP = ".venv/bin/intact run matrices/laptop.yaml"

COMMANDS: dict[str, Run | Covered | NotHere] = {
    # README.md, docs/getting-started.md
    ".venv/bin/intact plan matrices/laptop.yaml": Run(
        how="none: the shipped file as printed (plan reads the store, writes nothing)",
        argv="{intact} plan matrices/laptop.yaml",
        shows=(r"│ dataset\s+│\s+1 │", r"│ train\s+│\s+4 │", r"│ evaluate\s+│\s+36 │"),
    ),
    RUN_LAPTOP: Run(
        how=LAPTOP_SMOKE,
        argv="{intact} run {laptop}",
        group="laptop",
        shows=(
            r"ran \{'dataset': 1, 'train': 4, 'evaluate': 18\}, already done \{\}, failed 0",
            r"makespan [\d.]+ s against a lower bound of [\d.]+ s = [\d.]+x \(jobs' [\d,.]+ "
            r"core-s over \d+ CPUs",
        )
        + TABLE_ROWS,
    ),
    "make demo": Run(
        how="`make demo DEMO_MATRIX=<the laptop smoke copy>`, after the run above: the docs' "
        "second `make demo`, which executes nothing and prints the same table and the two "
        "paired tests behind the demo's claim",
        argv="make --no-print-directory demo DEMO_MATRIX={laptop}",
        group="laptop",
        shows=(r"ran \{\}, already done \{'dataset': 1, 'train': 4, 'evaluate': 18\}, failed 0",)
        + TABLE_ROWS
        + (
            r"goal_intact/direct vs lewm/pure_cem: exact McNemar on 12 matched episodes",
            r"goal_intact/direct vs goal_intact/random: exact McNemar on 12 matched episodes",
        ),
        same_table_as=RUN_LAPTOP,
    ),
    "make test": Covered(
        tests=("tests/test_makefile.py::test_a_target_runs_at_its_cheapest",),
        why="it runs the whole suite, this file included (a recursion); test_makefile runs "
        "`make test` with PYTEST_ARGS='--collect-only -q tests/test_makefile.py'",
    ),
    ".venv/bin/intact status matrices/laptop.yaml": Run(
        how=LAPTOP_SMOKE,
        argv="{intact} status {laptop}",
        group="laptop",
        shows=(r"│ evaluate\s+│\s+18 │\s+18 │", r"tworoom/goal_intact/seed42\s+│.*│ done"),
    ),
    ".venv/bin/intact results table matrices/laptop.yaml --format markdown": Run(
        how=LAPTOP_SMOKE,
        argv="{intact} results table {laptop} --format markdown",
        group="laptop",
        shows=(
            r"\| objective \| planner \| tworoom \| macro \|",
            r"\| goal_intact \| direct \| [\d.]+ ± [\d.]+ \|",
            r"\| lewm \| pure_cem \| [\d.]+ ± [\d.]+ \|",
        ),
    ),
    ".venv/bin/intact results table matrices/laptop.yaml --rows objective,planner,train_seed": Run(
        how=LAPTOP_SMOKE,
        argv="{intact} results table {laptop} --rows objective,planner,train_seed",
        group="laptop",
        shows=(
            r"objective\s+planner\s+train_seed\s+tworoom\s+macro",
            r"goal_intact\s+direct\s+0\s",
            r"lewm\s+pure_cem\s+42\s",
        ),
    ),
    ".venv/bin/intact results compare matrices/laptop.yaml --a objective=goal_intact "
    "--a planner=direct --b objective=lewm --b planner=pure_cem": Run(
        how=LAPTOP_SMOKE,
        argv="{intact} results compare {laptop} --a objective=goal_intact --a planner=direct"
        " --b objective=lewm --b planner=pure_cem",
        group="laptop",
        shows=(
            r"goal_intact/direct vs lewm/pure_cem: exact McNemar on 12 matched episodes",
            r"goal_intact/direct\s+lewm/pure_cem\s+12\s",
        ),
    ),
    ".venv/bin/intact results report matrices/laptop.yaml": Run(
        how=LAPTOP_SMOKE,
        argv="{intact} results report {laptop}",
        group="laptop",
        shows=(r"wrote .*report\.md, .*report\.html",),
        writes=("{laptop_store}/report/report.md", "{laptop_store}/report/report.html"),
    ),
    # docs/tutorials/adding-a-job-kind.md
    ".venv/bin/intact results correlate docs/tutorials/weights-demo.yaml --metrics weights "
    "--metric weights.l2 --target final_distance -f planner=pure_cem": Run(
        how="docs/tutorials/weights-demo.yaml -> a copy (already smoke) with a tmp store and "
        "the serial executor, run first; the `weights` kind registered by importing "
        "docs/tutorials/weight_norms.py (the tutorial's step 3)",
        argv="{tutorial} results correlate {weights} --metrics weights --metric weights.l2"
        " --target final_distance -f planner=pure_cem",
        group="weights",
        shows=(r"weights\.l2 +final_distance +8 ",),
    ),
    # docs/tutorials/adding-a-task.md
    ".venv/bin/intact data openroom --out /tmp/openroom --preset smoke": Run(
        how="/tmp/openroom -> tmp; the `openroom` task registered from docs/tutorials/openroom "
        "(the tutorial's Task(...) line, added to intact.tasks.REGISTRY by the launcher)",
        argv="{tutorial} data openroom --out {tmp}/openroom --preset smoke",
        shows=(r"wrote .*openroom\.h5 .*manifest\.json; expert success 100\.0%",),
        writes=("{tmp}/openroom/openroom.h5", "{tmp}/openroom/manifest.json"),
    ),
    # docs/tutorials/laptop-to-cluster.md
    "ray start --head --port 6379": Covered(
        tests=(TWO_NODES,),
        why="a Ray cluster: a head and a second node on 127.0.0.1 by ray.cluster_utils",
    ),
    "ray start --address HEAD:6379": Covered(
        tests=(TWO_NODES,), why="a node joining the head (ray.cluster_utils.add_node)"
    ),
    ".venv/bin/intact run matrices/laptop.yaml --address HEAD:6379 --store /shared/runs/laptop": (
        Covered(
            tests=(TWO_NODES,),
            why="a matrix run on a two-node Ray cluster into one store (through "
            "run_matrix_ray, not the --address option of the console script)",
        )
    ),
    ".venv/bin/intact submit matrices/laptop-cluster.yaml --address http://HEAD:8265": Covered(
        tests=(SUBMIT,), why="`intact submit` against a local Ray Jobs API on 127.0.0.1"
    ),
    "ray job logs intact-laptop-cluster-<hash> --address http://HEAD:8265 --follow": Covered(
        tests=(SUBMIT,),
        why="the submitted job's logs read through the same Jobs API (JobSubmissionClient)",
    ),
    ".venv/bin/intact status matrices/laptop-cluster.yaml": Covered(
        tests=(SUBMIT,), why="`intact status` on the store a submitted job wrote"
    ),
    "export AWS_ENDPOINT_URL=http://minio.internal:9000": Covered(
        tests=(S3_SERIAL,),
        why="its `aws` fixture sets AWS_ENDPOINT_URL to moto's S3 server on 127.0.0.1",
    ),
    "export AWS_ACCESS_KEY_ID=... AWS_SECRET_ACCESS_KEY=...": Covered(
        tests=(S3_SERIAL,),
        why="its `aws` fixture sets both credentials",
    ),
    ".venv/bin/intact run matrices/laptop-cluster.yaml --store s3://my-bucket/laptop": Covered(
        tests=(
            "tests/test_s3_store.py::test_plan_and_status_read_the_bucket",
            "tests/test_s3_store.py::"
            "test_an_unreachable_endpoint_or_a_missing_bucket_is_one_line_exit_2",
        ),
        why="`intact run` on a bucket store (moto on 127.0.0.1), and `run --store s3://...` "
        "on a wrong endpoint or bucket",
    ),
    "docker build -f docker/Dockerfile.cuda -t intact-matrix:cuda .": NotHere(
        reason="no docker daemon on this machine",
        validated_by=(
            "tests/test_deploy.py::test_dockerfiles_pass_hadolint",
            "tests/test_deploy.py::test_dockerfiles_copy_every_package_and_install_the_project",
        ),
    ),
    "kubectl apply -f docker/kuberay/raycluster.yaml": NotHere(
        reason="no Kubernetes cluster", validated_by=(KUBERAY,)
    ),
    "kubectl exec -it <head pod> -- intact run matrices/laptop-cluster.yaml "
    "--store /store/laptop": NotHere(reason="no Kubernetes cluster", validated_by=(KUBERAY,)),
    "ray job submit --address http://HEAD:8265 --runtime-env docker/runtime_env.yaml -- intact "
    "run MATRIX --no-progress": Covered(
        tests=(SUBMIT, "tests/test_deploy.py::test_runtime_env_is_one_ray_accepts"),
        why="a Ray cluster's Jobs API: `intact submit` sends the same entrypoint to a local "
        "Jobs API; the runtime_env file is validated by Ray's RuntimeEnv",
    ),
    # docs/tutorials/own-episode-table.md
    "python make_episodes.py": Covered(tests=(EPISODE_TABLE,), why="runs it, counts the rows"),
    ".venv/bin/intact results table episodes.csv": Covered(
        tests=(EPISODE_TABLE,), why="runs every console block and compares its output"
    ),
    ".venv/bin/intact results compare episodes.csv --a objective=mine --b objective=baseline": (
        Covered(tests=(EPISODE_TABLE,), why="runs every console block and compares its output")
    ),
    ".venv/bin/intact results compare episodes.csv --a objective=mine --a planner=direct "
    "--b objective=baseline --b planner=cem": Covered(
        tests=(EPISODE_TABLE,), why="runs every console block and compares its output"
    ),
    ".venv/bin/intact results table short.csv": Covered(
        tests=(EPISODE_TABLE,), why="runs every console block and compares its output"
    ),
    # docs/tutorials/search-then-confirm.md, in the order they build on one another
    ".venv/bin/intact search matrices/laptop-search.yaml --no-confirm": Run(
        how=SEARCH_SMOKE,
        argv="{intact} search {search} --no-confirm",
        group="search",
        shows=(r"search: 2 trials scored, 0 pruned, 0 failed", r"study search-smoke: 2 of 2"),
        writes=("{search_store}/search/search-smoke-confirm.yaml",),
    ),
    ".venv/bin/intact run runs/laptop-search/search/laptop-search-confirm.yaml": Run(
        how=SEARCH_SMOKE + "; runs/laptop-search/search/laptop-search-confirm.yaml -> the "
        "confirmation matrix that search wrote into the smoke store",
        argv="{intact} run {search_store}/search/search-smoke-confirm.yaml",
        group="search",
        shows=(
            r"ran \{'train': 2, 'evaluate': 6\}, already done \{'dataset': 1\}, failed 0",
            r"pair_source=test",
            r"candidate_1\s+plan_cem",
            r"default\s+plan_cem",
        ),
    ),
    ".venv/bin/intact search matrices/laptop-search.yaml --status": Run(
        how=SEARCH_SMOKE,
        argv="{intact} search {search} --status",
        group="search",
        shows=(r"study search-smoke: 2 of 2 trials", r"│ complete │"),
    ),
    ".venv/bin/intact search matrices/laptop-search.yaml": Run(
        how=SEARCH_SMOKE + "; after the three above it resumes: no trial and no job reruns, "
        "and it prints the confirmation's paired tests (the whole path from nothing: "
        "tests/test_search.py::test_intact_search_confirms_and_prints_holm_adjusted_paired_tests)",
        argv="{intact} search {search}",
        group="search",
        shows=(
            r"search: 0 trials scored",
            r"confirmation: ran \{\}",
            r"candidate\s+success\s+default\s+diff \[95% CI\]\s+a/b only\s+McNemar p\s+Holm p",
            r"candidate_1\s",
        ),
    ),
}

# Jobs a group needs before its first command, which no page prints as a command.
SETUP: dict[str, str] = {"weights": "{tutorial} run {weights} --no-progress"}

# The console script with the tutorials' registrations: the task of "Adding a task" (its
# Task(...) line) and the job kind of "Adding a job kind" (its module imported).
LAUNCHER = """\
import sys

sys.dont_write_bytecode = True  # no __pycache__ beside the tutorials' files in docs/
sys.path.insert(0, {tutorials!r})
from intact.tasks import REGISTRY, Task

REGISTRY["openroom"] = Task(
    "openroom", "intact/OpenRoom-v0", "openroom", "OpenRoomEnv", "OpenRoomSource"
)
import weight_norms  # noqa: E402, F401  (registers the `weights` kind)
from cli.main import main  # noqa: E402

if __name__ == "__main__":  # data workers are spawned: they import this file
    raise SystemExit(main(sys.argv[1:]))
"""


# -- running -------------------------------------------------------------------------------


def _env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env |= {
        "MUJOCO_GL": "egl",
        "RAY_USAGE_STATS_ENABLED": "0",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "INTACT_CACHE": str(tmp / "cache"),
        "COLUMNS": "200",  # no wrapped table rows
        "NO_COLOR": "1",
        "MAKEFLAGS": "",  # a `make test` around the suite passes none of its flags down
    }
    return env


def _smoke_copy(source: Path, out: Path, name: str, changes: dict[str, dict]) -> Path:
    """`source` renamed, on a store of its own beside `out`, on the serial executor, with
    `changes` merged into its blocks."""
    matrix = yaml.safe_load(source.read_text(encoding="utf-8"))
    matrix["name"] = name
    matrix["store"] = str(out.with_suffix(".store"))
    matrix["executor"] = {"serial": {}}
    for block, values in changes.items():
        matrix[block] = {**matrix.get(block, {}), **values}
    out.write_text(yaml.safe_dump(matrix, sort_keys=False), encoding="utf-8")
    return out


@dataclass
class Result:
    argv: list[str]
    status: int
    out: str


class Smoke:
    """The smoke copies, their stores and each command's result, run once per module."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        launcher = tmp / "intact_tutorial.py"
        launcher.write_text(LAUNCHER.format(tutorials=str(ROOT / "docs" / "tutorials")))
        laptop = _smoke_copy(
            ROOT / "matrices" / "laptop.yaml",
            tmp / "laptop.yaml",
            "laptop-smoke",
            {"train": {"preset": "smoke", "overrides": {"epochs": 1}}, "eval": {"episodes": 2}},
        )
        search = _smoke_copy(  # the tutorial's rehearsal, "2. Rehearse in seconds"
            ROOT / "matrices" / "laptop-search.yaml",
            tmp / "search.yaml",
            "search-smoke",
            {
                "train": {"preset": "smoke"},
                "eval": {"episodes": 6},
                "search": {"trials": 2, "confirm": {"top": 1, "seeds": [100]}},
            },
        )
        weights = _smoke_copy(
            ROOT / "docs" / "tutorials" / "weights-demo.yaml",
            tmp / "weights.yaml",
            "weights-demo",
            {},
        )
        # placeholder -> its value (paths); `shell` holds them as shell words
        self.fill: dict[str, str] = {"tmp": str(tmp)}
        for key, path in (("laptop", laptop), ("search", search), ("weights", weights)):
            self.fill[key], self.fill[f"{key}_store"] = str(path), str(path.with_suffix(".store"))
        self.shell = {k: shlex.quote(v) for k, v in self.fill.items()}
        self.shell["intact"] = shlex.quote(str(BIN / "intact"))
        self.shell["tutorial"] = shlex.join([sys.executable, str(launcher)])
        self.results: dict[str, Result] = {}
        self.ready: set[str] = set()

    def _exec(self, template: str) -> Result:
        argv = shlex.split(template.format(**self.shell))
        done = subprocess.run(
            argv,
            cwd=ROOT,
            env=_env(self.tmp),
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
        return Result(argv, done.returncode, done.stdout + done.stderr)

    def result(self, command: str) -> Result:
        """The command's result; first the group's setup and every earlier command of its
        group that has not run yet (in table order)."""
        entry = COMMANDS[command]
        assert isinstance(entry, Run)
        if entry.group and entry.group not in self.ready:
            if entry.group in SETUP:
                setup = self._exec(SETUP[entry.group])
                assert setup.status == 0, f"setup of {entry.group}: {setup.argv}\n{setup.out}"
            self.ready.add(entry.group)
        for name, other in COMMANDS.items():
            if name == command:
                break
            same_group = isinstance(other, Run) and other.group == entry.group != ""
            if same_group and name not in self.results:
                self.results[name] = self._exec(other.argv)
        if command not in self.results:
            self.results[command] = self._exec(entry.argv)
        return self.results[command]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> Smoke:
    return Smoke(tmp_path_factory.mktemp("docs-commands"))


def _table(out: str) -> list[str]:
    """The success table's lines: from its header to the first blank line."""
    lines = out.splitlines()
    start = next(i for i, ln in enumerate(lines) if re.match(r"\s*objective\s+planner", ln))
    end = next((i for i in range(start, len(lines)) if not lines[i].strip()), len(lines))
    return lines[start:end]


def _defined(reference: str) -> bool:
    """`tests/test_x.py::test_name` names a test function defined in that file."""
    path, _, name = reference.partition("::")
    file = ROOT / path
    return bool(name) and file.is_file() and f"def {name}(" in file.read_text(encoding="utf-8")


def _mismatch(printed: set[str], table: set[str]) -> tuple[list[str], list[str]]:
    """(commands the docs print that the table lacks, entries the docs no longer print)."""
    return sorted(printed - table), sorted(table - printed)


# -- tests ---------------------------------------------------------------------------------


def test_every_docs_command_is_classified():
    printed = docs_commands()
    assert len(printed) >= 30, printed  # the extraction sees the pages' blocks
    new, gone = _mismatch(set(printed), set(COMMANDS))
    said = [
        f"docs command the table does not classify: {c}   ({', '.join(printed[c])})" for c in new
    ]
    said += [f"table entry no docs page prints any more: {c}" for c in gone]
    assert not said, "\n".join(said)


def test_the_extraction_and_the_check_catch_what_they_should():
    page = (
        "```bash\nmake demo    # a comment\n\n# a whole-line comment\n"
        "intact results compare m.yaml --a x=1 \\\n    --b x=2   # paired\n```\n"
        "```sh\nls\n```\n```shell\npwd\n```\n"
        "```console\n$ intact results table r.csv\nprinted output\n$ echo hi\n```\n"
        "```text\nnot a command\n```\n```python\nprint('no')\n```\n```\nbare\n```\n"
        "    ```bash\n    indented --x\n    ```\n"
    )
    assert extract(page) == [
        "make demo",
        "intact results compare m.yaml --a x=1 --b x=2",
        "ls",
        "pwd",
        "intact results table r.csv",
        "echo hi",
        "indented --x",
    ]
    printed = set(docs_commands())
    assert _mismatch(printed | {"intact frobnicate"}, set(COMMANDS)) == (["intact frobnicate"], [])
    some = next(iter(COMMANDS))
    assert _mismatch(printed - {some}, set(COMMANDS)) == ([], [some])


REFERENCES = [
    (command, test)
    for command, entry in COMMANDS.items()
    if not isinstance(entry, Run)
    for test in (entry.tests if isinstance(entry, Covered) else entry.validated_by)
]


@pytest.mark.parametrize(("command", "test"), REFERENCES)
def test_a_covering_test_exists(command: str, test: str):
    entry = COMMANDS[command]
    assert (entry.why if isinstance(entry, Covered) else entry.reason).strip()
    assert _defined(test), f"`{command}` names {test}, which does not exist"


# one worker runs them all: a group's commands build on its earlier ones (a run, then its
# table), which a second worker's `smoke` would run again
@pytest.mark.xdist_group("docs-commands")
@pytest.mark.parametrize("command", [c for c, e in COMMANDS.items() if isinstance(e, Run)])
def test_a_docs_command_runs_at_smoke_size(command: str, smoke: Smoke):
    entry = COMMANDS[command]
    assert isinstance(entry, Run) and entry.how.strip()
    res = smoke.result(command)
    said = f"`{command}` as {shlex.join(res.argv)} exited {res.status}:\n{res.out[-4000:]}"
    assert res.status == entry.status, said
    assert "Traceback" not in res.out, said
    for pattern in entry.shows:
        assert re.search(pattern, res.out), f"no /{pattern}/ in {said}"
    for template in entry.writes:
        assert Path(template.format(**smoke.fill)).is_file(), f"no {template} after {said}"
    if entry.same_table_as:
        first = smoke.result(entry.same_table_as)
        assert _table(res.out) == _table(first.out), f"another table than {entry.same_table_as}"
