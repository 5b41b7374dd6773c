"""Analysis of per-episode records: queries, the reporting contract's tables, paired tests,
correlations, plots and reports (`results.load(...)` is the entry point)."""

from results.errors import ResultsError
from results.query import Results, load

__all__ = ["Results", "ResultsError", "load"]
