"""Latency of a joint drag in the studio: how soon the edited linkage is re-simulated.

Starts `linkwright studio` on a copy of each bundled example's folder (its linkage.json is
the candidate shown) and times, per example:

- ``http``: POST /api/linkage/evaluate of the linkage with one joint moved 1 mm (every
  other round, the next joint), from the request to the answer: the server's share;
- ``release``: in Debian's Chromium with Playwright, a joint's handle dragged 3 mm with the
  mouse (a drag starts past 3 px) and released, each round back again and on to the next
  joint, from the release until the page shows the evaluation of the joint where it was
  released (Playwright polls the page each animation frame, so this is the page's time to
  within one frame). Whatever the verdict: a linkage that no longer moves is answered
  too.

    .venv/bin/python benchmarks/studio_edit.py --rounds 20
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.linkwright.studio import Studio, start_studio, stop_studio  # noqa: E402

EXAMPLES = ("garbage-truck", "bulldozer", "wall-bed", "sofa-bed", "folding-table")
CHROMIUM = "/usr/bin/chromium"


def _http(
    studio: Studio, design: dict[str, Any], linkage: dict[str, Any], rounds: int
) -> list[float]:
    names = list(linkage["joints"])
    times = []
    for r in range(rounds):
        moved = {k: v for k, v in linkage.items() if k not in ("pose_angles_deg", "achieved_poses")}
        moved = json.loads(json.dumps(moved))
        joint = names[(r // 2) % len(names)]
        moved["joints"][joint]["xy"][0] += 1.0 if r % 2 == 0 else 0.0
        slider = moved.get("slider")
        if slider and slider["joint"] == joint:  # its guide passes through it, as on the page
            slider["origin"] = moved["joints"][joint]["xy"]
        start = time.perf_counter()
        status, answer = studio.call(
            "POST", "/api/linkage/evaluate", {"design": design, "linkage": moved}
        )
        times.append(time.perf_counter() - start)
        assert status == 200, answer
    return times


def _release(studio: Studio, rounds: int) -> list[float]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox"], headless=True
        )
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.goto(studio.printed)
        page.wait_for_function("window.studio && window.studio.candidate !== null")
        names = list(page.evaluate("Object.keys(window.studio.candidate.linkage.joints)"))
        scale = page.evaluate("window.studio.scale")
        times = []
        for r in range(rounds):
            joint = names[(r // 2) % len(names)]
            handle = page.evaluate("(j) => window.studio.jointHandle(j)", joint)
            step = (3.0 if r % 2 == 0 else -3.0) * scale
            page.mouse.move(handle["x"], handle["y"])
            page.mouse.down()
            page.mouse.move(handle["x"] + step / 2, handle["y"], steps=2)
            page.mouse.move(handle["x"] + step, handle["y"], steps=2)
            start = time.perf_counter()
            page.mouse.up()
            page.wait_for_function(
                """(j) => {
                  const edit = window.studio.edit;
                  if (!edit || !edit.answer || edit.pending) return false;
                  const [x, y] = edit.linkage.joints[j].xy;
                  const [ax, ay] = edit.answer.linkage.joints[j].xy;
                  return Math.abs(x - ax) < 1e-3 && Math.abs(y - ay) < 1e-3;
                }""",
                arg=joint,
                polling="raf",
            )
            times.append(time.perf_counter() - start)
        browser.close()
    return times


def _summary(times: list[float]) -> str:
    ms = sorted(1000 * t for t in times)
    p90 = ms[min(len(ms) - 1, round(0.9 * (len(ms) - 1)))]
    return f"median {statistics.median(ms):.0f} ms, p90 {p90:.0f} ms, max {ms[-1]:.0f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--example", action="append", choices=EXAMPLES)
    args = parser.parse_args()
    print(f"load {os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.example or EXAMPLES:
            folder = Path(tmp) / name
            shutil.copytree(ROOT / "examples" / name, folder)
            studio = start_studio(Path(tmp) / f"ws-{name}", str(folder))
            try:
                design = json.loads((folder / "design.json").read_text())
                linkage = json.loads((folder / "linkage.json").read_text())
                _http(studio, design, linkage, 2)  # the server loads the kernels
                http = _http(studio, design, linkage, args.rounds)
                release = _release(studio, args.rounds)
            finally:
                stop_studio(studio)
            print(f"{name}: http {_summary(http)}; release to shown {_summary(release)}")


if __name__ == "__main__":
    main()
