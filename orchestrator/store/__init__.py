"""The store room: where a matrix's artefacts live and how they are known to be done.

It owns the layout of a store (a directory or an object-storage URI), the commit protocol
that makes an artefact visible only once it is whole, the index of what is done, the failure
ledger, the driver's lock, the records' Arrow schema and compaction. `Store` is composed of
one class per concern (`orchestrator.store.store` lists them). `objstore` is the one place
that decides whether a store is a local directory or a bucket. It may import the science
room's store contract (`intact.contract`, `intact.data.manifest`'s file helpers; for the
records' schema, the registered kinds and axes it derives columns from) and nothing of the
orchestrator but its own modules: the matrix language and the executors sit above it."""

from orchestrator.store.layout import DAMAGED_DIR, StoreError
from orchestrator.store.ledger import Failure
from orchestrator.store.lock import holding_lock
from orchestrator.store.parts import Part
from orchestrator.store.store import Store
from orchestrator.store.verify import VERIFIED_FILE

__all__ = [
    "DAMAGED_DIR",
    "VERIFIED_FILE",
    "Failure",
    "Part",
    "Store",
    "StoreError",
    "holding_lock",
]
