"""The one error type of `results`: bad input (a missing file, an unknown column or axis, a
mix of protocols nobody asked to pool). The CLI turns it into exit code 2, so every message
names the file or column at fault and what would have been accepted."""

from __future__ import annotations


class ResultsError(ValueError):
    """Bad input to a query, table, test or plot; the message says what and where."""
