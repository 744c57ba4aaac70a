"""The studio's page (linkwright/studio/static/) in a real browser against a real
``linkwright studio``: Chromium driven by Playwright, the server a subprocess as a user
starts it. Drawing a design with the mouse and synthesizing it, bundled examples and the
original tool's .xml, cancelling, path mode, a bad file, a stage folder named on the command
line; no page may log a console error."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Browser, ConsoleMessage, Page, expect, sync_playwright

from linkwright.synthesis.grashof import loops
from linkwright.synthesis.linkage import parse_linkage
from linkwright.synthesis.path.fourbar import parse_fourbar
from tests.conftest import debian_tool
from tests.linkwright.studio import Studio, start_studio, stop_studio
from tests.synthesis.test_design_xml import BED  # the tool's bed.xml, cut down

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1600, "height": 1000}
# The page's quick budget for the tests: a few seconds of synthesis each.
SAMPLES, ITERATIONS = 2000, 5
JOB_TIMEOUT_MS = 150_000  # the first synthesis of a fresh install compiles numba kernels

pytestmark = pytest.mark.slow


# The server --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    server = start_studio(tmp_path_factory.mktemp("studio") / "workspace")
    yield server
    stopped(server)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    debian_tool(CHROMIUM, "chromium")
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox"], headless=True
        )
        yield chromium
        chromium.close()


def stopped(server: Studio) -> None:
    """Ctrl-C, as a user stops it: it must exit 130 (as every command) within 10 s."""
    status, err = stop_studio(server)
    assert status == 130, f"linkwright studio exited {status} on SIGINT: {err}"


# The page and its console ------------------------------------------------------------------------


@dataclass
class Console:
    """Console errors and warnings and uncaught exceptions of one page."""

    problems: list[str] = field(default_factory=list)
    # HTTP statuses the test provokes on purpose: the browser logs each 4xx answer to a
    # fetch as "Failed to load resource", which no script can silence.
    expected_statuses: set[int] = field(default_factory=set)

    def message(self, msg: ConsoleMessage) -> None:
        if msg.type not in ("error", "warning"):
            return
        found = re.match(
            r"Failed to load resource: the server responded with a status of (\d+)", msg.text
        )
        if found and int(found.group(1)) in self.expected_statuses:
            return
        self.problems.append(f"console {msg.type}: {msg.text} ({msg.location.get('url')})")

    def page_error(self, error: Exception) -> None:
        self.problems.append(f"page error: {error}")


@pytest.fixture
def console() -> Console:
    return Console()


@pytest.fixture
def page(browser: Browser, console: Console) -> Iterator[Page]:
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    tab = context.new_page()
    tab.on("console", console.message)
    tab.on("pageerror", console.page_error)
    tab.set_default_timeout(20_000)
    yield tab
    tab.wait_for_timeout(200)  # let late messages arrive
    context.close()
    assert console.problems == []


def tid(name: str) -> str:
    return f'[data-testid="{name}"]'


def open_studio(page: Page, server: Studio) -> None:
    """The URL it printed, as a user opens it: the token becomes the session's cookie and
    the address bar shows the clean address."""
    page.goto(server.printed)
    assert page.url == server.url
    page.wait_for_function("window.studio && window.studio.session !== null")


def to_client(page: Page, x: float, y: float) -> tuple[float, float]:
    point = page.evaluate("([x, y]) => window.studio.toClient(x, y)", [x, y])
    return point["x"], point["y"]


def path_client(page: Page, x: float, y: float) -> tuple[float, float]:
    point = page.evaluate("([x, y]) => window.studio.pathToClient(x, y)", [x, y])
    return point["x"], point["y"]


def drag(page: Page, start: tuple[float, float], end: tuple[float, float]) -> None:
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*end, steps=8)
    page.mouse.up()


def draw_rectangle(
    page: Page, kind: str, corner: tuple[float, float], other: tuple[float, float]
) -> None:
    page.click(tid(f"kind-{kind}"))  # picks the rectangle tool too
    drag(page, to_client(page, *corner), to_client(page, *other))


def studio_value(page: Page, expression: str) -> Any:
    return page.evaluate(f"JSON.parse(JSON.stringify(window.studio.{expression}))")


def set_budget(page: Page, samples: int = SAMPLES, iterations: int = ITERATIONS) -> None:
    page.fill(tid("samples"), str(samples))
    page.fill(tid("iterations"), str(iterations))
    page.press(tid("iterations"), "Tab")


def synthesize(page: Page) -> dict[str, Any]:
    """Click Synthesize and wait for the job's end; the selected candidate."""
    before = studio_value(page, "job") or {}
    page.click(tid("synthesize"))
    page.wait_for_function(
        "(id) => window.studio.job && window.studio.job.id !== id"
        " && window.studio.job.state !== 'running'",
        arg=before.get("id"),
        timeout=JOB_TIMEOUT_MS,
    )
    job = studio_value(page, "job")
    assert job["state"] == "done", page.inner_text(tid("job-status"))
    expect(page.locator(tid("candidate-0"))).to_be_visible()
    candidate = studio_value(page, "candidate")
    assert candidate is not None
    return candidate


def assert_animates(page: Page, canvas: str = "canvas") -> None:
    """Two screenshots of the canvas some time apart differ: the linkage moves."""
    first = page.locator(tid(canvas)).screenshot()
    page.wait_for_timeout(600)
    second = page.locator(tid(canvas)).screenshot()
    assert first != second


# Drawing a design from scratch -------------------------------------------------------------------

# A Grashof four-bar's coupler (ground pivots (0, 0) and (100, 0), crank 30 mm) carries a
# 60 x 20 mm plate; its key poses are read off the linkage at 0, 60 and 120 deg of crank
# (tests/conftest.py's four_bar_problem), its frame at the plate's centre, rounded to 0.1.
PLATE_POSES = [(48.0, 34.0, 0.0), (18.7, 36.1, -2.8), (-1.0, 16.6, 5.8)]


def test_draw_a_design_with_the_mouse_synthesize_it_and_trade_weights(
    page: Page, studio: Studio
) -> None:
    open_studio(page, studio)
    canvas = page.locator(tid("canvas"))
    box = canvas.bounding_box()
    assert box is not None
    # Zoom out a little around the centre (the wheel), so that the floor fits.
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.wheel(0, 150)
    page.wait_for_timeout(100)

    draw_rectangle(page, "fixed", (-50, -40), (200, -20))
    draw_rectangle(page, "moving", (18, 24), (78, 44))
    draw_rectangle(page, "region", (-20, -10), (150, 120))
    design = studio_value(page, "design")
    assert design["fixed_bodies"][0]["polygon"] == [[-50, -40], [200, -40], [200, -20], [-50, -20]]
    body = design["moving_bodies"][0]
    assert body["poses"] == [{"x": 48, "y": 34, "theta_deg": 0}]  # the frame at its centre
    assert body["polygon"] == [[-30, -10], [30, -10], [30, 10], [-30, 10]]
    assert body["linkage_region"] == [[-20, -10], [150, -10], [150, 120], [-20, 120]]

    # Key poses: the second dragged by its handle, the third turned by its rotation handle,
    # then both typed exactly.
    page.click(tid("tool-select"))
    page.click(tid("item-moving_bodies[0]"))
    page.click(tid("add-pose"))
    handles = page.evaluate("window.studio.poseHandles(0, 1)")
    drag(page, (handles["position"]["x"], handles["position"]["y"]), to_client(page, 19, 36))
    second = studio_value(page, "design.moving_bodies[0].poses[1]")
    assert (second["x"], second["y"]) == (19, 36)  # on the 1 mm snap grid
    page.click(tid("add-pose"))
    pose = studio_value(page, "design.moving_bodies[0].poses[2]")
    handles = page.evaluate("window.studio.poseHandles(0, 2)")
    origin = to_client(page, pose["x"], pose["y"])
    arm = (handles["rotation"]["x"] - origin[0], handles["rotation"]["y"] - origin[1])
    turn = math.radians(-30)  # screen y points down: -30 deg on screen is +30 in the world
    cos, sin = math.cos(turn), math.sin(turn)
    target = (origin[0] + cos * arm[0] - sin * arm[1], origin[1] + sin * arm[0] + cos * arm[1])
    drag(page, (handles["rotation"]["x"], handles["rotation"]["y"]), target)
    assert studio_value(page, "design.moving_bodies[0].poses[2].theta_deg") == pytest.approx(
        30, abs=1
    )
    for i, (x, y, theta) in enumerate(PLATE_POSES[1:], start=1):
        for key, value in (("x", x), ("y", y), ("theta", theta)):
            page.fill(tid(f"pose-{i}-{key}"), str(value))
            page.press(tid(f"pose-{i}-{key}"), "Tab")
    poses = studio_value(page, "design.moving_bodies[0].poses")
    assert [(p["x"], p["y"], p["theta_deg"]) for p in poses] == PLATE_POSES
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok", timeout=10_000)

    # Undo takes the last typed number back, redo restores it.
    page.click(tid("undo"))
    assert studio_value(page, "design.moving_bodies[0].poses[2].theta_deg") != 5.8
    page.keyboard.press("Control+Shift+Z")
    assert studio_value(page, "design.moving_bodies[0].poses[2].theta_deg") == 5.8

    set_budget(page)
    first = synthesize(page)
    assert first["index"] == 0 and first["motion"]["crank_deg"]
    assert_animates(page)

    # Accuracy only (Fig. 11a): another linkage.
    page.click(tid("preset-accuracy"))
    assert studio_value(page, "params.weights") == {
        "accuracy": 1,
        "smoothness": 0,
        "location": 0,
        "size": 0,
    }
    second_answer = synthesize(page)
    assert second_answer["linkage"]["joints"] != first["linkage"]["joints"]
    assert studio_value(page, "synth.design.weights")["size"] == 0


# Bundled examples, the original tool's .xml ------------------------------------------------------


def test_open_a_bundled_example_and_an_original_xml(page: Page, studio: Studio) -> None:
    open_studio(page, studio)
    page.select_option(tid("example"), "garbage-truck")
    page.wait_for_function("window.studio.design.name === 'garbage-truck'")
    design = studio_value(page, "design")
    assert [b["name"] for b in design["moving_bodies"]] == ["container"]
    assert len(design["moving_bodies"][0]["poses"]) == 4
    expect(page.locator(tid("item-fixed_bodies[0]"))).to_contain_text("truck")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    assert studio_value(page, "params.mechanism") == "multibar"

    # Pan with the middle button: the world moves with the mouse.
    origin = to_client(page, 0, 0)
    page.mouse.move(origin[0] + 300, origin[1] - 100)
    page.mouse.down(button="middle")
    page.mouse.move(origin[0] + 340, origin[1] - 70, steps=4)
    page.mouse.up(button="middle")
    moved = to_client(page, 0, 0)
    assert (moved[0] - origin[0], moved[1] - origin[1]) == (pytest.approx(40), pytest.approx(30))

    # An avoid region with the polygon tool: clicked vertices, a double-click closes it.
    page.click(tid("kind-avoid"))
    page.click(tid("tool-polygon"))
    triangle = [(20, 150), (60, 150), (40, 180)]
    for x, y in triangle:
        page.mouse.click(*to_client(page, x, y))
    page.mouse.dblclick(*to_client(page, *triangle[-1]))
    assert studio_value(page, "design.avoid_regions") == [[list(p) for p in triangle]]
    # Selected with the select tool and deleted with the Delete key; undo, redo.
    page.click(tid("tool-select"))
    page.mouse.click(*to_client(page, 40, 160))
    assert studio_value(page, "selection.item") == "avoid_regions[0]"
    page.keyboard.press("Delete")
    assert studio_value(page, "design.avoid_regions") == []
    page.keyboard.press("Control+z")
    assert len(studio_value(page, "design.avoid_regions")) == 1
    page.keyboard.press("Control+y")
    assert studio_value(page, "design.avoid_regions") == []

    # Save: a design.json download of what is drawn, with the panel's weights.
    with page.expect_download() as download:
        page.click(tid("save"))
    assert download.value.suggested_filename == "garbage-truck.json"
    saved = json.loads(Path(download.value.path()).read_text())
    assert saved["format"] == "linkwright/design@1" and saved["name"] == "garbage-truck"
    assert saved["moving_bodies"] == studio_value(page, "design.moving_bodies")
    assert saved["weights"] == studio_value(page, "params.weights")

    page.set_input_files(
        tid("open-xml"),
        files=[{"name": "bed.xml", "mimeType": "text/xml", "buffer": BED.encode()}],
    )
    page.wait_for_function("window.studio.design.name !== 'garbage-truck'")
    design = studio_value(page, "design")
    assert design["name"] == "bed"  # as `linkwright import bed.xml` names it
    with page.expect_download() as download:
        page.click(tid("save"))
    assert download.value.suggested_filename == "bed.json"
    assert len(design["fixed_bodies"]) == 1
    assert len(design["moving_bodies"]) == 1
    assert len(design["moving_bodies"][0]["poses"]) == 3
    # 1 unit = 10 mm: the slab is 300 mm wide, the board's first pose at (305, 50).
    xs = [p[0] for p in design["fixed_bodies"][0]["polygon"]]
    assert max(xs) - min(xs) == pytest.approx(300)
    first = design["moving_bodies"][0]["poses"][0]
    assert (first["x"], first["y"]) == (pytest.approx(305), pytest.approx(50))
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    # The sketch draws it: the canvas is no longer what the example was.
    page.click(tid("item-moving_bodies[0]"))
    expect(page.locator(tid("pose-row-2"))).to_be_visible()
    # Undo goes back to the example.
    page.click(tid("undo"))
    assert studio_value(page, "design.name") == "garbage-truck"


# Cancelling --------------------------------------------------------------------------------------


def test_cancel_a_running_synthesis_then_synthesize_again(
    page: Page, studio: Studio, console: Console
) -> None:
    open_studio(page, studio)
    page.select_option(tid("example"), "garbage-truck")
    page.wait_for_function("window.studio.design.name === 'garbage-truck'")
    set_budget(page, samples=3_000_000, iterations=20)
    page.click(tid("synthesize"))
    page.wait_for_function(
        "window.studio.job && window.studio.job.state === 'running' && window.studio.job.progress",
        timeout=JOB_TIMEOUT_MS,
    )
    expect(page.locator(tid("progress"))).to_be_visible()
    expect(page.locator(tid("progress-samples"))).not_to_have_text("–")
    running = studio_value(page, "job.id")

    # A second tab cannot start another job meanwhile: the 409 is shown with its message.
    console.expected_statuses.add(409)
    other = page.context.new_page()
    other.on("console", console.message)
    other.on("pageerror", console.page_error)
    open_studio(other, studio)
    other.select_option(tid("example"), "wall-bed")
    other.wait_for_function("window.studio.design.name === 'wall-bed'")
    other.click(tid("synthesize"))
    expect(other.locator(tid("error"))).to_contain_text(running)
    other.close()

    expect(page.locator(tid("cancel"))).to_be_enabled()
    page.click(tid("cancel"))
    page.wait_for_function("window.studio.job.state === 'cancelled'")
    expect(page.locator(tid("job-status"))).to_contain_text("cancelled")
    expect(page.locator(tid("synthesize"))).to_be_enabled()
    assert studio_value(page, "candidate") is None

    set_budget(page)
    candidate = synthesize(page)
    assert candidate["topology"]


# Path mode ---------------------------------------------------------------------------------------


def test_path_mode_finds_a_four_bar_for_a_bundled_curve(page: Page, studio: Studio) -> None:
    open_studio(page, studio)
    page.click(tid("mode-path"))
    expect(page.locator(tid("path-canvas"))).to_be_visible()
    expect(page.locator(tid("canvas"))).to_be_hidden()
    # An SVG's closed path becomes the target, fitted with 12 control points.
    page.set_input_files(tid("path-open-svg"), str(ROOT / "examples" / "curves" / "drop.svg"))
    page.wait_for_function("window.studio.path.points.length === 12")
    drop = studio_value(page, "path.points")
    page.select_option(tid("path-example"), "kidney")
    # loadCurve sets the name and the points in one go. (Comparing JSON.stringify of the
    # points with Python's json.dumps, as this wait did, always differs: the spacing.)
    page.wait_for_function("window.studio.path.curve.name === 'kidney'")
    assert studio_value(page, "path.points") != drop
    page.wait_for_function("window.studio.path.points.length === 12")
    curve = studio_value(page, "path.curve")
    assert curve["format"] == "linkwright/curve@1" and curve["closed"] is True
    assert len(curve["points"]) == 120

    # Edit it: a click on empty space adds a control point, a right-click removes it.
    pts = studio_value(page, "path.points")
    above = (sum(p[0] for p in pts) / len(pts), max(p[1] for p in pts) + 8)
    page.mouse.click(*path_client(page, *above))
    assert len(studio_value(page, "path.points")) == 13
    page.mouse.click(*path_client(page, *above), button="right")
    assert len(studio_value(page, "path.points")) == 12

    page.fill(tid("path-time"), "3")
    page.select_option(tid("path-method"), "auto")  # local, then the SCIP portfolio
    page.click(tid("path-run"))
    page.wait_for_function(
        "window.studio.job && window.studio.job.kind === 'path'"
        " && window.studio.job.state !== 'running'",
        timeout=JOB_TIMEOUT_MS,
    )
    assert studio_value(page, "job.state") == "done", page.inner_text(tid("path-status"))
    expect(page.locator(tid("path-q"))).to_have_text(re.compile(r"^\d+\.\d+$"))
    result = studio_value(page, "path.result")
    assert float(page.inner_text(tid("path-q"))) == pytest.approx(result["Q"], abs=1e-3)
    assert len(result["frames"]["C"]) > 1
    # Its Grashof type and transmission angle, as the library reads the four-bar.
    (loop,) = loops(parse_fourbar(result["fourbar"], "fourbar").to_linkage())
    expect(page.locator(tid("path-grashof"))).to_contain_text(loop.text)
    turn = result["dimensions"]["transmission_deg"]
    expect(page.locator(tid("path-transmission"))).to_contain_text(
        f"{turn['min']:.1f}° – {turn['max']:.1f}°"
    )
    assert_animates(page, "path-canvas")
    page.fill(tid("path-scrub"), "10")
    assert studio_value(page, "path.frame") == 10

    # Clear leaves nothing of the run or its curve: the name, the outcome, the best Q.
    page.click(tid("path-clear"))
    assert studio_value(page, "path.points") == []
    expect(page.locator(tid("path-name"))).to_have_value("sketch")
    for gone in ("path-result", "path-status", "path-progress"):
        expect(page.locator(tid(gone))).to_be_hidden()


def test_a_curve_with_a_task_carries_it_and_shows_each_constraints_slack(
    page: Page, studio: Studio
) -> None:
    """A curve.json with a task: the task goes with the curve to the server, whose
    answer's slacks the page lists; the targets are drawn (no console error)."""
    kidney = json.loads((ROOT / "examples" / "curves" / "kidney.json").read_text())
    kidney["task"] = {
        "targets": [{"name": "tip", "point": kidney["points"][40], "tolerance_mm": 3.0}],
        "link_mm": [2.0, 400.0],
    }
    open_studio(page, studio)
    page.click(tid("mode-path"))
    page.set_input_files(
        tid("path-open-curve"),
        files=[{"name": "k.json", "mimeType": "application/json",
                "buffer": json.dumps(kidney).encode()}],
    )  # fmt: skip
    page.wait_for_function("window.studio.path.task !== null")
    assert studio_value(page, "path.curve")["task"]["targets"][0]["name"] == "tip"
    page.fill(tid("path-time"), "3")
    page.select_option(tid("path-method"), "local")
    page.click(tid("path-run"))
    page.wait_for_function(
        "window.studio.job && window.studio.job.kind === 'path'"
        " && window.studio.job.state !== 'running'",
        timeout=JOB_TIMEOUT_MS,
    )
    result = studio_value(page, "path.result")
    assert result["task"]["met"], result["task"]
    text = page.inner_text(tid("path-task"))
    assert "task met" in text and "targets[0] ('tip'" in text and "link_mm" in text
    # A task of targets alone cannot be drawn as a curve: the page says where it runs.
    del kidney["points"], kidney["closed"]
    page.set_input_files(
        tid("path-open-curve"),
        files=[{"name": "t.json", "mimeType": "application/json",
                "buffer": json.dumps(kidney).encode()}],
    )  # fmt: skip
    expect(page.locator("body")).to_contain_text("runs from the command line")


# A bad file --------------------------------------------------------------------------------------


def test_a_bad_design_file_shows_its_error_at_its_field(
    page: Page, studio: Studio, console: Console
) -> None:
    console.expected_statuses.add(422)
    design = json.loads((ROOT / "examples" / "garbage-truck" / "design.json").read_text())
    design["moving_bodies"][0]["poses"][2]["x"] = "a"
    open_studio(page, studio)
    page.set_input_files(
        tid("open-design"),
        files=[
            {
                "name": "broken.json",
                "mimeType": "application/json",
                "buffer": json.dumps(design).encode(),
            }
        ],
    )
    error = page.locator(tid("error"))
    expect(error).to_be_visible()
    # It opened: the title says which field is wrong, not that the file could not be read.
    expect(page.locator(tid("error-title"))).to_have_text(
        "The file opened, but moving_bodies[0].poses[2].x is not valid"
    )
    expect(error).to_contain_text("moving_bodies[0].poses[2].x")
    expect(error).to_contain_text("'a'")
    where = studio_value(page, "error.where")
    assert where == {
        "field": "moving_bodies[0].poses[2].x",
        "item": "moving_bodies[0]",
        "pose": 2,
        "key": "x",
    }
    # The body is selected and the pose's input marked where the reader stopped.
    expect(page.locator(tid("pose-2-x"))).to_have_class(re.compile(r"\binvalid\b"))
    expect(page.locator(tid("pose-2-x"))).to_have_value("a")
    expect(page.locator(tid("pose-row-2"))).to_have_class(re.compile(r"\binvalid\b"))
    expect(page.locator(tid("item-moving_bodies[0]"))).to_have_class(re.compile(r"\binvalid\b"))
    # Typing a number there fixes it.
    page.fill(tid("pose-2-x"), "225.4")
    page.press(tid("pose-2-x"), "Tab")
    expect(error).to_be_hidden()
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")


def test_no_linkage_is_shown_as_an_answer(page: Page, studio: Studio) -> None:
    """A design no linkage can satisfy (a 89 deg transmission angle): status 1 is an answer."""
    design = json.loads((ROOT / "examples" / "garbage-truck" / "design.json").read_text())
    design["search"] = {"min_transmission_deg": 89}
    open_studio(page, studio)
    page.set_input_files(
        tid("open-design"),
        files=[
            {
                "name": "strict.json",
                "mimeType": "application/json",
                "buffer": json.dumps(design).encode(),
            }
        ],
    )
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    set_budget(page, samples=500)
    page.click(tid("synthesize"))
    page.wait_for_function(
        "window.studio.job && window.studio.job.state !== 'running'", timeout=JOB_TIMEOUT_MS
    )
    assert studio_value(page, "job.state") == "failed"
    status = page.locator(tid("job-status"))
    expect(status).to_have_class(re.compile(r"\bno\b"))
    expect(status).to_contain_text("no valid linkage")
    expect(page.locator(tid("error"))).to_be_hidden()  # not a crash
    expect(page.locator(tid("results"))).to_be_hidden()


# The session's token --------------------------------------------------------------------------


def test_the_page_opens_from_the_printed_url_only_and_scripts_cannot_read_its_cookie(
    page: Page, studio: Studio, console: Console
) -> None:
    """Without the token, or with another studio's, the browser shows a page that says
    where to find the URL; the printed URL sets a cookie that no script reads and no other
    site's page sends, and leaves the clean address in the address bar."""
    console.expected_statuses.add(403)  # the refused page loads, on purpose
    for url in (studio.url, f"{studio.url}?token={studio.token[::-1]}"):
        answer = page.goto(url)
        assert answer is not None and answer.status == 403, url
        expect(page.locator("body")).to_contain_text("open the URL that `linkwright studio`")
    assert page.context.cookies() == []
    open_studio(page, studio)
    assert page.evaluate("document.cookie") == ""  # HttpOnly
    assert studio.token not in page.evaluate("location.href")
    (cookie,) = page.context.cookies()
    assert cookie["name"] == f"linkwright-studio-{studio.port}"
    assert cookie["value"] == studio.token
    assert (cookie["httpOnly"], cookie["sameSite"], cookie["path"]) == (True, "Strict", "/")
    # The page's own requests carry it: the session came, and a check of a design works.
    assert studio_value(page, "session.workspace") == str(studio.workspace.resolve())
    page.select_option(tid("example"), "garbage-truck")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")


# On the command line: a design, a stage folder ---------------------------------------------------


def test_a_design_on_the_command_line_opens_in_the_sketch(page: Page, tmp_path: Path) -> None:
    xml = tmp_path / "bed.xml"
    xml.write_text(BED)
    server = start_studio(tmp_path / "workspace", str(xml))
    try:
        open_studio(page, server)
        page.wait_for_function("window.studio.design.moving_bodies.length === 1")
        assert len(studio_value(page, "design.moving_bodies[0].poses")) == 3
        expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
        expect(page.locator(tid("results"))).to_be_hidden()
    finally:
        page.goto("about:blank")  # the page stops asking this server before it goes
        stopped(server)


@pytest.fixture(scope="module")
def synth_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("folder") / "truck"
    design = ROOT / "examples" / "garbage-truck" / "design.json"
    command = ["synth", str(design), "-o", str(out), "--samples", str(SAMPLES)]
    subprocess.run(
        [sys.executable, "-m", "linkwright", *command],
        check=True,
        cwd=ROOT,
        capture_output=True,
        timeout=300,
    )
    return out


def test_a_folder_on_the_command_line_shows_its_candidate(
    page: Page, synth_folder: Path, tmp_path: Path
) -> None:
    server = start_studio(tmp_path / "workspace", str(synth_folder))
    try:
        open_studio(page, server)
        page.wait_for_function("window.studio.candidate !== null")
        assert studio_value(page, "design.name") == "garbage-truck"
        expect(page.locator(tid("candidate-0"))).to_be_visible()
        linkage = json.loads((synth_folder / "linkage.json").read_text())
        assert studio_value(page, "candidate.linkage.joints") == linkage["joints"]
        record = json.loads((synth_folder / "synthesis.json").read_text())
        size = f"links {record['mean_link_mm']:.1f} mm"
        expect(page.locator(tid("candidate-0-size"))).to_have_text(size)
        assert studio_value(page, "playing") is True
        assert_animates(page)
        # The scrub slider shows a crank angle of the motion.
        page.fill(tid("scrub"), "5")
        angle = studio_value(page, "candidate.motion.crank_deg")[5]
        expect(page.locator(tid("crank-angle"))).to_have_text(f"{angle:.1f}°")
        assert studio_value(page, "frame") == 5

        # Verify, fabricate and report the candidate from the page.
        for kind in ("verify", "fabricate", "report"):
            page.click(tid(kind))
            page.wait_for_function(
                "(kind) => window.studio.job && window.studio.job.kind === kind"
                " && window.studio.job.state !== 'running'",
                arg=kind,
                timeout=JOB_TIMEOUT_MS,
            )
            assert studio_value(page, "job.state") == "done", page.inner_text(tid("job-status"))
        outputs = studio_value(page, "outputs")
        verdict = page.locator(tid("verdict"))
        expect(verdict).to_contain_text("Passed" if outputs["verify"]["passed"] else "Failed")
        expect(page.locator(f"{tid('failures')} li")).to_have_count(
            len(outputs["verify"]["failures"])
        )
        for image in ("torque-png", "clearance-png", "animation-gif"):
            page.locator(tid(image)).scroll_into_view_if_needed()
            page.wait_for_function(
                "(id) => { const i = document.querySelector(`[data-testid='${id}']`);"
                " return i && i.complete && i.naturalWidth > 0; }",
                arg=image,
            )
        parts = outputs["fabricate"]["parts"]
        assert parts
        expect(page.locator(f"{tid('parts')} > li")).to_have_count(len(parts))
        stl = page.locator(tid("part-stl-0")).get_attribute("href")
        assert stl is not None and page.request.get(server.url + stl.lstrip("/")).ok
        expect(page.locator(tid("assembly-3mf"))).to_be_visible()
        report = page.locator(tid("report-link"))
        expect(report).to_have_attribute("target", "_blank")
        href = report.get_attribute("href")
        assert href is not None
        answer = page.request.get(server.url + href.lstrip("/"))
        assert answer.ok and "<html" in answer.text().lower()
    finally:
        page.goto("about:blank")  # the page stops asking this server before it goes
        stopped(server)


def test_a_folder_of_a_bare_linkage_shows_no_figure_it_has_not(
    page: Page, synth_folder: Path, tmp_path: Path
) -> None:
    # A design and a linkage alone: no synthesis.json, so no cost and no mean link; the
    # card says so ("–") where a missing number read as 0 once showed "links 0.0 mm".
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("design.json", "linkage.json"):
        shutil.copy(synth_folder / name, bare / name)
    server = start_studio(tmp_path / "workspace", str(bare))
    try:
        open_studio(page, server)
        page.wait_for_function("window.studio.candidate !== null")
        assert studio_value(page, "candidate.mean_link_mm") is None
        expect(page.locator(tid("candidate-0-size"))).to_have_text("links – mm")
        expect(page.locator(tid("candidate-0-cost"))).to_have_text("–")
    finally:
        page.goto("about:blank")
        stopped(server)


# Truth on screen: stale results, synth's own check, the region warning ---------------------------


def open_truck(page: Page, server: Studio) -> None:
    open_studio(page, server)
    page.select_option(tid("example"), "garbage-truck")
    page.wait_for_function("window.studio.design.name === 'garbage-truck'")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")


def set_pose(page: Page, i: int, key: str, value: float) -> None:
    page.fill(tid(f"pose-{i}-{key}"), str(value))
    page.press(tid(f"pose-{i}-{key}"), "Tab")


def expect_fresh(page: Page, fresh: bool) -> None:
    """The results, and the verify and fabricate buttons on them, as fresh or out of date."""
    for card in ("results", "build"):
        expect(page.locator(tid(card))).to_have_attribute("data-stale", str(not fresh).lower())
    for note in ("stale", "build-stale", "synth-stale"):
        expect(page.locator(tid(note))).to_be_visible(visible=not fresh)
    for button in ("verify", "fabricate"):
        if fresh:
            expect(page.locator(tid(button))).to_be_enabled()
        else:
            expect(page.locator(tid(button))).to_be_disabled()
    assert studio_value(page, "stale") is not fresh


def test_an_edit_after_synthesis_marks_the_results_out_of_date_and_undo_makes_them_fresh(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    set_budget(page)
    synthesize(page)
    expect_fresh(page, True)
    page.click(tid("verify"))
    page.wait_for_function(
        "window.studio.job.kind === 'verify' && window.studio.job.state !== 'running'",
        timeout=JOB_TIMEOUT_MS,
    )
    expect(page.locator(tid("verify-result"))).to_be_visible()

    # The steps: Edit poses, pose 2 y = 90 (it was 76).
    page.click(tid("item-moving_bodies[0]"))
    # Live (one body): the pose handles and inputs stay on the candidate, no Edit poses.
    expect(page.locator(tid("edit-poses"))).to_have_count(0)
    set_pose(page, 1, "y", 90)
    assert studio_value(page, "design.moving_bodies[0].poses[1].y") == 90
    expect_fresh(page, False)
    expect(page.locator(tid("stale"))).to_contain_text("Out of date")
    expect(page.locator(tid("stale"))).to_contain_text(studio_value(page, "synth.run"))
    # The verify result on screen is the old candidate's, and says so.
    expect(page.locator(tid("build-stale"))).to_contain_text("results below are out of date")
    expect(page.locator(tid("verify-result"))).to_be_visible()
    # Undo back to the design it was synthesized from: fresh again; redo: stale again.
    page.click(tid("undo"))
    assert studio_value(page, "design.moving_bodies[0].poses[1].y") == 76
    expect_fresh(page, True)
    page.click(tid("redo"))
    expect_fresh(page, False)
    page.click(tid("undo"))
    expect_fresh(page, True)

    # A search setting is part of the design synth was given: a weight, the samples.
    page.fill(tid("weight-size"), "3")
    page.press(tid("weight-size"), "Tab")
    expect_fresh(page, False)
    page.fill(tid("weight-size"), "1")
    page.press(tid("weight-size"), "Tab")
    expect_fresh(page, True)
    page.fill(tid("samples"), str(SAMPLES + 1))
    page.press(tid("samples"), "Tab")
    expect_fresh(page, False)

    # Synthesized again, the new results are fresh.
    synthesize(page)
    expect_fresh(page, True)
    # Renaming the design changes no answer: nothing goes stale.
    page.fill(tid("design-name"), "renamed")
    page.press(tid("design-name"), "Tab")
    assert studio_value(page, "design.name") == "renamed"
    expect_fresh(page, True)


def test_a_pose_overlapping_the_fixed_body_is_invalid_with_synths_own_message(
    page: Page, studio: Studio, console: Console
) -> None:
    from linkwright.synthesis.design import parse_design
    from linkwright.synthesis.errors import InputError
    from linkwright.synthesis.stack import FabParams
    from linkwright.synthesis.synth.run import check_pose_gaps

    console.expected_statuses.add(422)
    open_truck(page, studio)
    page.click(tid("item-moving_bodies[0]"))
    # Pose 2 moved 28 mm towards the truck: the container's corner is inside its cab.
    set_pose(page, 1, "x", 240)
    check = page.locator(tid("check-status"))
    expect(check).to_have_attribute("data-state", "bad")
    design = studio_value(page, "design")
    with pytest.raises(InputError) as refused:
        check_pose_gaps(parse_design(design, "design"), FabParams().snapped().gap_mm)
    assert "overlaps truck" in str(refused.value)
    expect(check).to_contain_text(str(refused.value))
    expect(page.locator(tid("error"))).to_contain_text("overlaps truck")
    expect(page.locator(tid("pose-row-1"))).to_have_class(re.compile(r"\binvalid\b"))
    # Synthesize refuses it as the check did, before any job runs.
    page.click(tid("synthesize"))
    expect(page.locator(tid("job-status"))).to_contain_text("overlaps truck")
    assert studio_value(page, "job") is None
    # Back where it was, it checks.
    set_pose(page, 1, "x", 268)
    expect(check).to_have_attribute("data-state", "ok")


def test_a_linkage_region_far_from_the_answer_is_a_warning_on_the_candidate(
    page: Page, studio: Studio
) -> None:
    design = json.loads((ROOT / "examples" / "garbage-truck" / "design.json").read_text())
    # The region: a 5 x 5 mm square at (-500, -500), half a metre from the truck.
    far = [[-500, -500], [-495, -500], [-495, -495], [-500, -495]]
    design["moving_bodies"][0]["linkage_region"] = far
    open_studio(page, studio)
    page.set_input_files(
        tid("open-design"),
        files=[{"name": "far.json", "mimeType": "application/json",
                "buffer": json.dumps(design).encode()}],
    )  # fmt: skip
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    set_budget(page)
    candidate = synthesize(page)
    outside = candidate["outside_regions"]
    assert outside["largest_mm"] > 400  # its pivots are at the truck
    warning = page.locator(tid("candidate-0-outside"))
    expect(warning).to_be_visible()
    kind = "fixed pivot" if outside["ground"] else "moving joint"
    expect(warning).to_contain_text(
        f"{kind} {outside['joint']} is {outside['largest_mm']:.0f} mm outside container's region"
    )
    # The synthesis.json written in the candidate's folder says the same.
    record = json.loads((studio.workspace / candidate["folder"] / "synthesis.json").read_text())
    assert record["outside_regions"] == outside
    # The region's hint says what the region is.
    page.click(tid("item-moving_bodies[0].linkage_region"))
    hint = page.locator(tid("selection-body"))
    expect(hint).to_contain_text("sampled in this polygon")
    expect(hint).to_contain_text("may still leave it")
    expect(hint).not_to_contain_text("placed inside this polygon")


def test_a_region_around_the_answer_gives_no_warning(page: Page, studio: Studio) -> None:
    open_truck(page, studio)
    set_budget(page)
    candidate = synthesize(page)
    assert candidate["outside_regions"]["joint"] is None, candidate["outside_regions"]
    expect(page.locator(tid("candidate-0"))).to_be_visible()
    expect(page.locator(tid("candidate-0-outside"))).to_have_count(0)


# Live synthesis: the candidate follows a drag ---------------------------------------------------


def wait_for_live_answer(page: Page) -> dict[str, Any]:
    """The live run's answer to the design as it is now: the synth result shown."""
    page.wait_for_function(
        "() => { const s = window.studio, l = s.live; return l.shown !== null"
        " && l.shown > l.released && !s.stale && s.candidate !== null; }",
        timeout=JOB_TIMEOUT_MS,
    )
    synth: dict[str, Any] = studio_value(page, "synth")
    return synth


def test_live_dragging_a_pose_handle_resynthesizes_and_cancels_the_run_before(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    # One moving body: Live is on, and says it is a quick run.
    expect(page.locator(tid("live"))).to_be_checked()
    budget = studio_value(page, "session.live")
    expect(page.locator(tid("live-budget"))).to_contain_text(
        f"quick run ({budget['samples']:,} samples, {budget['iterations']} iterations)"
    )
    page.click(tid("item-moving_bodies[0]"))
    pose = studio_value(page, "design.moving_bodies[0].poses[1]")

    # A live job of a big budget runs (as if from an earlier drag): the drag's own replace it.
    big = {"kind": "synth", "live": True, "design": studio_value(page, "design"),
           "samples": 2_000_000}  # fmt: skip
    status, answer = studio.call("POST", "/api/jobs", big)
    assert status == 202
    handle = page.evaluate("window.studio.poseHandles(0, 1)")["position"]
    target = to_client(page, pose["x"] + 6, pose["y"] - 4)
    # Resting halfway for longer than the debounce: a quick run starts mid-drag.
    start = (handle["x"], handle["y"])
    middle = ((start[0] + target[0]) / 2, (start[1] + target[1]) / 2)
    page.mouse.move(*start)
    page.mouse.down()
    page.mouse.move(*middle, steps=6)
    page.wait_for_function("window.studio.job && window.studio.job.live", timeout=10_000)
    mid_drag = studio_value(page, "job.id")
    page.mouse.move(*target, steps=6)
    page.mouse.up()
    synth = wait_for_live_answer(page)

    dragged = studio_value(page, "design.moving_bodies[0].poses[1]")
    assert (dragged["x"], dragged["y"]) == (pose["x"] + 6, pose["y"] - 4)
    assert synth["live"] and re.fullmatch(r"live-\d+", synth["run"])
    # The answer is for the design as released: its pose is the dragged one.
    assert synth["design"]["moving_bodies"][0]["poses"][1] == dragged
    assert len(synth["candidates"]) == budget["candidates"]
    final = studio_value(page, "job.id")
    assert final != mid_drag
    # Each request cancelled the one before: the big job, then the mid-drag one (unless
    # it was done before the release came).
    for job in (answer["job"], mid_drag):
        status, state = studio.call("GET", f"/api/jobs/{job}")
        assert state["state"] in (("cancelled",) if job == answer["job"] else ("cancelled", "done"))
    expect(page.locator(tid("quick-note"))).to_contain_text("quick run")
    expect(page.locator(tid("quick-note"))).to_contain_text("Synthesize runs the full budget")
    expect_fresh(page, True)
    assert studio_value(page, "playing") is True
    assert_animates(page)

    # The pose handles stay on the candidate: a second drag, straight, follows too.
    handle = page.evaluate("window.studio.poseHandles(0, 1)")["position"]
    drag(page, (handle["x"], handle["y"]), to_client(page, dragged["x"] - 6, dragged["y"] + 4))
    synth = wait_for_live_answer(page)
    assert synth["design"]["moving_bodies"][0]["poses"][1] == pose

    # A full-budget run is one click away, while a live one runs too.
    set_budget(page)
    candidate = synthesize(page)
    assert studio_value(page, "job.live") is False
    assert not studio_value(page, "synth").get("live")
    expect(page.locator(tid("quick-note"))).to_be_hidden()
    assert candidate["index"] == 0


def test_live_dragging_a_region_corner_resynthesizes_and_live_off_only_marks_stale(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    page.click(tid("item-moving_bodies[0].linkage_region"))
    region = studio_value(page, "design.moving_bodies[0].linkage_region")
    corner = max(region, key=lambda p: p[0] + p[1])  # the upper right
    index = region.index(corner)
    drag(page, to_client(page, *corner), to_client(page, corner[0] + 10, corner[1] + 10))
    synth = wait_for_live_answer(page)
    moved = synth["design"]["moving_bodies"][0]["linkage_region"][index]
    assert moved == [corner[0] + 10, corner[1] + 10]

    # Live off: a drag only marks the results out of date.
    page.click(tid("live"))
    expect(page.locator(tid("live"))).not_to_be_checked()
    job = studio_value(page, "job.id")
    drag(page, to_client(page, *moved), to_client(page, *corner))
    page.wait_for_timeout(800)  # past the debounce: no job
    assert studio_value(page, "job.id") == job
    expect_fresh(page, False)
    # And the candidate hides the pose handles again, until Edit poses.
    page.click(tid("item-moving_bodies[0]"))
    expect(page.locator(tid("edit-poses"))).to_be_visible()
    # On again, a typed value is an edit like any: marked, not re-synthesized.
    page.click(tid("live"))
    page.click(tid("item-moving_bodies[0]"))
    set_pose(page, 1, "y", 80)
    page.wait_for_timeout(800)
    assert studio_value(page, "job.id") == job
    expect_fresh(page, False)


def test_live_is_off_by_default_for_more_than_one_body(page: Page, studio: Studio) -> None:
    open_studio(page, studio)
    page.select_option(tid("example"), "wall-bed")
    page.wait_for_function("window.studio.design.name === 'wall-bed'")
    expect(page.locator(tid("live"))).not_to_be_checked()
    assert studio_value(page, "live.on") is False


# Reading the answer: dimensions, traces, the key poses on the slider, the crank ----------------


def canvas_pixels(page: Page, x: float, y: float, radius: int) -> list[tuple[int, int, int]]:
    """The page's pixels (r, g, b) within ``radius`` px of the page point (x, y)."""
    from io import BytesIO

    from PIL import Image

    png = page.screenshot(clip={"x": x - radius, "y": y - radius,
                                "width": 2 * radius, "height": 2 * radius})  # fmt: skip
    image = Image.open(BytesIO(png)).convert("RGB")
    return [image.getpixel((i, j)) for i in range(image.width) for j in range(image.height)]


def near(colour: tuple[int, int, int], hex_colour: str, tolerance: int = 40) -> bool:
    want = [int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]
    return all(abs(a - b) <= tolerance for a, b in zip(colour, want, strict=True))


def test_the_dimensions_traces_key_poses_and_crank_of_a_four_bar(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    set_budget(page)
    candidate = synthesize(page)
    linkage = parse_linkage(candidate["linkage"], "linkage")
    motion = candidate["motion"]

    # The dimensions, as the library reads the linkage.
    expect(page.locator(tid("dimensions"))).to_be_visible()
    (loop,) = loops(linkage)
    expect(page.locator(tid("dim-loop-0"))).to_contain_text(loop.text)
    expect(page.locator(tid("dim-loop-0"))).to_contain_text("on the ground, input crank")
    crank = math.dist(*(linkage.joints[linkage.joint_index(n)].xy for n in ("q0", "p1")))
    sweep = motion["crank_deg"][-1] - motion["crank_deg"][0]
    expect(page.locator(tid("dim-crank"))).to_contain_text(f"q0–p1, {crank:.2f} mm")
    expect(page.locator(tid("dim-crank"))).to_contain_text(f"{abs(sweep):.1f}°")
    turn = motion["transmission_deg"]
    expect(page.locator(tid("dim-transmission"))).to_contain_text(
        f"{min(turn):.1f}° – {max(turn):.1f}°"
    )
    pairs = sum(len(link.joints) * (len(link.joints) - 1) // 2 for link in linkage.links)
    expect(page.locator(f"{tid('dim-links')} tbody tr")).to_have_count(pairs)
    expect(page.locator(f"{tid('dim-joints')} tbody tr")).to_have_count(len(linkage.joints))

    # Each key pose's instant under the slider: a click stops the motion at that pose.
    poses = candidate["linkage"]["pose_angles_deg"]
    expect(page.locator(f"{tid('scrub-poses')} button")).to_have_count(len(poses))
    for i, angle in enumerate(poses):
        page.click(tid(f"scrub-pose-{i}"))
        frame = studio_value(page, "frame")
        assert studio_value(page, "playing") is False
        assert motion["crank_deg"][frame] == pytest.approx(angle, abs=1e-6)
        expect(page.locator(tid("crank-angle"))).to_have_text(f"{angle:.1f}°")
        # There the body is where the linkage reaches key pose i.
        reached = candidate["linkage"]["achieved_poses"]["container"][i]
        assert motion["bodies"]["container"][frame]["x"] == pytest.approx(reached["x"], abs=1e-4)

    # The traces: the canvas without them differs, and with them again is as it was.
    canvas = page.locator(tid("canvas"))
    page.wait_for_timeout(100)
    traced = canvas.screenshot()
    page.click(tid("show-traces"))
    assert canvas.screenshot() != traced
    page.click(tid("show-traces"))
    page.wait_for_timeout(100)
    assert canvas.screenshot() == traced

    # The driven crank: its ground pivot ringed in the crank's colour.
    q0 = motion["joints"]["q0"][studio_value(page, "frame")]
    x, y = to_client(page, *q0)
    ring = [c for c in canvas_pixels(page, x, y, 9) if near(c, "#b35c00")]
    assert len(ring) > 40, len(ring)


def test_a_six_bar_lists_both_loops_and_draws_each_body_in_one_colour(
    page: Page, studio: Studio
) -> None:
    open_studio(page, studio)
    page.select_option(tid("example"), "wall-bed")
    page.wait_for_function("window.studio.design.name === 'wall-bed'")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    set_budget(page)
    candidate = synthesize(page)
    linkage = parse_linkage(candidate["linkage"], "linkage")
    found = loops(linkage)
    assert len(found) == 2
    for i, loop in enumerate(found):
        expect(page.locator(tid(f"dim-loop-{i}"))).to_contain_text(loop.text)
    expect(page.locator(tid("dim-loop-1"))).to_contain_text("on bed, input rocker1")
    # The bed's ternary link is drawn in the bed's colour, over the bed: one rigid part.
    page.click(tid("scrub-pose-0"))
    page.click(tid("show-traces"))
    frame = studio_value(page, "frame")
    bed = [candidate["motion"]["joints"][n][frame] for n in ("p1", "q1", "r1")]
    centre = to_client(page, sum(p[0] for p in bed) / 3, sum(p[1] for p in bed) / 3)
    pixels = canvas_pixels(page, *centre, 3)
    blue = [c for c in pixels if c[2] > c[0] + 60 and c[2] > c[1] + 30]  # the bed's #2563eb
    assert len(blue) > len(pixels) / 2, pixels[:5]


# The linkage in your hands -----------------------------------------------------------------------


@pytest.fixture
def opened_example(tmp_path: Path) -> Any:
    """A studio showing a copy of a bundled example's folder (design, linkage, stack) as
    its candidate, as ``linkwright studio FOLDER`` shows it; stopped after the test (and so
    after the page, which a test asks for after this)."""
    servers: list[Studio] = []

    def start(name: str) -> Studio:
        folder = tmp_path / name
        shutil.copytree(ROOT / "examples" / name, folder)
        servers.append(start_studio(tmp_path / "workspace", str(folder)))
        return servers[-1]

    yield start
    for server in servers:
        stopped(server)


def pose_error_rows(page: Page) -> list[list[float]]:
    """The pose error table as shown: (mm, deg) per key pose."""
    rows = page.locator(f"{tid('pose-errors')} tbody tr")
    return [
        [float(rows.nth(i).locator("td").nth(k).inner_text()) for k in (2, 3)]
        for i in range(rows.count())
    ]


def test_dragging_a_joint_re_simulates_the_linkage_and_its_save_is_a_candidate_verify_takes(
    opened_example: Any, page: Page
) -> None:
    from linkwright.synthesis.assess import assess
    from linkwright.synthesis.design import parse_design
    from tests.linkwright.test_studio_linkage import _errors_by_kinematics

    server = opened_example("garbage-truck")
    open_studio(page, server)
    page.wait_for_function("window.studio.candidate !== null")
    shown = pose_error_rows(page)
    before = studio_value(page, "candidate")
    design = studio_value(page, "synth.design")

    # r0, the rocker's ground pivot, dragged 3 mm to the right with the mouse.
    handle = page.evaluate("window.studio.jointHandle('r0')")
    scale = studio_value(page, "scale")
    drag(page, (handle["x"], handle["y"]), (handle["x"] + 3.0 * scale, handle["y"]))
    page.wait_for_function(
        "window.studio.edit && window.studio.edit.answer && !window.studio.edit.pending"
    )
    edit = studio_value(page, "edit")
    moved = edit["linkage"]
    x0 = before["linkage"]["joints"]["r0"]["xy"][0]
    assert moved["joints"]["r0"]["xy"][0] == pytest.approx(x0 + 3.0, abs=1.5 / scale)
    assert moved["joints"]["q0"] == before["linkage"]["joints"]["q0"]
    expect(page.locator(tid("joint-edit"))).to_be_visible()
    expect(page.locator(tid("edit-check-circuit"))).to_have_attribute("data-state", "ok")

    # The page shows what synthesis and our kinematics say of the same edited linkage.
    verdict = assess(parse_design(design, "design"), parse_linkage(moved, "linkage"))
    assert verdict.matched is not None and verdict.motion is not None
    errors = _errors_by_kinematics(design, verdict.matched.to_json())
    rows = pose_error_rows(page)
    assert np.allclose(rows, errors, atol=1.5e-3), (rows, errors)
    assert rows != shown  # the errors followed the drag
    turn = verdict.motion.transmission_deg
    expect(page.locator(tid("dim-transmission"))).to_contain_text(
        f"{min(turn):.1f}° – {max(turn):.1f}°"
    )
    assert studio_value(page, "candidate.dimensions.transmission_deg.min") != pytest.approx(
        before["dimensions"]["transmission_deg"]["min"], abs=1e-3
    )
    failed = verdict.failed
    state = page.locator(tid("edit-state"))
    expect(state).to_contain_text("✗" if failed else "✓")
    # The motion follows: the animation's frames are the edited linkage's.
    track = studio_value(page, "candidate.motion.joints.r0")
    assert track[0] == pytest.approx(moved["joints"]["r0"]["xy"], abs=1e-6)
    expect(page.locator(tid("verify"))).to_be_disabled()  # not until it is saved

    # Saved, it is a candidate of its own, marked edited, that Verify takes.
    page.click(tid("edit-save"))
    expect(page.locator(tid("candidate-1-edited"))).to_be_visible()
    expect(page.locator(tid("joint-edit"))).to_be_hidden()
    saved = studio_value(page, "candidate")
    assert saved["folder"].startswith("edit-") and saved["edited"]["from"] == "opened/c0"
    assert np.allclose(pose_error_rows(page), rows, atol=1e-9)
    page.click(tid("verify"))
    expect(page.locator(tid("verify-result"))).to_be_visible(timeout=JOB_TIMEOUT_MS)
    job = studio_value(page, "job")
    assert (job["kind"], job["state"]) == ("verify", "done"), page.inner_text(tid("job-status"))
    verified = json.loads((server.workspace / saved["folder"] / "verify.json").read_text())
    expect(page.locator(tid("verdict"))).to_contain_text(
        "Passed" if verified["passed"] else "Failed"
    )

    # A new search of the same problem (another seed) lists it again after its own
    # candidates, the same folder, its verify result kept.
    page.uncheck(tid("live"))
    set_budget(page)
    page.fill(tid("seed"), "1")
    page.press(tid("seed"), "Tab")
    synthesize(page)
    cands = studio_value(page, "synth.candidates")
    assert [c["folder"] for c in cands].count(saved["folder"]) == 1
    assert cands[-1]["folder"] == saved["folder"], [c["folder"] for c in cands]
    n = len(cands) - 1
    expect(page.locator(tid(f"candidate-{n}-edited"))).to_be_visible()
    page.click(tid(f"candidate-{n}"))
    expect(page.locator(tid("verdict"))).to_contain_text(
        "Passed" if verified["passed"] else "Failed"
    )

    # An edit of the design marks it out of date with the rest (Live off, so that no quick
    # run replaces them).
    page.click(tid("item-moving_bodies[0]"))
    set_pose(page, 1, "y", float(design["moving_bodies"][0]["poses"][1]["y"]) + 5)
    expect_fresh(page, False)
    expect(page.locator(tid(f"candidate-{n}-edited"))).to_be_visible()
    expect(page.locator(tid("verify"))).to_be_disabled()
    assert page.evaluate("window.studio.jointHandle('r0')") is None  # nor dragged again
    # A synthesis of that other problem does not list it: it answers the poses before.
    synthesize(page)
    folders = [c["folder"] for c in studio_value(page, "synth.candidates")]
    assert saved["folder"] not in folders, folders


def test_a_joint_dragged_until_the_loop_opens_says_so_and_stands_at_the_first_pose(
    opened_example: Any, page: Page
) -> None:
    server = opened_example("garbage-truck")
    open_studio(page, server)
    page.wait_for_function("window.studio.candidate !== null")
    # q0, the crank's pivot, 40 mm to the left: the loop cannot close between the poses.
    handle = page.evaluate("window.studio.jointHandle('q0')")
    scale = studio_value(page, "scale")
    drag(page, (handle["x"], handle["y"]), (handle["x"] - 40.0 * scale, handle["y"]))
    page.wait_for_function(
        "window.studio.edit && window.studio.edit.answer && !window.studio.edit.pending"
    )
    assert studio_value(page, "edit.answer.failed") == "assembly"
    expect(page.locator(tid("edit-state"))).to_contain_text("cannot be assembled")
    expect(page.locator(tid("edit-check-assembly"))).to_have_attribute("data-state", "failed")
    expect(page.locator(tid("edit-check-collision"))).to_have_attribute("data-state", "unchecked")
    expect(page.locator(tid("edit-save"))).to_be_disabled()
    assert len(studio_value(page, "candidate.motion.crank_deg")) == 1
    # Revert: the candidate as it was.
    page.click(tid("edit-revert"))
    expect(page.locator(tid("joint-edit"))).to_be_hidden()
    assert studio_value(page, "candidate.folder") == "opened/c0"


def test_a_six_bars_ternary_links_are_each_one_filled_plate(
    opened_example: Any, page: Page, tmp_path: Path
) -> None:
    server = opened_example("wall-bed")
    open_studio(page, server)
    page.wait_for_function("window.studio.candidate !== null")
    page.click(tid("scrub-pose-0"))
    shot = tmp_path / "six-bar.png"
    page.locator(tid("canvas")).screenshot(path=str(shot))
    assert shot.stat().st_size > 0
    # The page's own link drawing on a canvas of its own: a ternary is one plate of one
    # colour from its middle to just inside each edge (three translucent bars over a fill
    # would darken a band along each edge), and it reaches half a bar's width past them.
    found = page.evaluate(
        """async () => {
          const { linkShape } = await import("/static/draw.js");
          const canvas = document.createElement("canvas");
          canvas.width = canvas.height = 200;
          const ctx = canvas.getContext("2d", { willReadFrequently: true });
          const corners = [[40, 40], [160, 60], [90, 160]];
          linkShape(ctx, corners, "#2f9e44", 14);
          const px = ([x, y]) =>
            Array.from(ctx.getImageData(Math.round(x), Math.round(y), 1, 1).data);
          const middle = [0, 1].map((k) => corners.reduce((a, c) => a + c[k], 0) / 3);
          const toward = (p, q, d) => {
            const n = Math.hypot(q[0] - p[0], q[1] - p[1]);
            return [p[0] + ((q[0] - p[0]) * d) / n, p[1] + ((q[1] - p[1]) * d) / n];
          };
          const edges = corners.map((c, i) => {
            const o = corners[(i + 1) % 3];
            return [(c[0] + o[0]) / 2, (c[1] + o[1]) / 2];
          });
          return {
            middle: px(middle),
            inside: edges.map((e) => px(toward(e, middle, 3))),
            past: edges.map((e) => px(toward(e, middle, -5))),
            beyond: edges.map((e) => px(toward(e, middle, -12))),
          };
        }"""
    )
    for colour in found["inside"] + found["past"]:
        assert np.max(np.abs(np.subtract(colour, found["middle"]))) <= 2, found
    assert found["middle"][3] > 100  # drawn, translucent
    assert all(colour[3] == 0 for colour in found["beyond"]), found


# Fit and finish ----------------------------------------------------------------------------------


def luminance(css: str) -> float:
    """The relative luminance (0 black, 1 white) of a CSS ``rgb(...)``/``rgba(...)`` colour."""
    r, g, b = (int(v) / 255 for v in re.findall(r"[\d.]+", css)[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


@pytest.mark.parametrize(("width", "height"), [(1920, 1080), (1400, 900), (1000, 700)])
def test_the_layout_works_at_1000_x_700_and_up(
    browser: Browser, studio: Studio, console: Console, width: int, height: int
) -> None:
    context = browser.new_context(viewport={"width": width, "height": height})
    page = context.new_page()
    page.on("console", console.message)
    page.on("pageerror", console.page_error)
    try:
        open_truck(page, studio)
        # A hovered tab, active or not, or button is light text on the dark header.
        for tab in ("mode-path", "mode-motion", "save"):
            page.hover(tid(tab))
            colour, background = page.eval_on_selector(
                tid(tab),
                "(b) => [getComputedStyle(b).color, getComputedStyle(b).backgroundColor]",
            )
            assert luminance(colour) - luminance(background) > 0.5, (tab, colour, background)
        # Every button of the tool row is on screen: no hidden sideways scroll.
        row = page.locator(".toolrow")
        assert row.evaluate("(r) => r.scrollWidth <= r.clientWidth")
        for button in row.locator("button:visible, select:visible").all():
            box = button.bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width
        for name in ("snap", "fit", "delete", "undo", "redo"):
            expect(page.locator(tid(name))).to_be_in_viewport(ratio=1)
        # After a synthesis, Synthesize is still on screen, with the candidates below it.
        # The canvas keeps half of a narrow window; the header's controls are on screen.
        canvas = page.locator(tid("canvas")).bounding_box()
        assert canvas is not None and canvas["width"] >= 0.45 * width, canvas
        for name in ("example", "save", "help-open"):
            expect(page.locator(tid(name))).to_be_in_viewport(ratio=1)
        # The header's every control is inside the window, and its text is whole: the
        # version shows, unclipped (the workspace gives way below 1280 px).
        header = page.locator(".topbar")
        for control in header.locator("button:visible, select:visible, label.btn:visible").all():
            box = control.bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width
        version = page.locator(f"{tid('session-info')} .version")
        expect(version).to_have_text(re.compile(r"^v\d"))
        expect(version).to_be_in_viewport(ratio=1)
        assert version.evaluate("(v) => v.scrollWidth <= v.clientWidth + 1")
        assert page.locator(f"{tid('session-info')} .where").is_visible() == (width >= 1280)
        for name in ("samples", "candidate-count", "min-transmission"):
            box = page.locator(tid(name)).bounding_box()
            assert box is not None and box["x"] + box["width"] <= width
        expect(page.locator(tid("live"))).to_be_in_viewport(ratio=1)
        set_budget(page)
        synthesize(page)
        expect(page.locator(tid("synthesize"))).to_be_in_viewport(ratio=1)
        expect(page.locator(tid("candidate-0"))).to_be_in_viewport(ratio=1)
        # The answer's panels can be scrolled to, whole, and the keyboard help fits.
        for card in ("dimensions", "build"):
            page.locator(tid(card)).scroll_into_view_if_needed()
            box = page.locator(tid(card)).bounding_box()
            assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width
        page.keyboard.press("?")
        expect(page.locator(f"{tid('help')} .help-box")).to_be_in_viewport(ratio=1)
    finally:
        context.close()


def test_the_keyboard_help_opens_with_a_question_mark_and_closes(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    help_box = page.locator(tid("help"))
    expect(help_box).to_be_hidden()
    page.keyboard.press("?")
    expect(help_box).to_be_visible()
    expect(help_box).to_contain_text("Nudge the selection by the snap step")
    # While it is open no other shortcut acts: R would pick the rectangle tool.
    page.keyboard.press("r")
    expect(page.locator(tid("tool-rect"))).not_to_have_class(re.compile(r"\bactive\b"))
    page.keyboard.press("Escape")
    expect(help_box).to_be_hidden()
    page.click(tid("help-open"))
    expect(help_box).to_be_visible()
    page.mouse.click(5, 5)  # beside the box
    expect(help_box).to_be_hidden()
    # Typed into a field, ? is a character.
    page.fill(tid("design-name"), "what?")
    expect(help_box).to_be_hidden()


def test_arrow_keys_nudge_the_selection_and_live_follows(page: Page, studio: Studio) -> None:
    open_truck(page, studio)
    page.click(tid("item-moving_bodies[0]"))
    page.click(tid("pose-row-2"))
    pose = studio_value(page, "design.moving_bodies[0].poses[2]")
    page.locator(tid("canvas")).focus()
    page.keyboard.press("ArrowRight")  # one snap step: 1 mm
    page.keyboard.press("Shift+ArrowUp")  # ten
    moved = studio_value(page, "design.moving_bodies[0].poses[2]")
    assert (moved["x"], moved["y"]) == (pose["x"] + 1, pose["y"] + 10)
    # Live (one body): a nudged pose is re-synthesized as a dragged one is.
    synth = wait_for_live_answer(page)
    assert synth["design"]["moving_bodies"][0]["poses"][2] == moved
    # Each press is an edit of its own.
    page.keyboard.press("Control+z")
    page.keyboard.press("Control+z")
    assert studio_value(page, "design.moving_bodies[0].poses[2]") == pose
    # A region moves whole; with snap at 5 mm, by 5 mm a press.
    page.select_option(tid("snap"), "5")
    page.click(tid("item-moving_bodies[0].linkage_region"))
    region = studio_value(page, "design.moving_bodies[0].linkage_region")
    page.locator(tid("canvas")).focus()
    page.keyboard.press("ArrowLeft")
    page.keyboard.press("ArrowDown")
    assert studio_value(page, "design.moving_bodies[0].linkage_region") == [
        [x - 5, y - 5] for x, y in region
    ]
    # The region's live run answers first (the answer is not what this part tests).
    wait_for_live_answer(page)
    # A field keeps its arrows: the caret moves, the pose does not.
    page.click(tid("item-moving_bodies[0]"))
    before = studio_value(page, "design.moving_bodies[0].poses[0]")
    page.click(tid("pose-0-x"))
    page.keyboard.press("ArrowLeft")
    assert studio_value(page, "design.moving_bodies[0].poses[0]") == before

    # Path mode: the selected control point.
    page.click(tid("mode-path"))
    page.select_option(tid("path-example"), "kidney")
    page.wait_for_function("window.studio.path.points.length === 12")
    first = studio_value(page, "path.points")[0]
    page.mouse.click(*path_client(page, *first))
    page.keyboard.press("ArrowDown")
    assert studio_value(page, "path.points")[0] == pytest.approx([first[0], first[1] - 5])


def test_a_redraw_keeps_the_focused_field_its_typed_text_and_its_caret(
    page: Page, studio: Studio
) -> None:
    open_truck(page, studio)
    page.click(tid("live"))  # off: a shown candidate hides the pose handles
    set_budget(page)
    synthesize(page)
    page.click(tid("item-moving_bodies[0]"))
    expect(page.locator(tid("edit-poses"))).to_be_visible()
    before = studio_value(page, "design.moving_bodies[0].poses[1]")
    page.click(tid("pose-1-x"))
    page.keyboard.press("End")
    page.keyboard.type("7")  # typed, not yet committed
    typed = page.locator(tid("pose-1-x")).input_value()
    caret = page.evaluate("document.activeElement.selectionStart")
    # Hiding the candidate shows the handles: the panel is rebuilt without its "Edit poses"
    # note (as it is when a candidate is shown), here without moving the focus.
    old = page.evaluate_handle("document.activeElement")
    page.evaluate("document.querySelector('[data-testid=\"show-result\"]').click()")
    expect(page.locator(tid("edit-poses"))).to_have_count(0)
    assert page.evaluate("(old) => !old.isConnected", old), "the panel was not rebuilt"
    assert page.evaluate("document.activeElement.dataset.testid") == "pose-1-x"
    expect(page.locator(tid("pose-1-x"))).to_have_value(typed)
    assert page.evaluate("document.activeElement.selectionStart") == caret
    # The old field committed its text as it went, as on leaving it: one edit.
    moved = studio_value(page, "design.moving_bodies[0].poses[1]")
    assert moved == {**before, "x": float(typed)}
    # The arrows still move the caret, not the pose; more typing and Tab commit again.
    page.keyboard.press("ArrowLeft")
    assert studio_value(page, "design.moving_bodies[0].poses[1]") == moved
    page.keyboard.press("End")
    page.keyboard.press("Backspace")
    page.keyboard.press("Tab")
    assert studio_value(page, "design.moving_bodies[0].poses[1]") == before
    page.locator(tid("canvas")).focus()  # the studio's undo, not the field's
    page.keyboard.press("Control+z")
    assert studio_value(page, "design.moving_bodies[0].poses[1]") == moved


def test_a_bad_search_field_is_said_not_replaced(page: Page, studio: Studio) -> None:
    open_truck(page, studio)
    page.fill(tid("samples"), "-5")
    page.press(tid("samples"), "Tab")
    problem = page.locator(tid("params-error"))
    expect(problem).to_contain_text('Samples must be a whole number of at least 1, got "-5"')
    expect(page.locator(tid("samples"))).to_have_value("-5")
    expect(page.locator(tid("samples"))).to_have_class(re.compile(r"\binvalid\b"))
    page.click(tid("synthesize"))
    expect(page.locator(tid("notice"))).to_contain_text("Samples must be")
    assert studio_value(page, "job") is None
    page.fill(tid("samples"), str(SAMPLES))
    page.press(tid("samples"), "Tab")
    expect(problem).to_be_hidden()
    expect(page.locator(tid("samples"))).not_to_have_class(re.compile(r"\binvalid\b"))
    assert studio_value(page, "params.samples") == SAMPLES


def test_an_example_with_no_layerable_linkage_says_so(page: Page, studio: Studio) -> None:
    open_studio(page, studio)
    option = page.locator(f"{tid('example')} option[value='car-roof-3']")
    expect(option).to_contain_text("no layerable linkage known")
    expect(page.locator(f"{tid('example')} option[value='garbage-truck']")).to_have_text(
        "garbage-truck"
    )
    page.select_option(tid("example"), "car-roof-3")
    expect(page.locator(tid("status"))).to_contain_text("no layerable linkage is known")


# Candidates worth browsing -----------------------------------------------------------------------


def listed_cards(page: Page) -> list[int]:
    """The candidates' indices (their places as synthesized) in the order the list shows."""
    names = page.eval_on_selector_all(
        f"{tid('candidates')} .cand", "(cards) => cards.map((c) => c.dataset.testid)"
    )
    return [int(re.fullmatch(r"candidate-(\d+)", name).group(1)) for name in names]  # type: ignore[union-attr]


def shown_number(page: Page, testid: str) -> float:
    """The first number in an element's text, as shown (``links 47.5 mm``: 47.5)."""
    found = re.search(r"-?\d[\d,]*(?:\.\d+)?", page.inner_text(tid(testid)))
    assert found is not None, page.inner_text(tid(testid))
    return float(found.group(0).replace(",", ""))


def test_the_candidate_count_sets_how_many_are_listed(page: Page, studio: Studio) -> None:
    open_truck(page, studio)
    set_budget(page)
    for count in (1, 3, 6):
        page.fill(tid("candidate-count"), str(count))
        page.press(tid("candidate-count"), "Tab")
        assert studio_value(page, "params.candidates") == count
        synthesize(page)
        assert len(studio_value(page, "synth.candidates")) == count
        expect(page.locator(f"{tid('candidates')} .cand")).to_have_count(count)
        assert sorted(listed_cards(page)) == list(range(count))
    # The count is no part of the design: the results stay fresh, and a count the server
    # would refuse is said under the fields.
    page.fill(tid("candidate-count"), "9")
    page.press(tid("candidate-count"), "Tab")
    expect(page.locator(tid("params-error"))).to_contain_text(
        'Candidates must be a whole number from 1 to 8, got "9"'
    )
    assert studio_value(page, "params.candidates") == 6
    assert studio_value(page, "stale") is False


def test_sorting_orders_the_candidates_by_the_values_shown(page: Page, studio: Studio) -> None:
    open_truck(page, studio)
    set_budget(page)
    page.fill(tid("candidate-count"), "6")
    page.press(tid("candidate-count"), "Tab")
    synthesize(page)
    count = len(studio_value(page, "synth.candidates"))
    assert count >= 4
    orders = {}
    for sort, value, descending in (
        ("size", "size", False),
        ("transmission", "transmission", True),
        ("cost", "cost", False),
    ):
        page.select_option(tid("candidate-sort"), sort)
        order = listed_cards(page)
        assert sorted(order) == list(range(count))
        assert order == studio_value(page, "listed")
        shown = [shown_number(page, f"candidate-{i}-{value}") for i in order]
        assert shown == sorted(shown, reverse=descending), (sort, shown)
        orders[sort] = order
    # The orders are the values' own, not the list as synthesized (on the truck at seed 0
    # the cheapest candidate has the least transmission angle).
    assert orders["cost"] != orders["transmission"]
    # Sorting keeps the selection: the selected card stays marked wherever it goes.
    page.select_option(tid("candidate-sort"), "transmission")
    last = listed_cards(page)[-1]
    page.click(tid(f"candidate-{last}"))
    assert studio_value(page, "candidateIndex") == last
    page.select_option(tid("candidate-sort"), "size")
    expect(page.locator(tid(f"candidate-{last}"))).to_have_class(re.compile(r"\bselected\b"))


def test_the_minimum_transmission_angle_reaches_synthesis(
    page: Page, studio: Studio, console: Console
) -> None:
    """At synth's default of 10 deg the truck's quick candidates reach down to 10.3 deg; set
    to 30 deg, every candidate keeps to it: by its record and by its own motion."""
    console.expected_statuses.add(422)  # the design check's answer to 95 deg
    open_truck(page, studio)
    set_budget(page)
    expect(page.locator(tid("min-transmission"))).to_have_value("10")
    synthesize(page)
    low = min(c["min_transmission_deg"] for c in studio_value(page, "synth.candidates"))
    assert low < 30
    page.fill(tid("min-transmission"), "30")
    page.press(tid("min-transmission"), "Tab")
    assert studio_value(page, "design.search.min_transmission_deg") == 30
    expect_fresh(page, False)  # a design setting: the results no longer match
    synthesize(page)
    candidates = studio_value(page, "synth.candidates")
    assert candidates
    for i, c in enumerate(candidates):
        assert c["min_transmission_deg"] >= 30
        # Synth checks the angle at its crank steps; the motion samples its own.
        assert min(c["motion"]["transmission_deg"]) >= 30 - 0.5
        assert shown_number(page, f"candidate-{i}-transmission") >= 30
    # Saved with the design, undone as any edit, and a value out of range is marked.
    page.click(tid("undo"))
    expect(page.locator(tid("min-transmission"))).to_have_value("10")
    page.fill(tid("min-transmission"), "95")
    page.press(tid("min-transmission"), "Tab")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "bad")
    expect(page.locator(tid("min-transmission"))).to_have_class(re.compile(r"\binvalid\b"))


def _segment_distance(point: list[float], ends: list[list[float]]) -> float:
    (ax, ay), (bx, by) = ends
    ex, ey = bx - ax, by - ay
    t = min(1.0, max(0.0, ((point[0] - ax) * ex + (point[1] - ay) * ey) / (ex * ex + ey * ey)))
    return math.hypot(point[0] - (ax + t * ex), point[1] - (ay + t * ey))


def test_a_pivot_locked_on_the_candidate_is_used_by_the_next_synthesis(
    page: Page, studio: Studio, tmp_path: Path
) -> None:
    """Lock here on the rocker's pivot, Lock to line on the crank's: each an undoable edit
    of design.json, drawn on the canvas; the next synthesis's winner has r0 exactly at its
    lock and q0 on its line; Remove takes a lock out."""
    open_truck(page, studio)
    set_budget(page)
    first = synthesize(page)
    r0 = first["linkage"]["joints"]["r0"]["xy"]
    q0 = first["linkage"]["joints"]["q0"]["xy"]
    expect(page.locator(tid("locks"))).to_be_visible()
    expect(page.locator(tid("locks-list"))).to_contain_text("No pivot locked")
    before = page.locator(tid("canvas")).screenshot()

    page.click(tid("lock-here-r0"))
    locks = studio_value(page, "design.pivot_locks")
    assert [lock["joint"] for lock in locks] == ["r0"]
    assert locks[0]["at"] == pytest.approx(r0, abs=1e-6)
    expect(page.locator(tid("lock-r0"))).to_contain_text("r0 locked at")
    assert page.locator(tid("canvas")).screenshot() != before  # the lock is drawn
    page.click(tid("undo"))
    assert studio_value(page, "design").get("pivot_locks") is None
    page.click(tid("redo"))
    assert len(studio_value(page, "design.pivot_locks")) == 1

    page.fill(tid("lock-direction"), "30")
    page.fill(tid("lock-length"), "40")
    page.click(tid("lock-line-q0"))
    segment = studio_value(page, "design.pivot_locks")[1]["segment"]
    assert math.dist(*segment) == pytest.approx(40.0, abs=1e-4)
    assert math.degrees(
        math.atan2(segment[1][1] - segment[0][1], segment[1][0] - segment[0][0])
    ) == pytest.approx(30.0, abs=1e-4)
    expect(page.locator(tid("lock-q0"))).to_contain_text("q0 on the line")
    expect(page.locator(tid("check-status"))).to_have_attribute("data-state", "ok")
    page.locator(tid("canvas")).screenshot(path=str(tmp_path / "locks.png"))
    page.locator(tid("locks")).screenshot(path=str(tmp_path / "locks-card.png"))

    # The next synthesis gets the locks with the design and honours them.
    second = synthesize(page)
    joints = second["linkage"]["joints"]
    assert math.dist(joints["r0"]["xy"], locks[0]["at"]) <= 1e-6
    assert _segment_distance(joints["q0"]["xy"], segment) <= 1e-6
    assert math.dist(joints["q0"]["xy"], q0) <= 20.0 + 1e-6

    # Draw line: the next drag on the canvas is q0's line, its ends snapped to the 1 mm
    # grid (a pixel is under half a millimetre at this zoom). Esc disarms the tool first.
    assert studio_value(page, "scale") >= 1.0
    page.click(tid("lock-draw-q0"))
    assert studio_value(page, "tool") == "lock-line"
    page.keyboard.press("Escape")
    assert studio_value(page, "tool") == "select"
    page.click(tid("lock-draw-q0"))
    a = [round(q0[0]) - 30.0, round(q0[1]) - 10.0]
    b = [round(q0[0]) + 30.0, round(q0[1]) + 20.0]
    drag(page, to_client(page, *a), to_client(page, *b))
    assert studio_value(page, "design.pivot_locks")[1] == {"joint": "q0", "segment": [a, b]}
    assert studio_value(page, "tool") == "select"
    expect(page.locator(tid("lock-q0"))).to_contain_text(
        f"q0 on the line ({a[0]:.2f}, {a[1]:.2f})–({b[0]:.2f}, {b[1]:.2f})"
    )
    page.locator(tid("canvas")).screenshot(path=str(tmp_path / "lock-drawn.png"))
    page.click(tid("undo"))
    assert studio_value(page, "design.pivot_locks")[1]["segment"] == segment

    page.click(tid("lock-remove-q0"))
    assert [lock["joint"] for lock in studio_value(page, "design.pivot_locks")] == ["r0"]
    page.click(tid("lock-remove-r0"))
    assert studio_value(page, "design").get("pivot_locks") is None
    expect(page.locator(tid("locks-list"))).to_contain_text("No pivot locked")
