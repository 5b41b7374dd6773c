"""Every shipped matrix expands to the job set it expanded to when the snapshot was taken:
the same counts per kind, the same axes and the same canonical configs and inputs (so the
same ids for the same code). A refactor of resolution or expansion must keep this; an
intended change of a matrix or of what a job hashes regenerates the snapshot with

    python tests/test_jobsets.py

and says so in its commit."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
SNAPSHOT = ROOT / "tests" / "data" / "matrix_jobsets.json"
MATRICES = sorted((ROOT / "matrices").glob("*.yaml"))


def _digest(items: list[Any]) -> str:
    text = "\n".join(sorted(json.dumps(i, sort_keys=True) for i in items))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def jobset(path: Path) -> dict[str, Any]:
    """Counts, a digest of every job's axes, and digests of the ids, configs and inputs of
    each kind, under a fixed code string."""
    from orchestrator.matrix.graph import expand_matrix
    from orchestrator.matrix.load import load_matrix

    g = expand_matrix(load_matrix(path), "c0")  # every block's jobs
    return {
        "counts": g.counts(),
        # the axes alone: what a change of what ids hash must keep (issue 13's refactor did)
        "axes": _digest(
            [["dataset", j.axes] for j in g.datasets]
            + [["train", j.axes] for j in g.trains]
            + [["evaluate", s.epoch, s.axes] for s in g.evals]
        ),
        "dataset": _digest([[j.id, j.config, j.axes] for j in g.datasets]),
        "train": _digest([[j.id, j.config, j.inputs, j.axes] for j in g.trains]),
        "evaluate": _digest([[s.train_id, s.epoch, s.config, s.axes] for s in g.evals]),
    }


@pytest.mark.parametrize("path", MATRICES, ids=[p.stem for p in MATRICES])
def test_a_shipped_matrix_expands_to_its_snapshot(path):
    expected = json.loads(SNAPSHOT.read_text())
    assert path.name in expected, f"no snapshot for {path.name}: run python {__file__}"
    assert jobset(path) == expected[path.name]


def test_the_snapshot_names_only_shipped_matrices():
    assert sorted(json.loads(SNAPSHOT.read_text())) == [p.name for p in MATRICES]


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    SNAPSHOT.parent.mkdir(exist_ok=True)
    snap = {p.name: jobset(p) for p in MATRICES}
    SNAPSHOT.write_text(json.dumps(snap, indent=1, sort_keys=True) + "\n")
    print(f"wrote {SNAPSHOT} ({len(snap)} matrices)")
