"""What the driver sees of a running matrix: per-stage progress bars with an ETA, and the
training cells' metrics read from the store.

A training worker appends its metrics to `checkpoints/<train-id>/metrics.jsonl`; the driver
tails that file for the progress bar and forwards the rows to MLflow. Reading a file the
worker writes (rather than calling into the worker) keeps workers ignorant of tracking and
works the same for a local run and a cluster whose store is shared.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class MetricsTail:
    """New complete JSON lines of one metrics file since the last call.

    A resumed training run rewrites its file (it drops the rows of the killed attempt) by
    an atomic rename, so a new inode (or a shorter file) means start over; the tracker's
    step de-duplication absorbs the repeated rows."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.offset = 0
        self.inode: int | None = None
        self.last: dict[str, Any] | None = None

    def poll(self) -> list[dict[str, Any]]:
        try:
            st = self.path.stat()
        except FileNotFoundError:
            return []
        size = st.st_size
        if size < self.offset or st.st_ino != self.inode:
            self.offset, self.inode = 0, st.st_ino
        if size == self.offset:
            return []
        with self.path.open("rb") as f:
            f.seek(self.offset)
            chunk = f.read(size - self.offset)
        end = chunk.rfind(b"\n")
        if end < 0:  # a line still being written
            return []
        self.offset += end + 1
        rows = []
        for line in chunk[: end + 1].splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a torn line from a killed writer; the next attempt rewrites it
        if rows:
            self.last = rows[-1]
        return rows

    @property
    def fraction(self) -> float:
        return step_fraction(self.last)


def step_fraction(last: dict[str, Any] | None) -> float:
    """A cell's progress from its latest metrics row: step over total steps, at most 1."""
    if not last or not last.get("total_steps"):
        return 0.0
    return min(1.0, float(last["step"]) / float(last["total_steps"]))


class RunProgress:
    """One bar per stage. Training advances by optimiser steps (fractions of a cell, so the
    ETA follows real work), datasets and evaluations by jobs.

    Where the console is not a terminal (a pipe, a CI log, `nohup`), bars would print
    nothing until the end: there it prints one line per finished job and, while cells
    train, a line every `interval_s`."""

    def __init__(
        self, console: Console | None = None, enabled: bool = True, interval_s: float = 30.0
    ) -> None:
        self.enabled = enabled
        console = console or Console()
        self.plain = enabled and not console.is_terminal
        self.interval_s = interval_s
        self._console = console
        self._progress = Progress(
            TextColumn("{task.description:<10}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[note]}"),
            TimeElapsedColumn(),
            TextColumn("eta"),
            TimeRemainingColumn(),
            console=console,
            transient=False,
            disable=not enabled or self.plain,
        )
        self._tasks: dict[str, TaskID] = {}
        self._cells: dict[str, float] = {}
        self._t0 = time.monotonic()
        self._last_line = 0.0

    @contextmanager
    def running(self) -> Iterator[RunProgress]:
        self._t0 = time.monotonic()
        with self._progress:
            yield self

    def _line(self, name: str) -> None:
        """One plain progress line for a stage: done/total, elapsed."""
        task = self._progress.tasks[self._tasks[name]]
        done = f"{task.completed:.2f}".rstrip("0").rstrip(".")
        total = f"{task.total:g}" if task.total is not None else "?"
        note = f" {task.fields.get('note')}" if task.fields.get("note") else ""
        elapsed = time.monotonic() - self._t0
        self._console.print(
            f"[{elapsed:7.1f} s] {name}: {done}/{total}{note}", highlight=False, soft_wrap=True
        )
        self._last_line = time.monotonic()

    def stage(self, name: str, total: int, done: int = 0) -> None:
        """A stage's bar; staged again (a run that restarted its Ray node), the same bar
        starts over from what the store holds."""
        if name in self._tasks:
            self._progress.reset(self._tasks[name], total=total, completed=done)
        else:
            self._tasks[name] = self._progress.add_task(name, total=total, completed=done, note="")
        if self.plain:
            self._line(name)

    def advance(self, name: str, n: float = 1.0, note: str | None = None) -> None:
        if name in self._tasks:
            self._progress.update(self._tasks[name], advance=n)
            if note is not None:
                self._progress.update(self._tasks[name], note=note)
            if self.plain:
                self._line(name)

    def add_total(self, name: str, n: int) -> None:
        if name in self._tasks:
            task = self._progress.tasks[self._tasks[name]]
            self._progress.update(self._tasks[name], total=(task.total or 0) + n)

    def cell(self, train_id: str, fraction: float) -> None:
        """A training cell's progress as a fraction of its steps (monotone per run)."""
        if fraction > self._cells.get(train_id, 0.0) and "train" in self._tasks:
            self._cells[train_id] = fraction
            # set, not add: a sum of increments drifts below the whole number of cells
            self._progress.update(self._tasks["train"], completed=sum(self._cells.values()))
            finished = fraction >= 1.0  # a cell done is an event: always a line
            if self.plain and (finished or time.monotonic() - self._last_line >= self.interval_s):
                self._line("train")

    def log(self, message: str) -> None:
        self._progress.console.print(message, highlight=False, soft_wrap=True)
