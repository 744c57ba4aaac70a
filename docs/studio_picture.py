"""Make docs/studio.png: the studio at 1400 x 900 px on the garbage truck, synthesized at the
page's first-answer budget, its container selected and the first candidate stopped at key
pose 3, with its traces, its crank's sweep and its dimensions.

    MUJOCO_GL=egl .venv/bin/python docs/studio_picture.py            # writes docs/studio.png
    MUJOCO_GL=egl .venv/bin/python docs/studio_picture.py -o shot.png

It starts `linkwright studio` from this checkout on a temporary workspace and drives Debian's
Chromium (/usr/bin/chromium) with Playwright, as tests/linkwright/test_studio_browser.py does.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from playwright.sync_api import sync_playwright  # noqa: E402

from tests.linkwright.studio import start_studio, stop_studio  # noqa: E402

VIEWPORT = {"width": 1400, "height": 900}
JOB_TIMEOUT_MS = 300_000  # a cold cache compiles the kernels first


def tid(name: str) -> str:
    return f'[data-testid="{name}"]'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, default=ROOT / "docs" / "studio.png")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        server = start_studio(Path(tmp) / "workspace")
        try:
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(
                    executable_path="/usr/bin/chromium", args=["--no-sandbox"], headless=True
                )
                page = browser.new_page(viewport=VIEWPORT)  # type: ignore[arg-type]
                page.goto(server.printed)
                page.wait_for_function("window.studio && window.studio.session !== null")
                page.select_option(tid("example"), "garbage-truck")
                page.wait_for_function("window.studio.design.name === 'garbage-truck'")
                page.click(tid("synthesize"))
                page.wait_for_function(
                    "window.studio.job && window.studio.job.state === 'done'",
                    timeout=JOB_TIMEOUT_MS,
                )
                page.click(tid("item-moving_bodies[0]"))
                # The right panel scrolled as a user scrolls it to see the whole list: as far
                # as keeps Synthesize's buttons at its top.
                page.eval_on_selector(
                    tid("synthesize"),
                    "(b) => { const panel = b.closest('.panel'); panel.scrollTop +="
                    " b.getBoundingClientRect().top - panel.getBoundingClientRect().top - 8; }",
                )
                # The key pose's button is clicked where it is (a click by the locator would
                # scroll the panel to it first).
                box = page.locator(tid("scrub-pose-2")).bounding_box()
                assert box is not None, "key pose 3's button under the slider is off screen"
                page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                page.mouse.move(0, VIEWPORT["height"] - 1)  # no hover on the canvas
                page.wait_for_timeout(300)
                page.screenshot(path=str(args.out))
                browser.close()
        finally:
            stop_studio(server)
    print(args.out)


if __name__ == "__main__":
    main()
