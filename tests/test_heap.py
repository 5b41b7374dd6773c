"""A job's process keeps the memory its steps free (`intact.heap`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from intact.heap import (
    HEAP_VARIABLE,
    M_MMAP_THRESHOLD,
    M_TRIM_THRESHOLD,
    MMAP_THRESHOLD,
    TRIM_THRESHOLD,
    heap_mode,
    keep_freed_memory,
)

# Blocks of 1, 2, ..., 24 MiB, each written and freed before the next: under glibc's own
# thresholds every block is above the last freed one, so each comes from the kernel afresh
# (bytearray: Python's own allocation goes to malloc; numpy asks for huge pages).
_GROWING_BLOCKS = """
import json, resource
from intact.heap import keep_freed_memory
kept = keep_freed_memory()
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for mib in range(1, 25):
    block = bytearray(mib * 2**20)  # glibc's malloc, every page written
    del block
print(json.dumps({"kept": kept, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0}))
"""


def _faults(heap: str) -> dict:
    env = {**os.environ, HEAP_VARIABLE: heap}
    out = subprocess.run(
        [sys.executable, "-c", _GROWING_BLOCKS], env=env, check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_kept_heap_maps_freed_blocks_once_instead_of_at_every_allocation():
    kept, system = _faults("keep"), _faults("system")
    assert kept["kept"] and not system["kept"]
    # 300 MiB of fresh pages (76,800 faults) under glibc's thresholds, 24 MiB (6,144) kept
    assert system["faults"] > 60_000
    assert kept["faults"] < 12_000


def test_the_thresholds_go_to_mallopt_and_system_leaves_them():
    calls: list[tuple[int, int]] = []

    def mallopt(param: int, value: int) -> int:
        calls.append((param, value))
        return 1

    assert keep_freed_memory({}, mallopt)
    assert calls == [(M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, TRIM_THRESHOLD)]
    calls.clear()
    assert not keep_freed_memory({HEAP_VARIABLE: "system"}, mallopt)
    assert calls == []
    assert not keep_freed_memory({}, lambda p, v: 0)  # an allocator that refuses


def test_a_bad_heap_mode_is_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match="INTACT_HEAP='big': allowed keep, system"):
        heap_mode({HEAP_VARIABLE: "big"})
