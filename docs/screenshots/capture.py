"""Screenshots of three pages of the built site (home, matrix reference, one tutorial),
rendered by headless Chromium from a server on 127.0.0.1, into this folder.

    .venv/bin/python docs/screenshots/capture.py            # needs /usr/bin/chromium

The site is built with `mkdocs build --strict` into a temporary folder first (never into the
tree). Chromium runs with no network beyond loopback: no sync, no component updates, no
background requests, a fresh profile.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
# file name -> page of the site
PAGES: dict[str, str] = {
    "home.png": "",
    "matrix-reference.png": "reference/matrix/",
    "tutorial-search-then-confirm.png": "tutorials/search-then-confirm/",
}
CHROMIUM_FLAGS: tuple[str, ...] = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--hide-scrollbars", "--window-size=1280,1000",
)  # fmt: skip


def build(site: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(site)],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        check=True,
        timeout=600,
    )


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 (the base's name)
        pass


def capture(site: Path, out: Path, chromium: str) -> list[Path]:
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    port = server.server_address[1]
    written: list[Path] = []
    try:
        for name, page in PAGES.items():
            target = out / name
            with tempfile.TemporaryDirectory() as profile:
                subprocess.run(
                    [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                     f"--screenshot={target}", f"http://127.0.0.1:{port}/{page}"],
                    check=True, capture_output=True, timeout=120,
                )  # fmt: skip
            written.append(target)
    finally:
        server.shutdown()
    return written


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="folder for the PNG files")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    ap.add_argument("--site", type=Path, help="an existing build to render (default: build one)")
    args = ap.parse_args()
    if not Path(args.chromium).exists():
        raise SystemExit(f"no Chromium at {args.chromium} (Debian: apt-get install chromium)")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        site = args.site or Path(tmp) / "site"
        if args.site is None:
            build(site)
        for path in capture(site, args.out, args.chromium):
            print(path)


if __name__ == "__main__":
    main()
