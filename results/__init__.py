"""Analysis: queries, statistics, tables and plots over the per-episode store (next issue)."""
