"""Every Makefile target's command line runs, at its cheapest setting (the Makefile's knobs,
`--help`, or a smoke size), so a target cannot rot the way `make bench` once did (it passed
an option its benchmark no longer had). Targets that would change the checkout or serve
forever are checked with `make -n`: their command lines are printed, not run."""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MAKEFILE = ROOT / "Makefile"

# target -> the make variables that make it cheap; None: only `make -n` (prints, runs nothing)
CHEAPEST: dict[str, dict[str, str] | None] = {
    "venv": {},
    "lint": {},
    "demo": {"DEMO_CMD": "plan"},
    "test": {"PYTEST_ARGS": "--collect-only -q tests/test_makefile.py", "PYTEST_WORKERS": "0"},
    "bench": {
        "BENCH_PAIRS": "1",
        # planner_latency at its smallest, its CEM scaling grid included (one cell)
        "BENCH_LATENCY_ARGS": "--build-episodes 4 --build-steps 2 --work-dir {tmp} --scaling"
        " --scaling-repeats 1 --scaling-samples 32 --scaling-iterations 1",
    },
    "docs": {"DOCS_ARGS": "--help"},
    "format": None,  # would rewrite files
    "docs-serve": None,  # serves until stopped
    "clean": None,  # would remove the venv
}


def _phony() -> list[str]:
    text = MAKEFILE.read_text()
    m = re.search(r"^\.PHONY:(.*)$", text, re.M)
    assert m, "the Makefile declares no .PHONY targets"
    return m[1].split()


def _make(target: str, variables: dict[str, str], *flags: str) -> subprocess.CompletedProcess:
    args = [
        "make",
        "--no-print-directory",
        *flags,
        target,
        *(f"{k}={v}" for k, v in variables.items()),
    ]
    env = {**os.environ, "MAKEFLAGS": ""}
    return subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)


def test_every_target_is_covered_here():
    assert sorted(_phony()) == sorted(CHEAPEST), "a Makefile target without a cheapest run here"


@pytest.mark.parametrize("target", [t for t, v in CHEAPEST.items() if v is not None])
def test_a_target_runs_at_its_cheapest(target, tmp_path):
    variables = {k: v.format(tmp=tmp_path) for k, v in (CHEAPEST[target] or {}).items()}
    done = _make(target, variables)
    assert done.returncode == 0, f"make {target}:\n{done.stdout}\n{done.stderr}"
    if target == "demo":
        assert "jobs" in done.stdout  # the plan of matrices/laptop.yaml
    if target == "bench":
        assert "official pairs of" in done.stdout and "functions over" in done.stdout
        assert "pure CEM scaling" in done.stdout


@pytest.mark.parametrize("target", [t for t, v in CHEAPEST.items() if v is None])
def test_a_target_that_changes_the_checkout_prints_its_commands(target):
    done = _make(target, {}, "-n")
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip(), f"make -n {target} printed no command"
    if target == "docs-serve":
        assert "127.0.0.1" in done.stdout  # never every interface unless asked
