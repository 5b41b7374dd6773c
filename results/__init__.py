"""Analysis of per-episode records: queries, the reporting contract's tables, paired tests,
correlations, plots and reports (`results.load(...)` is the entry point).

`Results` and `load` are imported on first use: the query layer loads DuckDB and Arrow,
which a command that reads no records (`intact --help`) should not wait for."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from results.errors import ResultsError

if TYPE_CHECKING:
    from results.query import Results, load

__all__ = ["Results", "ResultsError", "load"]


def __getattr__(name: str) -> Any:
    """`results.Results` and `results.load`, from `results.query` when first asked for."""
    if name in ("Results", "load"):
        return getattr(importlib.import_module("results.query"), name)
    raise AttributeError(f"module 'results' has no attribute {name!r}")
