"""A job's process keeps the memory its steps free, instead of handing it back to the
kernel to map and zero again at the next step (glibc's malloc).

Why: glibc serves an allocation above its mmap threshold with pages fresh from the kernel
and returns them when the block is freed, and it trims the free top of its heap back to the
kernel past a trim threshold. Both thresholds start at 128 KiB and move with what was freed
last. A training step or a planning call allocates and frees tensors of a few MiB each
time, so most steps paid for thousands of page faults. Fixing the thresholds high keeps that
memory in the process: where the bytes live changes, never what is computed.

`INTACT_HEAP=system` leaves glibc's defaults; elsewhere than glibc this does nothing."""

from __future__ import annotations

import ctypes
from typing import Any

from intact.numerics import env_choice

HEAP_VARIABLE = "INTACT_HEAP"
HEAP_MODES = ("keep", "system")
# glibc's mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
# the largest mmap threshold glibc accepts on a 64-bit system (DEFAULT_MMAP_THRESHOLD_MAX):
# larger blocks still come from the kernel, and the kernel takes them back when freed
MMAP_THRESHOLD = 32 * 2**20
TRIM_THRESHOLD = 2**30  # a free heap top up to 1 GiB stays in the process


def heap_mode(environ: dict[str, str] | None = None) -> str:
    """`INTACT_HEAP` of `environ` (default this process's): keep (the default) or system."""
    return env_choice(HEAP_VARIABLE, HEAP_MODES, environ)


def _mallopt() -> Any:
    """glibc's `mallopt` from this process's own symbols, or None (macOS, musl's stub is
    still called and answers 0)."""
    try:
        return getattr(ctypes.CDLL(None), "mallopt", None)
    except OSError:
        return None


def keep_freed_memory(environ: dict[str, str] | None = None, mallopt: Any = None) -> bool:
    """Sets both thresholds for this process, unless `INTACT_HEAP=system`; returns whether
    the allocator took them. Safe to call at every job's start: the settings are idempotent."""
    if heap_mode(environ) == "system":
        return False
    call = mallopt if mallopt is not None else _mallopt()
    if call is None:
        return False
    ok = call(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    return bool(call(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and ok)
