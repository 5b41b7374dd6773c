"""Strict construction of the frozen config dataclasses from plain dicts (checkpoint
metadata, matrix overrides): an unknown key is an error that names the allowed ones,
never silently dropped."""

from __future__ import annotations

from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def from_dict(cls: type[T], d: dict[str, Any]) -> T:
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"unknown {cls.__name__} keys {sorted(unknown)}; allowed: {sorted(known)}")
    return cls(**d)
