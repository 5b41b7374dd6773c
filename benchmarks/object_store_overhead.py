"""What a store on object storage costs a matrix: the same matrix run from a fresh store on a
local folder, then on a bucket of moto's S3 server on 127.0.0.1 (started here, on a free
port), one after the other, each `intact run` in its own process and timed by wall clock;
then `intact plan`, `intact status` and `intact results table` against each finished store.

Both copies of the matrix get their store and an MLflow database under `--out` (a bucket has
no default MLflow database), so the two runs differ by the store alone. moto serves from the
same cores as the run.

    .venv/bin/python -m benchmarks.object_store_overhead --matrix matrices/laptop.yaml
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

BUCKET = "overhead-bucket"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _copy(matrix: Path, out: Path, kind: str, store: str) -> Path:
    """The matrix with its store and MLflow database replaced (its lines otherwise kept)."""
    doc = yaml.safe_load(matrix.read_text(encoding="utf-8"))
    doc["store"] = store
    doc["tracking"] = {"uri": f"sqlite:///{out / f'mlflow-{kind}.db'}"}
    path = out / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _timed(args: list[str], env: dict[str, str], log: Path) -> float:
    t = time.perf_counter()
    with log.open("w") as f:
        proc = subprocess.run(args, env=env, stdout=f, stderr=subprocess.STDOUT, check=False)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} exited {proc.returncode}; see {log}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--matrix", type=Path, default=Path("matrices/laptop.yaml"))
    ap.add_argument("--out", type=Path, default=None, help="Where stores and logs go.")
    args = ap.parse_args()
    out = (args.out or Path(tempfile.mkdtemp(prefix="store-overhead-"))).resolve()
    out.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    endpoint = f"http://127.0.0.1:{port}"
    server = (
        "import sys, time\nfrom moto.server import ThreadedMotoServer\n"
        f"ThreadedMotoServer(ip_address='127.0.0.1', port={port}, verbose=False).start()\n"
        "print('up', flush=True)\nwhile True: time.sleep(3600)\n"
    )
    moto = subprocess.Popen(
        [sys.executable, "-c", server], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        assert moto.stdout is not None and moto.stdout.readline().strip() == "up"
        env = {
            **os.environ,
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "RAY_USAGE_STATS_ENABLED": "0",
            "MLFLOW_DISABLE_TELEMETRY": "true",
            "AWS_ACCESS_KEY_ID": "test",
            "AWS_SECRET_ACCESS_KEY": "test",
            "AWS_DEFAULT_REGION": "us-east-1",
            "AWS_ENDPOINT_URL": endpoint,
            "INTACT_CACHE": str(out / "cache"),
        }
        import pyarrow.fs as pafs

        pafs.S3FileSystem(endpoint_override=endpoint, allow_bucket_creation=True).create_dir(BUCKET)
        stores = {"local": str(out / "local-store"), "s3": f"s3://{BUCKET}/store"}
        intact = [sys.executable, "-m", "cli"]
        walls: dict[str, dict[str, float]] = {}
        for kind, store in stores.items():
            path = _copy(args.matrix, out, kind, store)
            run = [*intact, "run", str(path), "--no-progress"]
            walls[kind] = {"run": _timed(run, env, out / f"run-{kind}.log")}
            ran = re.search(r"in ([\d.]+) s", (out / f"run-{kind}.log").read_text())
            walls[kind]["run itself"] = float(ran[1]) if ran else float("nan")
            for cmd in ("plan", "status"):
                walls[kind][cmd] = _timed([*intact, cmd, str(path)], env, out / f"{cmd}-{kind}.log")
            table = [*intact, "results", "table", store]
            walls[kind]["results table"] = _timed(table, env, out / f"table-{kind}.log")
        tables = {k: (out / f"table-{k}.log").read_text().splitlines()[1:] for k in stores}
        print(f"{args.matrix}: fresh store each; logs under {out}")
        print(f"{'':16}{'local s':>10}{'bucket s':>10}{'ratio':>8}")
        for step in walls["local"]:
            a, b = walls["local"][step], walls["s3"][step]
            print(f"{step:16}{a:>10.2f}{b:>10.2f}{b / a:>8.3f}")
        print("same table:", tables["local"] == tables["s3"])
    finally:
        moto.terminate()
        moto.wait(timeout=30)


if __name__ == "__main__":
    main()
