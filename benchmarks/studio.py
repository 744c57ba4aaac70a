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

``--live`` times the live loop instead, on each bundled one-body example (or the
``--example`` named): a key pose's handle is dragged with the mouse, paused on the way
for longer than the page's debounce (so that a quick run starts mid-drag and the release
cancels it), and released; the time runs from the release until the page shows a
candidate of the design as released. Each round drags the next pose 4 mm and the one
after drags it back.

    .venv/bin/python benchmarks/studio.py --live --rounds 6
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

from playwright.sync_api import Page, sync_playwright

CHROMIUM = "/usr/bin/chromium"
ROOT = Path(__file__).resolve().parents[1]
ONE_BODY = ("garbage-truck", "bulldozer", "folding-table", "sofa-bed")
LIVE_TARGET_S = 1.5


def _session(url: str, token: str) -> dict[str, object]:
    request = urllib.request.Request(
        url + "api/session", headers={"Authorization": f"token {token}"}
    )
    with urllib.request.urlopen(request, timeout=10) as answer:
        session: dict[str, object] = json.load(answer)
        return session


def _open_example(page: Page, name: str) -> None:
    page.select_option("[data-testid=example]", name)
    page.wait_for_function(
        "name => window.studio && window.studio.design && "
        "window.studio.design.name === name && window.studio.check.state === 'ok'",
        arg=name,
    )


def _live_rounds(page: Page, example: str, rounds: int) -> list[tuple[float, float, float]]:
    """(release to candidate through Playwright, the same by the page's own clock, the
    worker's job) in seconds, for each drag of ``example``'s key poses."""
    _open_example(page, example)
    page.click("[data-testid='item-moving_bodies[0]']")
    n_poses = page.evaluate("window.studio.design.moving_bodies[0].poses.length")
    rows = []
    for r in range(rounds):
        pose = 1 + (r // 2) % (n_poses - 1)
        sign = 1 if r % 2 == 0 else -1
        handle = page.evaluate(f"window.studio.poseHandles(0, {pose}).position")
        scale = page.evaluate("window.studio.scale")  # px per mm
        x, y = handle["x"], handle["y"]
        dx = sign * 4.0 * scale
        page.mouse.move(x, y)
        page.mouse.down()
        page.mouse.move(x + dx / 2, y, steps=6)
        page.wait_for_timeout(400)  # past the debounce: a quick run starts mid-drag
        page.mouse.move(x + dx, y, steps=6)
        t0 = time.perf_counter()
        page.mouse.up()
        page.wait_for_function(
            "() => { const s = window.studio, l = s.live; return l.shown !== null && "
            "l.shown > l.released && !s.stale && s.candidate !== null; }",
            timeout=60_000,
            polling="raf",
        )
        shown_s = time.perf_counter() - t0
        live = page.evaluate("window.studio.live")
        worker_s = page.evaluate("window.studio.synth.seconds")
        rows.append((shown_s, (live["shown"] - live["released"]) / 1000, worker_s))
    return rows


def _print_live(results: dict[str, list[tuple[float, float, float]]]) -> None:
    print(
        "| example | round | release to candidate (s) | by the page's clock (s) "
        "| worker's job (s) |"
    )
    print("|---|---|---|---|---|")
    for example, rows in results.items():
        for i, (shown, page_s, worker) in enumerate(rows, 1):
            print(f"| {example} | {i} | {shown:.2f} | {page_s:.2f} | {worker:.2f} |")
        shown_all = [r[0] for r in rows]
        print(
            f"| {example} | median | {statistics.median(shown_all):.2f} | "
            f"{statistics.median(r[1] for r in rows):.2f} | "
            f"{statistics.median(r[2] for r in rows):.2f} |"
        )
        print(f"| {example} | worst | {max(shown_all):.2f} | | |")
    worst = max(r[0] for rows in results.values() for r in rows)
    met = "met" if worst <= LIVE_TARGET_S else "NOT met"
    print(f"target: every release within {LIVE_TARGET_S} s: {met} (worst {worst:.2f} s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", help="default: garbage-truck; with --live, every one-body")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--cold", action="store_true", help="do not wait for the worker")
    parser.add_argument("--live", action="store_true", help="time the live loop's drags")
    parser.add_argument("--linkwright", help="the linkwright command (default: this checkout's)")
    args = parser.parse_args()
    default = ONE_BODY if args.live else ("garbage-truck",)
    examples = [args.example] if args.example else list(default)
    live: dict[str, list[tuple[float, float, float]]] = {}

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
                for example in examples if args.live else []:
                    live[example] = _live_rounds(page, example, args.rounds)
                if not args.live:
                    _open_example(page, examples[0])
                for _ in range(0 if args.live else args.rounds):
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

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    if args.live:
        print(f"worker warm after {warm_s:.1f} s; {args.rounds} drags of each example")
        _print_live(live)
        return
    shown = [r[0] for r in rows]
    if args.cold:
        print(f"cold: the page opened at once; its first animated candidate {first_s:.1f} s later")
    else:
        print(f"worker warm after {warm_s:.1f} s")
    print(f"example {examples[0]}, {args.rounds} rounds")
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
