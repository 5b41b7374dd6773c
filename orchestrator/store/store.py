"""The store: where a matrix's artifacts and records live, and the only judge of what is
done. `Store` is composed of one class per concern, each in its own module:

    layout.py     the root, its checks, the paths of its folders (and the layout itself)
    verify.py     hashes against sidecars, the `.verified` index, damaged artefacts
    artifacts.py  datasets, checkpoints, and the atomic writes of records and rows
    parts.py      the manifest of compacted parts and which parts check out
    index.py      the done sets (evaluations, rows of a kind) and the reads of them
    ledger.py     the failure ledger
    lock.py       the driver's lock

Each class builds only on those of the modules listed before its own, so each concern
can be read alone; `Store` adds nothing of its own."""

from __future__ import annotations

from orchestrator.store.index import Index
from orchestrator.store.ledger import Ledger
from orchestrator.store.lock import Lock


class Store(Index, Ledger, Lock):
    """A store opened at a directory or an object-storage URI. `create=False` opens it for
    reading (plan, status, results): nothing is written, and a store that does not exist
    yet reads as empty."""
