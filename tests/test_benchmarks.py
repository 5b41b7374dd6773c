"""Every benchmark at its smallest size, so none can rot: each runs as a user runs it (its own
process, `python -m benchmarks.NAME`), must exit 0 and must print its table's header and at
least one row. (code_shape, numerics_cost, preset_probe, results_scale and sequential_rule
run at their smallest in their own test files, and planner_latency through `make bench` in
tests/test_makefile.py.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# The smallest matrix a store benchmark can run: one TwoRoom cell of the smoke preset, on the
# serial executor (the benchmark compares stores, not executors).
TINY_MATRIX = """\
name: bench-tiny
tasks: [tworoom]
store: {store}
executor: {{serial: {{}}}}
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
eval:
  epochs: last
  eval_seed: [0]
  episodes: 2
  planners:
    direct: {{}}
"""


def _run(module: str, *args: str, cwd: Path = ROOT, timeout: float = 600) -> str:
    env = {
        **os.environ,
        "MUJOCO_GL": "egl",
        "RAY_USAGE_STATS_ENABLED": "0",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    done = subprocess.run(
        [sys.executable, "-m", f"benchmarks.{module}", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert done.returncode == 0, f"benchmarks.{module} failed:\n{done.stdout}\n{done.stderr}"
    return done.stdout


def _row_after(out: str, header: str) -> list[str]:
    """The lines after the header line that holds `header` (the table's rows)."""
    lines = out.splitlines()
    at = next((i for i, ln in enumerate(lines) if header in ln), None)
    assert at is not None, f"no header {header!r} in:\n{out}"
    rows = [ln for ln in lines[at + 1 :] if ln.strip()]
    assert rows, f"a header {header!r} and no row in:\n{out}"
    return rows


def test_train_step():
    out = _run(
        "train_step",
        *("--preset", "smoke", "--batches", "2", "--steps", "1", "--threads", "1", "--profile"),
        *("--against-plain", "1"),
    )
    (row,) = _row_after(out, "s/step")[:1]
    assert row.split()[0] == "2"
    assert "fp32 matmul peak" in out and "of peak" in out
    share = row.split()[-1]  # the step's GFLOP/s as a share of the peak at the same threads
    assert share.endswith("%") and float(share[:-1]) > 0, row
    classes = _row_after(out, "operator class")
    assert any(r.endswith("matmul (mm, addmm, bmm)") for r in classes), classes
    assert abs(sum(float(r.split()[0][:-1]) for r in classes) - 100.0) < 0.5, classes
    (turn,) = _row_after(out, "plain/quick")[:1]  # one round: quick and plain s/step, ratio
    assert turn.split()[0] == "1" and all(float(v) > 0 for v in turn.split()[1:]), turn


def test_train_step_in_another_precision():
    out = _run(
        "train_step",
        *("--preset", "smoke", "--batches", "2", "--steps", "1", "--threads", "1"),
        *("--precision", "bf16"),
    )
    assert "precision bf16" in out
    (row,) = _row_after(out, "s/step")[:1]
    assert row.split()[0] == "2" and row.split()[-1].endswith("%")


def test_distributed_train(tmp_path):
    args = ["--preset", "laptop-multitask", "--batch", "1", "--steps", "1", "--workers", "1,2"]
    out = _run("distributed_train", *args, "--cores", "2")
    rows = _row_after(out, "threads/worker")
    assert [r.split()[0] for r in rows[:2]] == ["1", "2"]
    assert "GFLOP per step" in out


def test_env_throughput():
    out = _run(
        "env_throughput", "--tasks", "tworoom,reacher", "--seconds", "0.2", "--resolutions", "16"
    )
    rows = _row_after(out, "steps/s")
    assert [r.split()[0] for r in rows] == ["tworoom", "reacher"]


def test_plan_scale():
    out = _run("plan_scale", "--sizes", "10", "--resume-max", "10")
    assert _row_after(out, "plan s")


def test_store_scale(tmp_path):
    out = _run("store_scale", "--evals", "2", "--rows-per-eval", "10", "--out", str(tmp_path / "s"))
    rows = _row_after(out, "per-job files")
    assert rows[0].startswith("results table (s)")
    assert "the table is the same text" in out


def test_protocol_floors(tmp_path):
    args = ["--generate", str(tmp_path / "data"), "--tasks", "tworoom"]
    out = _run("protocol_floors", *args, "--episodes", "2", "--seeds", "0")
    assert _row_after(out, "solved at start")[0].startswith("tworoom")


def test_orchestration_overhead():
    out = _run("orchestration_overhead", "--jobs", "3", "--episodes", "1", "--cpus", "2")
    assert "plain Ray" in out


def test_object_store_overhead(tmp_path):
    matrix = tmp_path / "tiny.yaml"
    matrix.write_text(TINY_MATRIX.format(store=tmp_path / "unused"))
    out = _run("object_store_overhead", "--matrix", str(matrix), "--out", str(tmp_path / "o"))
    rows = _row_after(out, "bucket s")
    assert rows[0].startswith("run")
    assert "same table: True" in out


def test_startup():
    out = _run("startup", "--runs", "1")
    rows = _row_after(out, "budget s")
    assert [r.split()[0] for r in rows] == ["--version", "--help", "refusal", "plan"]
    assert not any("torch" in r or "ray" in r for r in rows), rows  # the budgets' reason


def test_suite_cpu(tmp_path):
    """The suite's CPU map on two tiny tests of its own: one that computes, one that sleeps."""
    (tmp_path / "test_tiny.py").write_text(
        "import time\n\n"
        "def test_computes():\n    sum(i * i for i in range(12_000_000))\n\n"
        "def test_sleeps():\n    time.sleep(0.3)\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
         "-p", "benchmarks.suite_cpu", "--rootdir", str(tmp_path), str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "machine busy during 2 tests" in done.stdout, done.stdout
    (module,) = [r for r in _row_after(done.stdout, "module") if "test_tiny.py" in r][:1]
    busy, wall, tests = module.split()[:3]
    assert tests == "2" and float(wall) >= 0.3, module
    rows = _row_after(done.stdout, "test id")
    assert rows[0].endswith("test_tiny.py::test_computes"), rows  # the busier one first
