"""A job's process keeps the memory its steps free (`intact.heap`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Any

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


# Two epochs of the smoke model: the sha256 of each checkpoint written.
_TRAIN = """
import json, sys, tempfile
import numpy as np
from intact.cells import get_objective
from intact.presets import SMOKE
from intact.train import TrainConfig, train
rng = np.random.default_rng(0)
with tempfile.TemporaryDirectory() as out:
    res = train(
        pixels=rng.integers(0, 255, size=(240, 32, 32, 3), dtype=np.uint8),
        actions=rng.uniform(-1, 1, size=(240, 2)).astype(np.float32),
        ep_len=np.full(6, 40, dtype=np.int64), ep_offset=np.arange(6, dtype=np.int64) * 40,
        train_episodes=np.arange(5), model_cfg=SMOKE.model,
        train_cfg=TrainConfig(epochs=2, batch_size=8, lr=1e-3, sigreg_projections=16),
        objective=get_objective("goal_intact"), seed=0, out_dir=out,
    )
print(json.dumps([c.sha256 for c in res.checkpoints]))
"""


def _run(script: str, heap: str) -> Any:
    env = {**os.environ, HEAP_VARIABLE: heap}
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_a_kept_heap_maps_freed_blocks_once_instead_of_at_every_allocation():
    kept, system = _run(_GROWING_BLOCKS, "keep"), _run(_GROWING_BLOCKS, "system")
    assert kept["kept"] and not system["kept"]
    # 300 MiB of fresh pages (76,800 faults) under glibc's thresholds, 24 MiB (6,144) kept
    assert system["faults"] > 60_000
    assert kept["faults"] < 12_000


def test_the_heap_changes_no_byte_of_a_trained_checkpoint():
    """Where the memory comes from is not what is computed: the same checkpoints kept and
    under glibc's own thresholds, each in a fresh process."""
    assert _run(_TRAIN, "keep") == _run(_TRAIN, "system")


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
