"""Execution: matrix language, job graph, identity, Ray scheduling, store, tracking (next issue)."""
