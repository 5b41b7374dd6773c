"""How the results room treats each record column, read from the axis table.

`intact.axes` declares every matrix axis and the record column it lands in once; this module
only names the groups the room's questions work with, so the table, the paired test, the
correlation, the report and the commands agree on them without importing each other. It
imports nothing of the room, so every module of the room may import it."""

from __future__ import annotations

from typing import Any

from intact.axes import axis, columns

# Columns that name an evaluation condition: each one is kept apart or refused, never pooled.
DESIGN: tuple[str, ...] = columns("design", "measure", "run")
# Conditions of the measurement (the architecture measured, protocol, evaluator, pair
# source, history): never pooled unless the user asks (`pool_protocols=True`, `--pool`).
PROTOCOL: tuple[str, ...] = columns("measure")
# How a refusal tells the user to pool them anyway, in the API's words and the CLI's.
POOL_HINT = "pool_protocols=True, --pool"
# What identifies one training run (its checkpoints differ only by epoch).
RUN: tuple[str, ...] = columns("run")
# The replicates: training seeds give the spread, evaluation seeds are averaged within one.
SEED, EVAL = columns("seed")


def default_of(name: str) -> str:
    """The value an axis takes when a matrix does not name it (records without the column
    were evaluated at it)."""
    values = axis(name).default
    assert values is not None, f"axis {name!r} has no default"
    return str(values[0])


# The protocol and pair source of the paper's evaluation: its tables need no title.
OFFICIAL: str = default_of("protocol")
PAIR_SOURCE_DEFAULT: str = default_of("pair_source")


def never_pooled(col: str, values: list[Any]) -> str:
    """Why mixed measurement conditions are refused, in the same words for every question."""
    return (
        f"the records mix {col} values {values}; scores measured under different conditions "
        f"({', '.join(PROTOCOL)}) are never pooled"
    )
