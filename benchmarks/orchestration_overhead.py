"""What the orchestrator costs on top of the jobs it runs (issue 16, item 4).

Many short evaluation jobs (smoke preset, TwoRoom, one trained cell, `--jobs` / 3 named
planner settings x the 3 evaluation seeds, `--episodes` episodes each; Direct, or pure CEM
with `--cem-iterations` for longer jobs) are run three ways on the same machine:

- serial: each job's own function (`intact.jobs.evaluate_job`) called in this process, one
  after the other, each timed: the sum is the jobs' compute, with nothing around it;
- plain Ray: the same calls as bare Ray tasks (one CPU each), nothing written;
- intact: `run_matrix_ray` on the matrix: the store decides what is to run, each job's
  records are hashed and committed, every result is logged to MLflow (sqlite) and counted.

The overhead of a way is its wall time on the cores it holds against the ideal
`compute / cores` (`wall * cores / compute - 1`), and its rate is jobs per second of wall
time. The driver's own share is its process CPU time over the run (its threads included)
against the jobs' compute: what the orchestrator itself takes from the cores. Ray is
started before the clocks start (a fixed cost a matrix pays once, said apart), the MLflow
store already exists, and the workers are warmed by one round of tasks, as a long run's
are after its first jobs.

    .venv/bin/python -m benchmarks.orchestration_overhead --jobs 300
    .venv/bin/python -m benchmarks.orchestration_overhead --jobs 150 --cem-iterations 10
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

MATRIX = """\
name: overhead
store: {store}
executor: {{ray: {{num_cpus: {cpus}}}}}
tracking: {{enabled: {tracking}}}
tasks: [tworoom]
train:
  preset: smoke
  axes: {{seed: [0], objective: [goal_intact]}}
  resources: {{cpus: 1}}
eval:
  epochs: last
  eval_seed: [0, 1, 42]
  episodes: {episodes}
  planners: {{{planners}}}
  resources: {{cpus: 1}}
"""


def _matrix(dir_: Path, store: Path, first: int, last: int, args: argparse.Namespace) -> Path:
    """Settings `d<first>` .. `d<last - 1>`: one Direct planner under as many names (a
    setting's name is part of its jobs' ids), 3 jobs each."""
    path = dir_ / f"m-{first}-{last}.yaml"
    planner = (
        f"{{planner: pure_cem, samples: 64, iterations: {args.cem_iterations}, elites: 8}}"
        if args.cem_iterations
        else "{planner: direct}"
    )
    planners = ", ".join(f"d{i}: {planner}" for i in range(first, last))
    path.write_text(
        MATRIX.format(
            store=store,
            cpus=args.cpus,
            tracking=str(args.tracking).lower(),
            planners=planners,
            episodes=args.episodes,
        )
    )
    return path


def _eval_calls(path: Path, store_root: Path, code: str) -> list[dict[str, Any]]:
    """The keyword arguments of every evaluation job of the matrix, as the executors build
    them (its checkpoint and dataset exist)."""
    from intact.contract import DATASETS_DIR
    from orchestrator.executors.base import eval_dataset_dir
    from orchestrator.matrix.graph import expand_matrix
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store

    loaded = load_matrix(path)
    graph = expand_matrix(loaded, code)
    store = Store(store_root)
    ds_dir = {ds.id: store.local_dir(DATASETS_DIR, ds.id) for ds in graph.datasets}
    trains = {t.id: t for t in graph.trains}
    calls = []
    for slot in graph.evals:
        ck = store.checkpoint(slot.train_id, slot.epoch)
        assert ck is not None, "the cell was not trained"
        calls.append(
            {
                "checkpoint": str(ck[0]),
                "dataset_dir": str(eval_dataset_dir(slot, trains[slot.train_id], ds_dir)),
                "threads": 1,
                **slot.evaluate_kwargs(),
            }
        )
    return calls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=200)
    ap.add_argument("--episodes", type=int, default=6, help="at most 6 (the smoke data)")
    ap.add_argument(
        "--cem-iterations",
        type=int,
        default=0,
        help="0: Direct jobs; N: pure CEM jobs of 64 samples x N iterations (longer jobs)",
    )
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--tracking", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args()

    import ray

    from intact.jobs import evaluate_job
    from intact.provenance import code_identity
    from orchestrator.executors.ray_executor import run_matrix_ray, start_ray
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store
    from orchestrator.tracking import Tracker

    code = code_identity()
    tmp = Path(tempfile.mkdtemp(prefix="intact-overhead-"))
    try:
        base = tmp / "base"
        t0 = time.perf_counter()
        start_ray(num_cpus=args.cpus)
        ray_start = time.perf_counter() - t0
        # the dataset, the trained cell and one evaluation: not timed
        warm = _matrix(tmp, base, 10_000, 10_001, args)
        settings = max(1, args.jobs // 3)
        spec = load_matrix(warm).spec  # its tracking store is created here, not timed
        tracker = Tracker(base, spec.name, uri=spec.tracking.uri, enabled=spec.tracking.enabled)
        run_matrix_ray(load_matrix(warm), Store(base), code, tracker=tracker)
        jobs = _matrix(tmp, base, 0, settings, args)
        calls = _eval_calls(jobs, base, code)

        # serial: the compute itself (after one warm call)
        evaluate_job(**calls[0])
        each = []
        for kw in calls:
            t = time.perf_counter()
            evaluate_job(**kw)
            each.append(time.perf_counter() - t)
        compute = sum(each)

        # plain Ray tasks, workers warmed by one round first
        task = ray.remote(num_cpus=1)(evaluate_job)
        ray.get([task.remote(**calls[i % len(calls)]) for i in range(args.cpus)])
        t, cpu = time.perf_counter(), time.process_time()
        ray.get([task.remote(**kw) for kw in calls])
        plain = time.perf_counter() - t
        plain_cpu = time.process_time() - cpu

        # intact on a copy of the store without the records of these jobs (workers warm)
        store = tmp / "run"
        shutil.copytree(base, store)
        path = _matrix(tmp, store, 0, settings, args)
        loaded = load_matrix(path)
        spec = loaded.spec
        tracker = Tracker(store, spec.name, uri=spec.tracking.uri, enabled=spec.tracking.enabled)
        t, cpu = time.perf_counter(), time.process_time()
        if os.environ.get("OVERHEAD_PROFILE"):  # where the driver's time goes
            import cProfile

            prof = cProfile.Profile()
            rep = prof.runcall(run_matrix_ray, loaded, Store(store), code, tracker=tracker)
            prof.dump_stats(os.environ["OVERHEAD_PROFILE"])
        else:
            rep = run_matrix_ray(loaded, Store(store), code, tracker=tracker)
        ours = time.perf_counter() - t
        driver_cpu = time.process_time() - cpu
        assert rep.ran["evaluate"] == len(calls) and not rep.failed, rep
        if args.tracking:  # every evaluation is in MLflow once, as a finished child run
            from mlflow.tracking import MlflowClient

            client = MlflowClient(tracking_uri=tracker.uri)
            exp = client.get_experiment_by_name(spec.name)
            children = client.search_runs(
                [exp.experiment_id], "tags.`intact.kind` = 'evaluate'", max_results=50_000
            )
            ids = [r.data.tags["intact.job_id"] for r in children]
            finished = {r.info.status for r in children}
            warm_evals = 3  # the warm-up matrix's one setting x 3 evaluation seeds
            assert len(ids) == len(set(ids)) == len(calls) + warm_evals, (len(ids), len(calls))
            assert finished == {"FINISHED"}, finished
        ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    n = len(calls)
    ideal = compute / args.cpus
    print(
        f"{n} evaluation jobs of {args.episodes} "
        f"{f'CEM 64x{args.cem_iterations}' if args.cem_iterations else 'Direct'} episodes "
        "(smoke, TwoRoom) on "
        f"{args.cpus} CPUs; job compute {compute:.1f} s in all, {1000 * compute / len(each):.0f}"
        f" ms a job (min {1000 * min(each):.0f}, max {1000 * max(each):.0f}); "
        f"Ray start {ray_start:.1f} s (once per run, not counted); "
        f"MLflow {'on' if args.tracking else 'off'}"
    )
    print(f"{'way':<12}{'wall s':>9}{'jobs/s':>9}{'overhead':>10}")
    print(f"{'ideal':<12}{ideal:>9.2f}{n / ideal:>9.1f}{'0.0%':>10}")
    for name, wall in (("plain Ray", plain), ("intact", ours)):
        print(f"{name:<12}{wall:>9.2f}{n / wall:>9.1f}{wall / ideal - 1:>10.1%}")
    print(f"intact / plain Ray wall: {ours / plain:.3f}")
    for name, cpu in (("plain Ray", plain_cpu), ("intact", driver_cpu)):
        print(
            f"{name} driver CPU: {cpu:.2f} s, {1000 * cpu / n:.1f} ms a job, "
            f"{cpu / compute:.1%} of the jobs' compute"
        )
    if os.environ.get("OVERHEAD_PROFILE"):
        import pstats

        pstats.Stats(os.environ["OVERHEAD_PROFILE"]).sort_stats("cumulative").print_stats(40)


if __name__ == "__main__":
    main()
