"""The cluster under faults, on hosts that share nothing but the network (issue 32).

A Ray head (with moto's S3 server) and two worker hosts, each in its own network and
mount namespaces (`benchmarks.hosts`), run one small matrix on a bucket, once without a
fault and once under each fault:

- `link`: a worker's link down for `--link-down-s` mid-evaluation, then up again;
- `worker`: the worker host that trains a cell killed (every process, -9) once the cell has
  committed its first epoch; the cell resumes on the other host from that epoch;
- `s3`: the S3 endpoint stopped (SIGSTOP) for `--s3-outage-s` mid-run, then resumed with
  its data; the run waits with backoff and says so;
- `driver`: the driver's host killed once some evaluations are in the bucket; a driver
  started on the other worker host resumes from the bucket alone.

Each ends with the driver's exit code, the rows expected, present and duplicated, the
checkpoints against the fault-free run's (the same bytes), and the wall time against the
fault-free run. Needs root; prints why not and exits 2 elsewhere.

    sudo .venv/bin/python -m benchmarks.faults --link-down-s 20 --s3-outage-s 60
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from benchmarks.hosts import Hosts, usable

SEEDS = (0, 42)
EPOCHS = 3
PLANNERS = 3
EPISODES = 2
LEASE_TTL_S = 5.0  # the bucket lease's lifetime here, so a killed driver's expires soon

MATRIX = """\
name: faults
store: s3://{bucket}/store{options}
executor: {{ray: {{address: "{ray}"}}}}
tracking: {{enabled: false}}
tasks: [tworoom]
train:
  preset: smoke
  overrides: {{epochs: {epochs}, max_steps_per_epoch: 40}}
  axes: {{seed: [{seeds}], objective: [goal_intact]}}
  resources: {{cpus: 1}}
eval:
  epochs: all
  eval_seed: [0]
  episodes: {episodes}
  planners: {{direct: {{}}, pure_cem: {{samples: 64, iterations: 4, elites: 8}}, random: {{}}}}
  resources: {{cpus: 1}}
"""

# On the head host: what the bucket holds, every 0.25 s, into a file the test reads
# (this process is outside the namespaces and cannot reach the endpoint itself).
WATCH = """\
import json, os, sys, time
import pyarrow.fs as pafs
fs = pafs.S3FileSystem(endpoint_override=sys.argv[1], scheme="http", connect_timeout=1,
                       request_timeout=2, retry_strategy=pafs.AwsStandardS3RetryStrategy(1))
root, out = sys.argv[2], sys.argv[3]
while True:
    try:
        sel = pafs.FileSelector(root, recursive=True, allow_not_found=True)
        names = [i.path for i in fs.get_file_info(sel) if i.type == pafs.FileType.File]
        records = sum(1 for n in names if "/records/" in n and n.endswith(".parquet")
                      and not n.rsplit("/", 1)[-1].startswith("."))
        epochs = sum(1 for n in names if "/checkpoints/" in n and n.endswith("/COMMIT.json"))
        state = {"records": records, "epochs": epochs, "t": time.time()}
        with open(out + ".tmp", "w") as f:
            json.dump(state, f)
        os.replace(out + ".tmp", out)
    except OSError:
        pass
    time.sleep(0.25)
"""

# On the head host, after a run: every row's key and every committed checkpoint's digest.
CHECK = """\
import json, sys
from orchestrator.store import Store
store = Store(sys.argv[1], create=False)
rows = store.read_records().to_pylist()
keys = sorted([r["job_id"], r["episode"], bool(r["success"])] for r in rows)
import pyarrow.fs as pafs
sel = pafs.FileSelector(store.base + "/checkpoints", recursive=True, allow_not_found=True)
commits = {}
for info in store.fs.get_file_info(sel):
    if info.path.endswith("/COMMIT.json"):
        with store.fs.open_input_stream(info.path) as f:
            doc = json.loads(f.read())
        rel = info.path[len(store.base) + 1 :]
        # the checkpoints (whose digests name the evaluations), not the training state
        pt = {k: v["sha256"] for k, v in doc["files"].items()
              if k.endswith(".pt") and not k.endswith(".state.pt")}
        commits[rel.rsplit("/", 1)[0]] = pt
print(json.dumps({"rows": keys, "checkpoints": commits}))
"""


@dataclass
class Outcome:
    fault: str
    what: str
    exit: int
    expected: int
    present: int
    duplicated: int
    same_bytes: bool | None
    wall_s: float
    said: list[str] = field(default_factory=list)  # lines of the driver's log that matter
    differs: list[str] = field(default_factory=list)  # what is not the fault-free run's
    log: str = ""


class Bench:
    """The hosts, the cluster on them, and one bucket per run."""

    def __init__(
        self,
        base: Path,
        store_options: str = "",
        seeds: tuple[int, ...] = SEEDS,
        lease_ttl_s: float = LEASE_TTL_S,
        run_timeout_s: float = 900.0,
    ) -> None:
        self.hosts = Hosts(base, workers=2, drivers=1)
        self.store_options = store_options  # an s3:// URI's query (`objstore.S3_OPTIONS`)
        self.seeds = seeds  # one training cell per seed
        self.lease_ttl_s = lease_ttl_s
        self.run_timeout_s = run_timeout_s  # a run that has not ended by then failed

        self.baseline: dict | None = None
        self.baseline_s: float | None = None
        self.runs = 0

    @property
    def jobs(self) -> int:
        """The matrix's evaluations: cells x epochs x planners (one evaluation seed)."""
        return len(self.seeds) * EPOCHS * PLANNERS

    def __enter__(self) -> Bench:
        try:
            h = self.hosts.start()
            h.start_s3()
            h.ray_start("head", 0)  # the head runs no job: the two workers hold the CPUs
            # the workers and the driver's host (a node with no CPU for jobs) join at once
            h.ray_start_all({"w1": 1, "w2": 1, "d1": 0})
        except BaseException:
            self.hosts.close()  # no namespace or process outlives a failed start
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.hosts.close()

    def ensure_host(self, name: str, cpus: int) -> None:
        """A host killed by an earlier fault joins the cluster again."""
        if not any("raylet" in p for p in self.hosts.processes(name)):
            self.hosts.ray_start(name, cpus)

    def _matrix(self, host: str, bucket: str) -> str:
        text = MATRIX.format(bucket=bucket, ray=self.hosts.ray, epochs=EPOCHS,
                             seeds=", ".join(map(str, self.seeds)), episodes=EPISODES,
                             options=self.store_options)  # fmt: skip
        path = self.hosts.hosts[host].root / f"{bucket}.yaml"
        path.write_text(text)
        return str(path)

    def driver(self, host: str, bucket: str, *args: str):  # type: ignore[no-untyped-def]
        matrix = self._matrix(host, bucket)
        env = {"INTACT_LEASE_TTL_S": f"{self.lease_ttl_s:g}"}
        argv = [sys.executable, "-m", "cli", "run", matrix, "--no-progress", *args]
        log = f"driver-{bucket}-{len(self.hosts.procs)}.log"
        return self.hosts.popen(host, argv, env=env, log=log, cwd=str(Path.cwd())), log

    def watch(self, bucket: str):  # type: ignore[no-untyped-def]
        h = self.hosts
        out = h.head.root / f"watch-{bucket}.json"
        proc = h.popen("head", [sys.executable, "-c", WATCH, h.s3, f"{bucket}/store", str(out)])
        return proc, out

    def check(self, bucket: str) -> dict:
        out = self.hosts.run("head", [sys.executable, "-c", CHECK, f"s3://{bucket}/store"],
                             cwd=str(Path.cwd()))  # fmt: skip
        return json.loads(out.strip().splitlines()[-1])

    def run(
        self, fault: str, what: str, inject: Callable[[Path], None] | None, host: str = "head"
    ) -> Outcome:
        """One run on a fresh bucket; `inject(state, proc, bench, bucket)` is called beside it
        (it waits for its moment itself) and may return a second driver's (proc, log, host)
        to wait for."""
        self.runs += 1
        bucket = f"faults-{fault}-{self.runs}"
        self.hosts.bucket(bucket)
        watcher, state = self.watch(bucket)
        t0 = time.monotonic()
        proc, log = self.driver(host, bucket)
        followup = None
        try:
            if inject is not None:
                followup = inject(state, proc, self, bucket)
            if followup is not None:
                proc, log, host = followup
            try:
                rc = proc.wait(timeout=self.run_timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                raise TimeoutError(
                    f"{fault}: the driver had not ended after {self.run_timeout_s:g} s:\n"
                    + self.hosts.log(host if followup is None else followup[2], log)[-3000:]
                ) from None
        finally:
            watcher.kill()
        wall = time.monotonic() - t0
        text = self.hosts.log(host, log)
        got = self.check(bucket)
        keys = [(r[0], r[1]) for r in got["rows"]]
        outcome = Outcome(
            fault=fault,
            what=what,
            exit=rc,
            expected=self.jobs * EPISODES,
            present=len(keys),
            duplicated=len(keys) - len(set(keys)),
            same_bytes=None,
            wall_s=wall,
            said=[ln for ln in text.splitlines() if _matters(ln)],
            log=text,
        )
        if self.baseline is None and fault == "none":
            self.baseline, self.baseline_s = got, wall
        elif self.baseline is not None:
            base = self.baseline
            outcome.differs = [
                k for k in sorted(set(got["checkpoints"]) | set(base["checkpoints"]))
                if got["checkpoints"].get(k) != base["checkpoints"].get(k)
            ] + (["rows"] if got["rows"] != base["rows"] else [])  # fmt: skip
            outcome.same_bytes = not outcome.differs
        return outcome


def _matters(line: str) -> bool:
    words = ("unreachable", "answers again", "took over", "lost", "restart", "reconnect",
             "failed", "retry", "ran ", "Error", "landed without", "sending them")  # fmt: skip
    return any(w in line for w in words)


def wait_for(state: Path, key: str, at_least: int, proc, timeout: float = 300) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the run ended (exit {proc.returncode}) before its fault")
        try:
            if json.loads(state.read_text())[key] >= at_least:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.1)
    raise TimeoutError(f"no {at_least} {key} within {timeout} s")


# -- the faults ------------------------------------------------------------------------------
def link_down(seconds: float) -> Callable:
    def inject(state, proc, bench, bucket):  # type: ignore[no-untyped-def]
        wait_for(state, "records", 1, proc)  # evaluations are running
        bench.hosts.link("w2", up=False)
        time.sleep(seconds)
        bench.hosts.link("w2", up=True)

    return inject


def worker_killed() -> Callable:
    def inject(state, proc, bench, bucket):  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # a cell has committed an epoch and trains on
            wait_for(state, "epochs", 1, proc)
            for name in ("w1", "w2"):
                if any("_train_task" in p for p in bench.hosts.processes(name)):
                    bench.hosts.kill(name)
                    return None
            time.sleep(0.05)
        raise TimeoutError("no training host to kill")

    return inject


def s3_stopped(seconds: float) -> Callable:
    def inject(state, proc, bench, bucket):  # type: ignore[no-untyped-def]
        wait_for(state, "records", 1, proc)
        bench.hosts.pause_s3()
        try:
            time.sleep(seconds)
        finally:
            bench.hosts.resume_s3()

    return inject


def driver_killed() -> Callable:
    def inject(state, proc, bench, bucket):  # type: ignore[no-untyped-def]
        wait_for(state, "records", 2, proc)
        bench.hosts.kill("d1")  # the driver's host, its node of the cluster with it
        proc.wait(timeout=60)
        again, log = bench.driver("w2", bucket, "--wait-for-store", "60")
        return again, log, "w2"

    return inject


def table(outcomes: list[Outcome], baseline_s: float | None) -> str:
    head = ("| fault | what the run did | exit | rows expected / present / duplicated | "
            "same bytes as fault-free | wall s (x fault-free) |")  # fmt: skip
    lines = [head, "|---|---|---|---|---|---|"]
    for o in outcomes:
        ratio = f" ({o.wall_s / baseline_s:.2f}x)" if baseline_s else ""
        same = "-" if o.same_bytes is None else ("yes" if o.same_bytes else "NO")
        lines.append(f"| {o.fault} | {o.what} | {o.exit} | {o.expected} / {o.present} / "
                     f"{o.duplicated} | {same} | {o.wall_s:.1f}{ratio} |")  # fmt: skip
    return "\n".join(lines)


def measure(
    base: Path, faults: list[str], link_s: float, s3_s: float, echo: Callable = print
) -> list[Outcome]:
    out = []
    with Bench(base) as bench:
        plan = {
            "link": (f"w2's link down {link_s:g} s mid-evaluation", link_down(link_s), "head"),
            "worker": ("the training host killed after epoch 1", worker_killed(), "head"),
            "s3": (f"S3 stopped {s3_s:g} s mid-run", s3_stopped(s3_s), "head"),
            "driver": ("the driver's host killed; a driver on w2 resumes", driver_killed(), "d1"),
        }
        out.append(bench.run("none", "no fault", None))
        echo(f"none: {out[-1].wall_s:.1f} s, exit {out[-1].exit}")
        for name in faults:
            for host, cpus in (("w1", 1), ("w2", 1), ("d1", 0)):
                bench.ensure_host(host, cpus)
            what, inject, host = plan[name]
            out.append(bench.run(name, what, inject, host))
            echo(f"{name}: {out[-1].wall_s:.1f} s, exit {out[-1].exit}")
        table_text = table(out, bench.baseline_s)
    echo(table_text)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--faults", default="link,worker,s3,driver")
    ap.add_argument("--link-down-s", type=float, default=20.0)
    ap.add_argument("--s3-outage-s", type=float, default=60.0)
    args = ap.parse_args(argv)
    why = usable()
    if why:
        print(f"benchmarks.faults: {why}", file=sys.stderr)
        return 2
    faults = [f for f in args.faults.split(",") if f]
    with tempfile.TemporaryDirectory(prefix="ih", dir="/tmp") as tmp:  # short: Ray's sockets
        outcomes = measure(Path(tmp), faults, args.link_down_s, args.s3_outage_s)
    for o in outcomes:
        if o.said:
            print(f"\n{o.fault}: " + "\n  ".join(o.said[:12]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
