"""How fast the console script answers: `intact --version`, `intact --help`, a malformed
matrix refused, and `intact plan` of the demo matrix, each the best and the median of
`--runs` runs of the installed `intact` script (a new process each, as a user types it),
beside its budget (issue 31). The heavy libraries each command loaded are listed too, since
an import of torch, Ray or MLflow is what would break a budget.

    python -m benchmarks.startup --runs 10

The malformed matrix is the demo matrix with one unknown top-level key appended; nothing is
written (the plan reads a store that does not exist).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "matrices" / "laptop.yaml"
INTACT = Path(sys.executable).with_name("intact")
HEAVY = ("torch", "ray", "mlflow", "optuna", "matplotlib", "duckdb", "pyarrow", "pydantic",
         "h5py")  # fmt: skip
# command -> budget (s), from issue 31
BUDGETS: dict[str, float] = {"--version": 0.3, "--help": 0.3, "refusal": 1.0, "plan": 1.5}


def _commands(tmp: Path) -> dict[str, tuple[list[str], int]]:
    bad = tmp / "malformed.yaml"
    bad.write_text(DEMO.read_text() + "bogus: 1\n")
    store = str(tmp / "no-store")
    return {
        "--version": (["--version"], 0),
        "--help": (["--help"], 0),
        "refusal": (["plan", str(bad), "--store", store], 2),
        "plan": (["plan", str(DEMO), "--store", store], 0),
    }


def _wall(args: list[str], rc: int) -> float:
    t0 = time.perf_counter()
    done = subprocess.run([str(INTACT), *args], capture_output=True, timeout=120)
    wall = time.perf_counter() - t0
    if done.returncode != rc:
        raise SystemExit(f"intact {' '.join(args)} exited {done.returncode}, not {rc}")
    return wall


def loaded_modules(
    args: list[str], names: tuple[str, ...] = HEAVY, cwd: Path | None = None
) -> tuple[int, list[str]]:
    """(exit code, which of `names` were imported) of `intact ARGS` run in a fresh
    interpreter (`tests/test_cli.py` holds the import budgets with it)."""
    code = (
        "import sys, json\n"
        "from cli.main import main\n"
        f"try:\n    rc = main({args!r})\nexcept SystemExit as e:\n    rc = e.code\n"
        f"print(json.dumps([rc, sorted(m for m in {names!r} if m in sys.modules)]),"
        " file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=cwd)  # fmt: skip
    rc, loaded = json.loads(done.stderr.strip().splitlines()[-1])
    return int(rc), list(loaded)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=10, help="runs per command (best and median)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        commands = _commands(Path(tmp))
        print(
            f"{'command':<10} {'best s':>7} {'median s':>9} {'budget s':>9} {'within':>7}  loaded"
        )
        for name, (argv, rc) in commands.items():
            _wall(argv, rc)  # one run to warm the file cache, not counted
            walls = [_wall(argv, rc) for _ in range(args.runs)]
            best, median = min(walls), statistics.median(walls)
            budget = BUDGETS[name]
            within = "yes" if median <= budget else "no"
            loaded = ", ".join(loaded_modules(argv)[1]) or "-"
            print(f"{name:<10} {best:>7.3f} {median:>9.3f} {budget:>9.1f} {within:>7}  {loaded}")


if __name__ == "__main__":
    main()
