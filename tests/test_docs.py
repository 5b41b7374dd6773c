"""The documentation site (issue 31): `mkdocs build --strict` passes (a broken link, a page
missing from the navigation or a stale reference fails it), the generated reference pages
hold every CLI command and option, every top-level matrix key and every records column (read
here from the code, independently of the hook that writes the pages), the README stays short
and its links resolve, its matrix is the shipped one, and the tutorials' code and outputs are
what the code does now."""

from __future__ import annotations

import html
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
README = ROOT / "README.md"
BIN = Path(sys.executable).parent


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # no __pycache__ beside the tutorials' files in docs/
    env["NO_MKDOCS_2_WARNING"] = "1"  # Material's banner about its successor, not a warning
    return env


def _build(out: Path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, f"mkdocs build --strict failed:\n{run.stdout}\n{run.stderr}"


def _page(site: Path, uri: str) -> str:
    """A built page's text, tags kept (code spans are `<code>` elements)."""
    return html.unescape((site / uri / "index.html").read_text(encoding="utf-8"))


def _commands():
    """(path, command) of every visible command of the console script."""
    import typer.main

    import cli.main

    def walk(cmd, path):
        yield path, cmd
        for name, sub in sorted(getattr(cmd, "commands", {}).items()):
            if not sub.hidden:
                yield from walk(sub, [*path, name])

    yield from walk(typer.main.get_command(cli.main.app), ["intact"])


def _section(page: str, anchor: str) -> str:
    start = page.index(f'id="{anchor}"')
    end = page.find("<h2", start)
    return page[start : end if end > 0 else len(page)]


def _check_cli_reference(page: str) -> None:
    commands = list(_commands())
    assert len(commands) > 10
    for path, cmd in commands:
        name = " ".join(path)
        assert f"<code>{name}</code>" in page, f"{name} missing from the CLI reference"
        for p in cmd.params:
            if getattr(p, "hidden", False) or p.param_type_name != "option":
                continue
            for opt in [*p.opts, *p.secondary_opts]:
                assert f"<code>{opt}</code>" in page, f"{name} {opt} missing"


def _check_matrix_reference(page: str) -> None:
    from intact.kinds import by_key
    from orchestrator.matrix.schema import matrix_json_schema

    keys = set(matrix_json_schema()["properties"]) | set(by_key()) | {"include", "blocks"}
    top = _section(page, "top-level")
    for key in sorted(keys):
        assert f"<code>{key}</code>" in top, f"top-level key {key!r} missing"


def _check_records_reference(page: str) -> None:
    from orchestrator.store.records import records_schema

    for name in records_schema().names:
        assert f"<code>{name}</code>" in page, f"records column {name!r} missing"


@pytest.fixture(scope="module")
def built_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One strict build per test process, into a temporary folder, never into the tree."""
    site = tmp_path_factory.mktemp("site")
    _build(site)
    return site


def test_the_site_builds_with_strict_and_its_reference_pages_hold_the_code(built_site):
    tmp_path = built_site
    assert not (DOCS / "reference" / "cli.md").exists()  # generated in the build only
    for uri in ("getting-started", "fidelity", "reference/api/results"):
        assert (tmp_path / uri / "index.html").is_file(), uri
    _check_cli_reference(_page(tmp_path, "reference/cli"))
    _check_matrix_reference(_page(tmp_path, "reference/matrix"))
    _check_records_reference(_page(tmp_path, "reference/records"))


def test_the_readme_is_short_and_its_links_into_docs_resolve():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    assert "make test" in text and "make demo" in text
    links = re.findall(r"\]\((docs/[^)\s#]+)(?:#[^)]*)?\)", text)
    assert len(links) > 10
    for link in links:
        assert (ROOT / link).exists(), f"README links to {link}, which does not exist"


def test_the_readme_matrix_is_the_shipped_laptop_matrix(tmp_path):
    from orchestrator.matrix.graph import expand_matrix
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store.records import matrix_hash

    block = re.search(r"```yaml\n(.*?)```", README.read_text(encoding="utf-8"), re.S)
    assert block is not None
    mine = tmp_path / "laptop.yaml"
    mine.write_text(block.group(1), encoding="utf-8")
    a, b = load_matrix(ROOT / "matrices" / "laptop.yaml"), load_matrix(mine)
    ga, gb = expand_matrix(a, "c0"), expand_matrix(b, "c0")
    assert ga.counts() == gb.counts()
    assert [j.id for j in ga.datasets + ga.trains] == [j.id for j in gb.datasets + gb.trains]
    assert [s.config for s in ga.evals] == [s.config for s in gb.evals]
    assert matrix_hash(a) == matrix_hash(b)


def test_the_episode_table_tutorial_prints_what_its_page_shows(tmp_path):
    page = (DOCS / "tutorials" / "own-episode-table.md").read_text(encoding="utf-8")
    subprocess.run(
        [sys.executable, str(DOCS / "tutorials" / "make_episodes.py")], cwd=tmp_path, check=True
    )
    lines = (tmp_path / "episodes.csv").read_text().splitlines()
    assert len(lines) == 241
    short = [",".join(line.split(",")[:10]) for line in lines]
    (tmp_path / "short.csv").write_text("\n".join(short) + "\n")
    blocks = re.findall(r"```console\n\$ (.*?)\n(.*?)```", page, re.S)
    assert len(blocks) >= 4
    env = _env() | {"COLUMNS": "160"}
    for command, shown in blocks:
        argv = command.split()
        argv[0] = str(BIN / "intact")
        run = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True)
        got = (run.stdout + run.stderr).strip()
        assert got == shown.strip(), f"`{command}` now prints:\n{got}"


TUTORIALS = r"""
import sys, warnings
sys.path.insert(0, {tutorials!r})
import numpy as np, torch

# adding a planner
from random_shooting import RandomShootingPlanner
from intact.models.world import WorldModel
from intact.planners import PLANNERS, PlanningContext, episode_generator, make_planner
from intact.presets import get_preset
PLANNERS[RandomShootingPlanner.name] = RandomShootingPlanner
cfg = get_preset("smoke").model
g = torch.Generator().manual_seed(0)
ctx = PlanningContext(
    model=WorldModel(cfg).eval(),
    z_hist=torch.randn(3, 2, cfg.latent_dim, generator=g),
    a_hist=torch.randn(3, 1, cfg.block_dim, generator=g),
    a_prev=torch.randn(3, cfg.block_dim, generator=g),
    z_goal=torch.randn(3, cfg.latent_dim, generator=g),
    generators=[episode_generator(0, i) for i in range(3)],
    action_low=-torch.ones(cfg.action_dim), action_high=torch.ones(cfg.action_dim),
)
plan = make_planner("random_shooting", samples=64).plan(ctx)
t = ctx.trace
assert tuple(plan.shape) == (3, 5, 10), plan.shape
assert (t.planner_calls, t.candidates, t.cost_calls, t.sampled) == (1, 64, 1, 64), t

# adding a job kind
import weight_norms  # registers `weights`
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError
counts = expand_matrix(load_matrix({tutorials!r} + "/weights-demo.yaml"), "c0").counts()
assert counts == {{"dataset": 1, "train": 4, "evaluate": 8, "weights": 8}}, counts
bad = open({tutorials!r} + "/weights-demo.yaml").read().replace(
    "norms: [l2, max_abs]", "norms: [l2, frobenius]\n  colour: red")
open({tmp!r} + "/bad.yaml", "w").write(bad)
try:
    load_matrix({tmp!r} + "/bad.yaml")
    raise AssertionError("the bad block loaded")
except MatrixError as exc:
    text = str(exc)
assert "weights.norms[1]: unknown norm 'frobenius' (allowed: l2, max_abs)" in text, text
assert "weights.colour: unknown key (allowed: epochs, resources, norms)" in text, text

# adding a task
import gymnasium
from gymnasium.utils.env_checker import check_env
from intact.data.hdf5 import EpisodeDataset
from intact.jobs import dataset_job
from intact.tasks import REGISTRY, TASKS, Task, register_all
REGISTRY["openroom"] = Task(
    "openroom", "intact/OpenRoom-v0", "openroom", "OpenRoomEnv", "OpenRoomSource")
register_all()
with warnings.catch_warnings():
    warnings.simplefilter("error")
    check_env(gymnasium.make("intact/OpenRoom-v0", resolution=32).unwrapped)
out = dataset_job({tmp!r} + "/openroom", task="openroom", preset="smoke", seed=0)
assert out.expert_success == 1.0, out.expert_success
ds = EpisodeDataset(out.dataset_path)
assert ds.num_episodes == 24, ds.num_episodes
state, pixels = ds["state"], ds["pixels"]
obs, _ = TASKS["openroom"](resolution=32).reset(
    options={{"state": state[3], "goal_state": state[10]}})
assert np.array_equal(obs["pixels"], pixels[3])
print("tutorials ok")
"""


def test_the_tutorials_planner_kind_and_task_run_as_their_pages_say(tmp_path):
    """In a fresh interpreter: each registers into a registry of its own process only."""
    script = TUTORIALS.format(tutorials=str(DOCS / "tutorials"), tmp=str(tmp_path))
    run = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script)],
        cwd=ROOT,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0 and "tutorials ok" in run.stdout, run.stdout + run.stderr


CHROMIUM = Path("/usr/bin/chromium")


@pytest.mark.skipif(not CHROMIUM.exists(), reason="no /usr/bin/chromium (apt-get install chromium)")
def test_the_screenshots_render_from_the_built_site(tmp_path, built_site):
    """docs/screenshots/capture.py as a user runs it (on the strict build above), into a
    folder of the test's own: three PNG pages of a real render (a blank or failed page is a
    few kilobytes)."""
    script = DOCS / "screenshots" / "capture.py"
    run = subprocess.run(
        [sys.executable, str(script), "--site", str(built_site), "--out", str(tmp_path)],
        cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    for name in ("home.png", "matrix-reference.png", "tutorial-search-then-confirm.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000, (name, len(data))
        assert (DOCS / "screenshots" / name).is_file(), f"docs/screenshots/{name} not committed"
