"""Benchmarks: each prints measured figures side by side and runs at its smallest size in the
tests. They compute as `intact` jobs do: with the portable kernels (`intact.numerics`; the
pins are set here, before a benchmark module imports torch) and with the heap kept between
steps (`intact.heap`)."""

from intact import numerics
from intact.heap import keep_freed_memory

numerics.pin_portable()
keep_freed_memory()
