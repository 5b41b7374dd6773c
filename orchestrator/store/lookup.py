"""One pass's cached view of a store's checkpoints: `store.checkpoint`, each (training job,
epoch) looked up once."""

from __future__ import annotations

from pathlib import Path

from orchestrator.store.objstore import Published
from orchestrator.store.store import Store

Checkpoint = tuple[Path | Published, str]  # a remote store's checkpoints are references


class CheckpointLookup:
    """`store.checkpoint`, each (training job, epoch) looked up once: a cell's evaluations
    share their checkpoint, so a pass over a graph's slots stats and verifies each file
    once instead of once per slot. For one pass over a store that does not change under it
    (plan, status, explain, a table), not for a running executor's polling."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._seen: dict[tuple[str, int], Checkpoint | None] = {}

    def __call__(self, train_id: str, epoch: int) -> Checkpoint | None:
        key = (train_id, epoch)
        if key not in self._seen:
            self._seen[key] = self.store.checkpoint(train_id, epoch)
        return self._seen[key]
