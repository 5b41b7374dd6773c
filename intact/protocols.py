"""The named, versioned evaluators (`intact.evaluation` runs them), apart from the
evaluation code so that a matrix's protocols are checked without importing torch."""

from __future__ import annotations

# Bumped whenever a protocol's predicate or pair rule changes, so old records never pool
# silently with new ones.
# The named, versioned evaluators. A protocol fixes the pairs (see intact.data.manifest:
# official = row-uniform with initially solved pairs kept; the CLEAR ones episode-uniform,
# clean pairs only), the task's per-step predicate and how many consecutive successful steps
# count (the task's HOLDS). Bump a version whenever any of that changes.
EVALUATOR_VERSIONS: dict[str, str] = {
    "official": "official/1",
    "moderate": "clear-moderate/1",
    "strict": "clear-strict/1",
}
