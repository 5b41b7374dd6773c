"""Where the test suite's CPU goes: a pytest plugin that reads the whole machine's busy time
(`/proc/stat`) before and after every test and prints, at the end, the core-seconds and wall
seconds by module and the slowest tests. The machine's busy time counts what a test's own
rusage misses: Ray's daemons and workers, which no test process waits for. Run it on one
process, so that each test's figure is its own:

    .venv/bin/python -m pytest -p no:xdist -p benchmarks.suite_cpu -q
    .venv/bin/python -m pytest -p no:xdist -p benchmarks.suite_cpu -q --suite-cpu-top 40
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest

STAT = Path("/proc/stat")
_rows: list[tuple[str, float, float]] = []  # (test id, wall s, busy core-s)


def busy_core_seconds() -> float:
    """Every CPU's busy time since boot (user, nice, system, irq, softirq, steal)."""
    fields = STAT.read_text().splitlines()[0].split()[1:9]
    user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, fields)
    return (user + nice + system + irq + softirq + steal) / 100.0  # USER_HZ


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--suite-cpu-top", type=int, default=20, help="How many tests to list.")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: Any) -> Any:
    b0, t0 = busy_core_seconds(), time.monotonic()
    yield
    _rows.append((item.nodeid, time.monotonic() - t0, busy_core_seconds() - b0))


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    if not _rows:
        return
    say = terminalreporter.write_line
    modules: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    for nodeid, wall, busy in _rows:
        m = modules[nodeid.split("::")[0]]
        m[0], m[1], m[2] = m[0] + 1, m[1] + wall, m[2] + busy
    total_wall, total_busy = sum(r[1] for r in _rows), sum(r[2] for r in _rows)
    say("")
    say(f"machine busy during {len(_rows)} tests: {total_busy:.1f} core-s in {total_wall:.1f} s")
    say(f"{'core-s':>8} {'wall s':>8} {'tests':>6}  module")
    for name, (n, wall, busy) in sorted(modules.items(), key=lambda kv: -kv[1][2]):
        say(f"{busy:8.1f} {wall:8.1f} {int(n):6d}  {name}")
    say(f"{'core-s':>8} {'wall s':>8}  test id")
    top = sorted(_rows, key=lambda r: -r[2])[: config.getoption("--suite-cpu-top")]
    for nodeid, wall, busy in top:
        say(f"{busy:8.1f} {wall:8.1f}  {nodeid}")
