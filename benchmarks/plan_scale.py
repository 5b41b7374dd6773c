"""How `intact plan` and a resume scale with the number of jobs (issue 16, item 2).

For each size N (evaluation jobs) it writes a smoke-preset matrix whose training seeds are a
`range` (12 evaluations per seed: 2 objectives x 2 planners x 3 evaluation seeds), then times:

- plan, empty store: load + validate + resolve + expand + the state against an empty store
  + the cost estimate (what `intact plan` does before printing);
- resume, all done: the same against a store in which every checkpoint and every
  evaluation's records file (with its SHA-256 sidecar) exists, i.e. what a re-run checks
  before finding nothing to do (`--resume-max` caps the sizes this is measured at: it
  writes 2 + 1/6 files per evaluation). Cold: the plan plus a first check that hashes
  every records file (and writes the verified index); warm: the plan with that index.

Each figure is one run after one warm-up of the smaller sizes; memory is the peak RSS of
the process. Fake checkpoints are a few bytes (their hashes are what is checked, not their
contents); records files hold one row.

    .venv/bin/python -m benchmarks.plan_scale --sizes 1000,10000,100000 --resume-max 10000
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import tempfile
import time
from pathlib import Path

from intact.provenance import code_identity
from orchestrator.commands import Opened, _state, estimates
from orchestrator.matrix.graph import expand_matrix
from orchestrator.matrix.load import load_matrix
from orchestrator.store import Store

MATRIX = """\
name: scale
store: {store}
train:
  preset: smoke
  axes: {{seed: {{range: [0, {seeds}]}}, objective: [lewm, goal_intact]}}
eval:
  eval_seed: [0, 1, 42]
  episodes: 2
  planners: {{direct: {{}}, random: {{}}}}
"""


def plan_seconds(path: Path, store: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    loaded = load_matrix(path)
    o = Opened(loaded, Store(store, create=False), code_identity())
    state = _state(o)
    estimates(o, state)  # the plan's cost column
    took = time.perf_counter() - t0
    return took, sum(k.total for k in state.kinds.values())


def fill_store(path: Path, store: Path) -> None:
    """Every checkpoint and every evaluation's records, as a finished run leaves them."""
    loaded = load_matrix(path)
    st = Store(store)
    code = code_identity()
    graph = expand_matrix(loaded, code)
    for tr in graph.trains:
        d = st.local_dir("checkpoints", tr.id)
        blob = tr.id.encode()
        (d / "epoch_2.pt").write_bytes(blob)
        (d / "epoch_2.pt.sha256").write_text(hashlib.sha256(blob).hexdigest() + "\n")
    row = [{"task": "tworoom", "episode": 0, "success": True}]
    for slot in graph.evals:
        ck = st.checkpoint(slot.train_id, slot.epoch)
        assert ck is not None
        st.write_records(slot.job(ck[1], code).id, row, {})
    old = time.time() - 3600  # as an earlier run left them: not "racy" for the hash index
    for p in store.rglob("*"):
        if p.is_file():
            os.utime(p, (old, old))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--resume-max", type=int, default=10_000)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    print(
        f"{'evaluations':>11} {'jobs':>8} {'plan s':>8} {'resume, cold s':>15} "
        f"{'resume, warm s':>15} {'peak RSS MB':>12}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            seeds = max(1, n // 12)
            root = Path(tmp) / f"n{n}"
            root.mkdir()
            path = root / "m.yaml"
            path.write_text(MATRIX.format(store=root / "store", seeds=seeds))
            plan_seconds(path, root / "none")  # warm-up (imports, registries)
            took, jobs = plan_seconds(path, root / "none")
            cold = warm = "-"
            if n <= args.resume_max:
                fill_store(path, root / "store")
                # cold: every hash checked (a run, which may write the index); warm: the
                # index a first run wrote lets the next one skip unchanged files
                t0 = time.perf_counter()
                Store(root / "store").done_evals()
                cold = f"{time.perf_counter() - t0 + took:.2f}"
                warm = f"{plan_seconds(path, root / 'store')[0]:.2f}"
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(
                f"{seeds * 12:>11,} {jobs:>8,} {took:>8.2f} {cold:>15} {warm:>15} {rss:>12.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
