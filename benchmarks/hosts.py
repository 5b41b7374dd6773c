"""Test hosts that share neither a network nor a filesystem view with each other: Linux
network namespaces joined by veth links to a bridge inside the head host's namespace, every
process of a host in a mount namespace of its own in which the hosts' common folder is an
empty tmpfs with only the host's own folder in it (its Ray session, node-local store cache,
home, working directory and temporary files): no host sees another's files. The folder is
short (`/tmp/ih...`): Ray's socket paths under it must fit a Unix socket's 107 bytes.

Only what crosses the links is shared: Ray's own protocol and the S3 API of the moto server
that runs on the head host. Addresses are this harness's own (10.231.<n>.0/24, inside the
namespaces only; the machine's interfaces and routes are untouched), and every namespace is
deleted when the harness closes. Needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN): `usable()`
says why not where it cannot run.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

RAY_PORT = 6379
S3_PORT = 9000
# the moto server in-process (not `python -m moto.server`, whose server is a child process
# that a SIGSTOP of the parent would not stop)
MOTO = (
    "import sys, time\n"
    "from moto.server import ThreadedMotoServer\n"
    "ThreadedMotoServer(ip_address=sys.argv[1], port=int(sys.argv[2]), verbose=False).start()\n"
    "print('moto up', flush=True)\n"
    "time.sleep(10 ** 7)\n"
)


def usable() -> str | None:
    """None where the harness can run here, else why not (for a skip)."""
    if os.geteuid() != 0:
        return "separate test hosts need root (network and mount namespaces)"
    for tool in ("ip", "unshare", "nsenter"):
        if shutil.which(tool) is None:
            return f"separate test hosts need `{tool}`"
    probe = f"intact-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot make a network namespace here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _sh(*argv: str) -> None:
    done = subprocess.run(argv, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {done.stderr.strip()}")


@dataclass
class Host:
    name: str  # head, w1, w2
    netns: str
    address: str
    device: str  # its end of the link, inside its own namespace
    root: Path  # its own folder, at the same path inside its namespace and outside
    stage: Path  # where its folder is held while the common folder is covered


class Hosts:
    """A head host, `workers` worker hosts and `drivers` hosts for drivers alone (see the
    module docstring)."""

    def __init__(self, base: Path, workers: int = 2, drivers: int = 0) -> None:
        self.base = base
        tag = f"{os.getpid() % 10000}"
        self.subnet = 10 + os.getpid() % 240  # one /24 per test process
        self.bridge = "br0"
        self.hosts: dict[str, Host] = {}
        names = ["head", *(f"w{k}" for k in range(1, workers + 1))]
        names += [f"d{k}" for k in range(1, drivers + 1)]
        for i, name in enumerate(names):
            root = base / name
            root.mkdir(parents=True, exist_ok=True)
            stage = base.with_name(f"{base.name}.{name}")
            stage.mkdir(exist_ok=True)
            self.hosts[name] = Host(
                name,
                f"it{tag}-{name}",
                f"10.231.{self.subnet}.{i + 1}",
                "eth0" if name != "head" else self.bridge,
                root,
                stage,
            )
        # the cluster's shared secret, the same on every host (Ray's token authentication)
        self.token = secrets.token_hex(16)
        self.procs: list[subprocess.Popen] = []
        self.init: dict[str, int] = {}  # host -> the pid of its init (`boot`)

    @property
    def head(self) -> Host:
        return self.hosts["head"]

    @property
    def s3(self) -> str:
        return f"http://{self.head.address}:{S3_PORT}"

    @property
    def ray(self) -> str:
        return f"{self.head.address}:{RAY_PORT}"

    # -- the network ------------------------------------------------------------------------
    def start(self) -> Hosts:
        head = self.head
        for host in self.hosts.values():
            _sh("ip", "netns", "add", host.netns)
            _sh("ip", "-n", host.netns, "link", "set", "lo", "up")
        _sh("ip", "-n", head.netns, "link", "add", self.bridge, "type", "bridge")
        _sh("ip", "-n", head.netns, "addr", "add", f"{head.address}/24", "dev", self.bridge)
        _sh("ip", "-n", head.netns, "link", "set", self.bridge, "up")
        for host in self.hosts.values():
            if host is head:
                continue
            port = f"to-{host.name}"
            _sh("ip", "-n", head.netns, "link", "add", port, "type", "veth", "peer", "name",
                host.device, "netns", host.netns)  # fmt: skip
            _sh("ip", "-n", head.netns, "link", "set", port, "master", self.bridge, "up")
            _sh("ip", "-n", host.netns, "addr", "add", f"{host.address}/24", "dev", host.device)
            _sh("ip", "-n", host.netns, "link", "set", host.device, "up")
        return self

    def link(self, name: str, up: bool) -> None:
        """Takes a worker host's link down (or up again) from inside its own namespace."""
        host = self.hosts[name]
        _sh("ip", "-n", host.netns, "link", "set", host.device, "up" if up else "down")

    # -- processes on a host ----------------------------------------------------------------
    def env(self, host: Host, extra: dict[str, str] | None = None) -> dict[str, str]:
        keep = ("PATH", "LANG", "LC_ALL", "MUJOCO_GL", "PYTHONPATH", "VIRTUAL_ENV")
        env = {k: os.environ[k] for k in keep if k in os.environ}
        env.update(
            HOME=str(host.root / "home"),
            TMPDIR=str(host.root),
            INTACT_CACHE=str(host.root / "cache"),
            RAY_USAGE_STATS_ENABLED="0",
            MLFLOW_DISABLE_TELEMETRY="true",
            AWS_ACCESS_KEY_ID="test",
            AWS_SECRET_ACCESS_KEY="test",
            AWS_DEFAULT_REGION="us-east-1",
            AWS_ENDPOINT_URL=self.s3,
            PYTHONUNBUFFERED="1",
            RAY_AUTH_MODE="token",
            RAY_AUTH_TOKEN=self.token,
        )
        env.update(extra or {})
        return env

    def boot(self, name: str) -> None:
        """The host's init: a process that holds the host's mount, UTS and PID namespaces
        (inside its network namespace) for as long as the host lives. In them only the
        host's own folder is left in the hosts' common folder (an empty tmpfs over it), its
        name resolves to its own address, and its processes see no other host's (Ray finds
        a driver's node among the raylets it sees running). Every later command joins them
        (`popen`); killing the host's processes ends it."""
        host = self.hosts[name]
        for sub in ("home", "cache"):
            (host.root / sub).mkdir(exist_ok=True)
        (host.root / "etc-hosts").write_text(f"127.0.0.1 localhost\n{host.address} {host.name}\n")
        script = (
            'mount --bind "$0" "$1" && mount --bind "$0/etc-hosts" /etc/hosts && '
            'mount -t tmpfs intact-hosts "$2" && mkdir -p "$0" && mount --move "$1" "$0" && '
            'hostname "$3" && exec sleep 1000000'
        )
        cmd = ["ip", "netns", "exec", host.netns, "unshare", "--mount", "--uts", "--pid",
               "--fork", "--mount-proc", "--propagation", "private", "sh", "-c", script,
               str(host.root), str(host.stage), str(self.base), host.name]  # fmt: skip
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # fmt: skip
        self.procs.append(proc)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # the init: the sleep, once its mounts are made
            for pid in self.pids(name):
                try:
                    if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"sleep\0"):
                        self.init[name] = pid
                        return
                except OSError:
                    continue
            time.sleep(0.05)
        raise RuntimeError(f"host {name} did not boot")

    def popen(
        self,
        name: str,
        argv: Sequence[str],
        env: dict[str, str] | None = None,
        log: str | None = None,
        cwd: str | None = None,
    ) -> subprocess.Popen:
        """`argv` on host `name`, inside its namespaces (`boot`), with its own environment,
        in `cwd` (default its folder); output to `log` (a file in the host's folder)."""
        host = self.hosts[name]
        if name not in self.init or not Path(f"/proc/{self.init[name]}").exists():
            self.boot(name)
        cmd = ["nsenter", "-t", str(self.init[name]), "-n", "-m", "-u", "-p", "--",
               "sh", "-c", 'cd "$0" && exec "$@"', cwd or str(host.root), *argv]  # fmt: skip
        out = open(host.root / log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
        proc = subprocess.Popen(
            cmd,
            env=self.env(host, env),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        self.procs.append(proc)
        return proc

    def run(self, name: str, argv: Sequence[str], timeout: float = 120, **kw) -> str:  # type: ignore[no-untyped-def]
        """`argv` on a host, to completion; its output (raises on a non-zero exit)."""
        log = f"{Path(argv[0]).name}.{len(self.procs)}.log"
        proc = self.popen(name, argv, log=log, **kw)
        rc = proc.wait(timeout=timeout)
        text = self.log(name, log)
        if rc != 0:
            raise RuntimeError(f"{name}: {' '.join(argv)} exited {rc}:\n{text}")
        return text

    def log(self, name: str, log: str) -> str:
        path = self.hosts[name].root / log
        return path.read_text(errors="replace") if path.exists() else ""

    def pids(self, name: str) -> list[int]:
        out = subprocess.run(["ip", "netns", "pids", self.hosts[name].netns],
                             capture_output=True, text=True).stdout  # fmt: skip
        return [int(p) for p in out.split()]

    def kill(self, name: str) -> int:
        """Every process of the host killed -9 at once (the host's power cut); how many."""
        pids = self.pids(name)
        self.init.pop(name, None)
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        return len(pids)

    def processes(self, name: str) -> list[str]:
        """The command lines of the host's processes."""
        lines = []
        for pid in self.pids(name):
            try:
                raw = Path(f"/proc/{pid}/cmdline").read_bytes()
                lines.append(raw.replace(b"\0", b" ").decode(errors="replace"))
            except OSError:
                continue
        return lines

    # -- the services -----------------------------------------------------------------------
    def start_s3(self) -> None:
        """moto's S3 server on the head host, at its link address."""
        head = self.head
        self.popen("head", [sys.executable, "-c", MOTO, head.address, str(S3_PORT)],
                   log="moto.log")  # fmt: skip
        self._wait_port(head, S3_PORT, "moto")

    def _wait_port(self, host: Host, port: int, what: str, timeout: float = 60) -> None:
        probe = (
            "import socket, sys\n"
            "s = socket.create_connection((sys.argv[1], int(sys.argv[2])), timeout=1)\n"
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            done = subprocess.run(
                ["ip", "netns", "exec", host.netns, sys.executable, "-c", probe, host.address,
                 str(port)], capture_output=True,
            )  # fmt: skip
            if done.returncode == 0:
                return
            time.sleep(0.2)
        raise RuntimeError(f"{what} did not listen on {host.address}:{port}")

    def pause_s3(self) -> None:
        """The endpoint stops answering (SIGSTOP), its data kept in its memory."""
        os.kill(self._moto_pid(), signal.SIGSTOP)

    def resume_s3(self) -> None:
        os.kill(self._moto_pid(), signal.SIGCONT)

    def _moto_pid(self) -> int:
        for pid in self.pids("head"):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"ThreadedMotoServer" in cmd and not cmd.startswith((b"ip\0", b"nsenter\0")):
                return pid
        raise RuntimeError("no moto server on the head host")

    def bucket(self, name: str) -> None:
        code = "import sys, boto3\nboto3.client('s3').create_bucket(Bucket=sys.argv[1])\n"
        self.run("head", [sys.executable, "-c", code, name])

    def ray_start(self, name: str, cpus: int) -> None:
        """`ray start` on a host: the head (with no CPU for jobs: the workers run them) or a
        worker joining it."""
        self.run(name, self._ray_start(name, cpus), timeout=120)

    def ray_start_all(self, cpus: dict[str, int]) -> None:
        """`ray start` on several hosts joining the head, side by side."""
        started = {}
        for name, n in cpus.items():
            log = f"ray.{len(self.procs)}.log"
            started[name] = (self.popen(name, self._ray_start(name, n), log=log), log)
        for name, (proc, log) in started.items():
            if proc.wait(timeout=120) != 0:
                raise RuntimeError(f"{name}: ray start exited {proc.returncode}:\n"
                                   f"{self.log(name, log)}")  # fmt: skip

    def _ray_start(self, name: str, cpus: int) -> list[str]:
        host = self.hosts[name]
        ray = str(Path(sys.executable).with_name("ray"))
        common = ["--node-ip-address", host.address, "--num-cpus", str(cpus),
                  "--disable-usage-stats", "--temp-dir", str(host.root / "ray")]  # fmt: skip
        if name == "head":
            argv = [ray, "start", "--head", "--port", str(RAY_PORT), "--include-dashboard",
                    "false", *common]  # fmt: skip
        else:
            argv = [ray, "start", "--address", self.ray, *common]
        return argv

    def close(self) -> None:
        for name in self.hosts:
            self.kill(name)
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        for host in self.hosts.values():
            subprocess.run(["ip", "netns", "del", host.netns], capture_output=True)
            shutil.rmtree(host.stage, ignore_errors=True)
