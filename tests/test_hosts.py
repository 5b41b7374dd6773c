"""The cluster under faults on hosts that share nothing but the network (`benchmarks.faults`
at its smallest size): a Ray head with moto's S3 server, two worker hosts and a driver host,
each in its own network, mount and UTS namespaces. Each fault's run must end with every
expected row exactly once, no job counted twice, and the bytes of the fault-free run.

Needs root (namespaces); skipped with the reason elsewhere. The faults' full sizes (a link
down 20 s, S3 stopped 60 s) are `python -m benchmarks.faults`, reported in docs/benchmarks.md.
"""

from __future__ import annotations

import json
import re
import shutil
import tempfile
from pathlib import Path

import pytest

from benchmarks import faults
from benchmarks.hosts import usable

WHY = usable()
pytestmark = [
    pytest.mark.skipif(WHY is not None, reason=WHY or ""),
    pytest.mark.xdist_group("hosts"),  # one cluster of hosts, on one worker
]

# the S3 options of the test's store: each attempt gives up within seconds, so a short
# outage surfaces to the store's own waiting (the benchmark's 60 s does so by itself)
QUICK_S3 = "?request_timeout=2&connect_timeout=1&retries=1"


@pytest.fixture(scope="module")
def bench():
    # one training cell: the host that trains it is killed, the other resumes it
    # a short folder of its own (Ray's socket paths under it must fit 107 bytes)
    base = Path(tempfile.mkdtemp(prefix="ih", dir="/tmp"))
    try:
        with faults.Bench(
            base, store_options=QUICK_S3, seeds=(0,), lease_ttl_s=3.0, run_timeout_s=240
        ) as b:
            outcome = b.run("none", "no fault", None)
            assert outcome.exit == 0, outcome.log
            assert (outcome.present, outcome.duplicated) == (b.jobs * faults.EPISODES, 0)
            yield b
    finally:
        shutil.rmtree(base, ignore_errors=True)


def _ran(log: str) -> tuple[int, int]:
    """(evaluations run, evaluations already done) from a driver's summary line."""
    m = re.search(r"ran \{[^}]*'evaluate': (\d+)[^}]*\}, already done \{([^}]*)\}", log)
    assert m, log
    done = re.search(r"'evaluate': (\d+)", m.group(2))
    return int(m.group(1)), int(done.group(1)) if done else 0


def _exactly_once(o: faults.Outcome) -> None:
    assert o.exit == 0, o.log
    assert (o.expected, o.present, o.duplicated) == (o.expected, o.expected, 0), o.log
    assert o.same_bytes, "checkpoints or rows differ from the fault-free run"


def _fresh(bench: faults.Bench) -> None:
    for host, cpus in (("w1", 1), ("w2", 1), ("d1", 0)):
        bench.ensure_host(host, cpus)


def test_the_hosts_share_no_network_or_filesystem(bench):
    h = bench.hosts
    head, w1 = h.hosts["head"], h.hosts["w1"]
    assert head.netns != w1.netns
    # a host sees its own folder, and no other host's
    (w1.root / "only-here").write_text("w1")
    code = "import os, sys; print(os.path.exists(sys.argv[1]), sorted(os.listdir(sys.argv[2])))"
    mine = h.run("w1", ["python3", "-c", code, str(w1.root / "only-here"), str(h.base)])
    theirs = h.run("w2", ["python3", "-c", code, str(w1.root / "only-here"), str(h.base)])
    assert mine.split()[0] == "True" and "'w1'" in mine and "'w2'" not in mine, mine
    assert theirs.split()[0] == "False" and "'w1'" not in theirs, theirs
    assert h.run("w1", ["python3", "-c", "import socket; print(socket.gethostname())"]).strip() == (
        "w1"
    )
    # a host sees its own processes only (Ray finds a driver's node among the raylets it sees)
    code = "import json, os; print(json.dumps([p for p in os.listdir('/proc') if p.isdigit()]))"
    pids = json.loads(h.run("w1", ["python3", "-c", code]).strip().splitlines()[-1])
    assert "1" in pids and len(pids) < 40, pids
    # the machine's own interfaces are not there: only lo and the host's link
    links = h.run("w1", ["ip", "-o", "link"])
    assert {ln.split(":")[1].strip().split("@")[0] for ln in links.splitlines()} == {"lo", "eth0"}


def test_a_workers_link_down_mid_evaluation(bench):
    _fresh(bench)
    o = bench.run("link", "w2's link down", faults.link_down(4.0))
    _exactly_once(o)


def test_the_training_host_killed_resumes_on_the_other_to_the_same_bytes(bench):
    _fresh(bench)
    o = bench.run("worker", "the training host killed", faults.worker_killed())
    _exactly_once(o)
    # the cell went out again: by Ray's own retry of its task on the live host, or by the
    # driver's resend after a pause where Ray's retries too came to the dead host
    assert "Task _train_task failed" in o.log or "lost with its host train" in o.log, o.log
    ran, done = _ran(o.log)
    assert (ran, done) == (bench.jobs, 0)


def test_the_s3_endpoint_stopped_mid_run_waits_with_backoff_and_goes_on(bench):
    _fresh(bench)
    o = bench.run("s3", "S3 stopped", faults.s3_stopped(9.0))
    _exactly_once(o)
    assert "unreachable while" in o.log and "answers again" in o.log, o.log


def test_the_drivers_host_killed_and_a_driver_on_another_host_resumes(bench):
    _fresh(bench)
    o = bench.run("driver", "the driver's host killed", faults.driver_killed(), "d1")
    _exactly_once(o)
    assert "took over the expired lease of pid" in o.log and " on d1 " in o.log, o.log
    ran, done = _ran(o.log)
    assert ran + done == bench.jobs and done >= 2, o.log  # only what was missing ran
