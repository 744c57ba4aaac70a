"""Latency of the studio, through the browser: from pressing Synthesize to the first
animated candidate on screen.

Starts `linkwright studio` (its worker warm, as a user finds it a few seconds after
starting it), opens the page in Debian's Chromium with Playwright, opens a bundled example
and presses Synthesize at the page's first-answer budget (`server.FIRST_ANSWER`), then
times until the page shows a candidate whose animation has moved on from its first frame.
Each round also gives the worker's own time for the job (synthesis and writing the
candidates' folders), so the rest is the page's and the transport's share.

    .venv/bin/python benchmarks/studio.py --example garbage-truck --rounds 5

``--cold`` opens the page as soon as the studio prints its URL, not once its worker is
warm, and also gives the time from the page's load to the first animated candidate: what
a user meets right after starting it (on a fresh install, with ``--linkwright`` the
installed command and an empty ``XDG_CACHE_HOME``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
ROOT = Path(__file__).resolve().parents[1]


def _session(url: str, token: str) -> dict[str, object]:
    request = urllib.request.Request(
        url + "api/session", headers={"Authorization": f"token {token}"}
    )
    with urllib.request.urlopen(request, timeout=10) as answer:
        session: dict[str, object] = json.load(answer)
        return session


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", default="garbage-truck")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cold", action="store_true", help="do not wait for the worker")
    parser.add_argument("--linkwright", help="the linkwright command (default: this checkout's)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="studio-bench-") as tmp:
        command = [args.linkwright] if args.linkwright else [sys.executable, "-m", "linkwright"]
        server = subprocess.Popen(
            [*command, "studio", "--out", tmp],
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env={**os.environ, "MUJOCO_GL": "egl"},
        )
        assert server.stdout is not None
        rows = []
        try:
            printed = server.stdout.readline().strip()  # http://127.0.0.1:PORT/?token=...
            url, _, token = printed.partition("?token=")
            start = time.monotonic()
            while not args.cold and not _session(url, token)["worker_ready"]:
                time.sleep(0.1)
            warm_s = time.monotonic() - start
            first_s = None
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                loaded = time.perf_counter()
                page.goto(printed)
                page.select_option("[data-testid=example]", args.example)
                page.wait_for_function(
                    "name => window.studio && window.studio.design && "
                    "window.studio.design.name === name",
                    arg=args.example,
                )
                for _ in range(args.rounds):
                    before = page.evaluate("window.studio.synth && window.studio.synth.run")
                    t0 = time.perf_counter()
                    page.click("[data-testid=synthesize]")
                    # A new run's candidate on screen, its animation past the first frame.
                    page.wait_for_function(
                        "before => { const s = window.studio; return s.synth && "
                        "s.synth.run !== before && s.candidate && s.frame > 0; }",
                        arg=before,
                        timeout=60_000,
                        polling="raf",
                    )
                    shown_s = time.perf_counter() - t0
                    if first_s is None:
                        first_s = time.perf_counter() - loaded
                    worker_s = page.evaluate("window.studio.synth.seconds")
                    rows.append((shown_s, worker_s))
                    page.wait_for_function(
                        "!window.studio.job || window.studio.job.state !== 'running'"
                    )
                browser.close()
        finally:
            server.send_signal(signal.SIGINT)
            server.wait(timeout=20)

    shown = [r[0] for r in rows]
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    if args.cold:
        print(f"cold: the page opened at once; its first animated candidate {first_s:.1f} s later")
    else:
        print(f"worker warm after {warm_s:.1f} s")
    print(f"example {args.example}, {args.rounds} rounds")
    print("| round | Synthesize to first animated candidate (s) | worker's job (s) |")
    print("|---|---|---|")
    for i, (s, w) in enumerate(rows, 1):
        print(f"| {i} | {s:.2f} | {w:.2f} |")
    print(
        f"| median | {statistics.median(shown):.2f} | {statistics.median(r[1] for r in rows):.2f} |"
    )
    print(f"| worst | {max(shown):.2f} | {max(r[1] for r in rows):.2f} |")


if __name__ == "__main__":
    main()
