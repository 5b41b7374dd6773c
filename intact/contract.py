"""The store contract: the names of the files the jobs write and the columns of the rows
they emit, in one module that every writer and reader imports (the science writes them, the
orchestrator lays them out and judges what is done, the analysis reads them).

It imports nothing, so the analysis room may import it without importing the science."""

from __future__ import annotations

# -- the store's layout under its root ----------------------------------------------------
DATASETS_DIR = "datasets"  # datasets/<dataset-id>/: HDF5 + manifest + sums
CHECKPOINTS_DIR = "checkpoints"  # checkpoints/<train-id>/: epoch checkpoints + metrics
RECORDS_DIR = "records"  # records/<eval-id>.parquet: one file per evaluation job
ROWS_DIR = "rows"  # rows/<kind>/<job-id>.parquet: one file per job of a registered kind
LEDGER_DIR = "ledger"  # ledger/<job-id>.json: failures and attempt counts
REPORT_DIR = "report"  # report/: what `intact results report` writes by default
STORE_DIRS: tuple[str, ...] = (RECORDS_DIR, LEDGER_DIR, DATASETS_DIR, CHECKPOINTS_DIR)

# -- a dataset folder ----------------------------------------------------------------------
MANIFEST_FILE = "manifest.json"
SUMS_FILE = "SHA256SUMS"

# -- a training folder ---------------------------------------------------------------------
METRICS_FILE = "metrics.jsonl"
SHA256_SUFFIX = ".sha256"  # beside every checkpoint: its hex digest


def checkpoint_name(epoch: int) -> str:
    """The evaluable model after `epoch` (weights only, loadable with weights_only=True)."""
    return f"epoch_{int(epoch)}.pt"


def state_name(epoch: int) -> str:
    """What a resumed run needs beside `checkpoint_name(epoch)` (optimiser, RNG, loader)."""
    return f"epoch_{int(epoch)}.state.pt"


# -- an episode record (one Parquet row per evaluated episode) ----------------------------
# Every record has at least these columns (more may follow).
RECORD_FIELDS: tuple[str, ...] = (
    "task",
    "objective",
    "train_seed",
    "epoch",
    "planner",
    "protocol",
    "eval_seed",
    "episode",
    "start_id",
    "goal_id",
    "success",
    "steps",
    "final_distance",
    "planning_ms",
    "candidates",
    "cost_calls",
    "checkpoint_sha256",
    "dataset_sha256",
    "manifest_sha256",
    "code_version",
)

# -- the training cells' sharing diagnostics (metrics rows `diag/[<task>/]<name>`) ----------
DIAG_PREFIX = "diag/"
DIAG_COLUMNS: tuple[str, ...] = (
    "shared_fraction",
    "grad_cosine",
    "shuffle_goal_mae",
    "consistency_mse",
    "local_nll",
    "goal_nll",
)
