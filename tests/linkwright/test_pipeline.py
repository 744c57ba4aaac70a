"""``linkwright design`` and ``demo``: the three stages in turn, the stop at the first no,
and a report that is one self-contained page a real browser opens and animates."""

from __future__ import annotations

import io
import json
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from linkwright import cli
from linkwright.pipeline import DEMO_EXAMPLE, PipelineProgress
from linkwright.report import LOADED_MARKER, SECTIONS
from tests.conftest import debian_tool
from tests.signals import STOP_BOUND_S, STOPS, stop_after

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "wall-bed" / "design.json"
SAMPLES = "3000"  # the wall bed passes all three stages with this many, in ~1 s of synth
CHROMIUM = "/usr/bin/chromium"
_WIDTH = 1280


class _Page(HTMLParser):
    """Sections (id -> heading), image sources and the ids of a report."""

    def __init__(self) -> None:
        super().__init__()
        self.sections: list[str] = []
        self.headings: list[str] = []
        self.images: list[str] = []
        self.svgs = 0
        self._in_h2 = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("id") or "")
        elif tag == "h2":
            self._in_h2 = True
            self.headings.append("")
        elif tag == "img":
            self.images.append(a.get("src") or "")
        elif tag == "svg":
            self.svgs += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "h2":
            self._in_h2 = False

    def handle_data(self, data: str) -> None:
        if self._in_h2:
            self.headings[-1] += data


@pytest.fixture(scope="module")
def passed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One full run on the wall bed, with every picture rendered."""
    out = tmp_path_factory.mktemp("design") / "wall-bed"
    stdout, stderr = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("sys.stdout", stdout)
        mp.setattr("sys.stderr", stderr)
        status = cli.main(["design", str(EXAMPLE), "-o", str(out), "--samples", SAMPLES, "--json"])
    if status != 0:
        pytest.fail(f"linkwright design exited {status}: {stderr.getvalue()}")
    record = json.loads(stdout.getvalue())
    return {
        "out": out,
        "status": status,
        "record": record,
        "html": (out / "report.html").read_text(),
    }


@pytest.fixture(scope="module")
def chromium() -> str:
    return debian_tool(CHROMIUM, "chromium")


def _browse(chromium: str, page: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", *args,
         page.as_uri()],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )  # fmt: skip


def test_design_runs_every_stage_and_writes_their_files(passed: dict[str, Any]) -> None:
    assert passed["status"] == 0
    record = passed["record"]
    assert record["passed"] is True
    assert [s["stage"] for s in record["stages"]] == ["synth", "verify", "fabricate"]
    assert all(s["status"] == "passed" for s in record["stages"])
    out: Path = passed["out"]
    for name in (
        "design.json", "linkage.json", "synthesis.json", "preview.svg", "animation.svg",
        "model.xml", "verify.json", "torque.png", "clearance.png", "animation.gif",
        "assembly.3mf", "plates/plate-1.3mf", "fabrication.json", "plate.png", "report.html",
    ):  # fmt: skip
        assert (out / name).is_file(), name
    assert list((out / "parts").glob("*.stl"))


def test_report_has_every_section_and_needs_no_network(passed: dict[str, Any]) -> None:
    text: str = passed["html"]
    page = _Page()
    page.feed(text)
    assert page.sections == [sid for sid, _ in SECTIONS]
    assert page.headings == [title for _, title in SECTIONS]
    # Pictures: inline data URIs, one per part plus the plots, the render and the plate.
    fabrication = json.loads((passed["out"] / "fabrication.json").read_text())
    assert len(page.images) >= len(fabrication["parts"]) + 4
    assert all(re.match(r"data:image/(png|gif);base64,[A-Za-z0-9+/=]+$", s) for s in page.images)
    assert text.count("data:image/gif;base64,") == 1  # MuJoCo's render
    assert page.svgs >= 4  # sketch, animation, preview, assembly sheet
    assert "<animate " in text
    # Nothing is fetched: no URL but the SVG namespace, no external script, style or link.
    no_namespace = text.replace('xmlns="http://www.w3.org/2000/svg"', "")
    assert not re.search(r"https?://", no_namespace)
    assert not re.search(r"<(link|iframe)\b|<script\s+src|url\(", text)


def test_report_shows_this_runs_numbers(passed: dict[str, Any]) -> None:
    text: str = passed["html"]
    out: Path = passed["out"]
    sections = dict(re.findall(r'<section id="(\w+)">(.*?)</section>', text, re.S))
    assert 'class="verdict pass"' in sections["summary"]
    linkage = json.loads((out / "linkage.json").read_text())
    for joint, spec in linkage["joints"].items():
        assert f"<code>{joint}</code></td><td>{spec['xy'][0]:.2f}</td>" in sections["linkage"]
    synthesis = json.loads((out / "synthesis.json").read_text())
    assert f"{synthesis['cost']['total']:.4g}" in sections["synthesis"]
    for constraint, count in synthesis["rejected"].items():
        assert f"<td>{constraint}</td><td>{count}</td>" in sections["synthesis"]
    verify = json.loads((out / "verify.json").read_text())
    assert f"{verify['torque']['peak_Nm']:.3f} N m" in sections["verification"]
    for part in json.loads((out / "fabrication.json").read_text())["parts"]:
        row = re.search(rf"<tr><td>(.*?)</td><td><code>{re.escape(part['file'])}</code>", text)
        assert row is not None and row.group(1).startswith('<img class="part"'), part["file"]
    assert "data:image/png" in sections["plate"]
    for command in (
        f"linkwright drive {out} --dry-run",
        f"linkwright drive {out} --port auto --servo xm430-w350",
        "linkwright virtual-servo --servo xm430-w350",
    ):
        assert command in sections["drive"], command


@pytest.fixture(scope="module")
def opened(passed: dict[str, Any], chromium: str) -> subprocess.CompletedProcess[str]:
    """The report opened once in headless Chromium, its scripts run for 3 s: the DOM it
    dumped and its console on stderr, for the tests that read either."""
    return _browse(
        chromium,
        passed["out"] / "report.html",
        f"--window-size={_WIDTH},2000",
        "--virtual-time-budget=3000",
        "--enable-logging=stderr",
        "--v=0",
        "--dump-dom",
    )


def test_report_opens_in_chromium_without_errors(
    opened: subprocess.CompletedProcess[str],
) -> None:
    done = opened
    assert done.returncode == 0, done.stderr[-2000:]
    dom = done.stdout
    for sid, title in SECTIONS:
        assert f'<section id="{sid}"><h2>{title}</h2>' in dom
    # The page's script adds the marker only when every image decoded.
    assert f'id="{LOADED_MARKER}"' in dom, "a picture did not load, or the script failed"
    console = [line for line in done.stderr.splitlines() if "CONSOLE" in line or "Uncaught" in line]
    assert console == []


def test_a_screenshot_shows_the_animation_moving(
    passed: dict[str, Any], chromium: str, opened: subprocess.CompletedProcess[str]
) -> None:
    page = passed["out"] / "report.html"
    dom = opened.stdout
    box = re.search(r'data-animation-box="(\d+),(\d+),(\d+),(\d+)"', dom)
    assert box is not None, "the report's script did not measure the animation"
    x, y, w, h = (int(v) for v in box.groups())
    assert w > 200 and h > 200
    frames = []
    for budget_ms in (300, 2300):
        shot = page.parent / f"shot-{budget_ms}.png"
        done = _browse(
            chromium,
            page,
            f"--window-size={_WIDTH},{y + h + 50}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={shot}",
        )
        assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
        image = np.asarray(Image.open(shot).convert("RGB"), dtype=np.int16)
        frames.append(image[y : y + h, x : x + w])
    for frame in frames:  # not blank: a drawing, in many colours
        assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    moved = (np.abs(frames[0] - frames[1]).sum(axis=-1) > 30).mean()
    assert moved > 0.01, f"only {moved:.2%} of the animation's pixels changed in 2 s"


@pytest.fixture
def blocked_design(tmp_path: Path) -> Path:
    """The garbage truck with an avoid region over its whole linkage region: every ground
    pivot lies inside it, so every crank runs through it."""
    design = json.loads((ROOT / "examples" / "garbage-truck" / "design.json").read_text())
    design["name"] = "blocked-truck"
    (region,) = [b["linkage_region"] for b in design["moving_bodies"]]
    xs, ys = [p[0] for p in region], [p[1] for p in region]
    lo, hi = [min(xs) - 5, min(ys) - 5], [max(xs) + 5, max(ys) + 5]
    design.setdefault("avoid_regions", []).append([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
    path = tmp_path / "blocked.json"
    path.write_text(json.dumps(design))
    return path


def test_design_that_cannot_be_synthesized_stops_at_synth(
    blocked_design: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    # A report left by an earlier, successful run must not survive a failed one.
    (out / "report.html").write_text('<p class="verdict pass">Passed</p>')
    status = cli.main(["design", str(blocked_design), "-o", str(out), "--samples", SAMPLES])
    assert status == 1
    err = capsys.readouterr().err.splitlines()
    # The progress lines (not a terminal here), then the one line of the failure, last.
    assert err[-1].startswith(
        "linkwright design: stopped at synth: no valid linkage for 'blocked-truck'"
    ), err
    assert all(not line.startswith("linkwright") for line in err[:-1]), err
    for later in ("linkage.json", "verify.json", "model.xml", "fabrication.json", "parts"):
        assert not (out / later).exists(), later
    text = (out / "report.html").read_text()
    assert 'class="verdict fail"' in text and "FAILED at stage <code>synth</code>" in text
    assert 'class="verdict pass"' not in text and "Passed" not in text
    assert "linkwright drive" not in text
    assert "<td>collision</td>" in text  # the rejection counts, from the message


def test_demo_runs_design_on_the_bundled_example(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    status = cli.main(["demo", "-o", str(out), "--samples", SAMPLES, "--no-render"])
    assert status == 0
    stdout = capsys.readouterr().out
    assert f"{DEMO_EXAMPLE}: passed synth, verify and fabricate" in stdout
    assert (out / "report.html").resolve().as_uri() in stdout
    text = (out / "report.html").read_text()
    assert 'class="verdict pass"' in text
    assert "not rendered (--no-render" in text  # and says what it left out


def test_progress_moves_forward_over_the_whole_run() -> None:
    stream = io.StringIO()
    progress = PipelineProgress(stream, tty=True)  # drawn as on a terminal
    progress.start("synth")
    for fraction in (0.2, 1.0, 0.1, 0.5):  # two mechanism families, one after the other
        progress.show("synth: sampling", fraction)
    progress.finish()
    progress.start("verify")
    progress.message("verify: simulating")
    progress.close()
    percents = [int(p) for p in re.findall(r"(\d+)%", stream.getvalue())]
    assert percents == sorted(percents) and percents[-1] < 100
    assert "[2/3] verify: simulating" in stream.getvalue()
    # Closed: the bar's line is cleared for the command's last line.
    assert stream.getvalue().rsplit("\r", 2)[-2].strip() == ""


@pytest.mark.parametrize(("signum", "status", "word"), STOPS)
def test_ctrl_c_and_sigterm_stop_the_whole_pipeline_at_once(
    tmp_path: Path, signum: int, status: int, word: str
) -> None:
    """In the middle of the run (the power shovel's synth, on two threads, takes ~15 s):
    exit 130 (143) at once, one line, no traceback, no stage's temporary folder left."""
    out = tmp_path / "out"
    argv = ["design", str(ROOT / "examples" / "power-shovel" / "design.json"), "-o", str(out)]
    # 1 s after it holds OUT: the design read, synth under way
    argv = [*argv, "--jobs", "2", "--no-render"]
    returncode, err, took = stop_after(argv, signum, 1.0, working_in=out)
    assert returncode == status, err
    assert took < STOP_BOUND_S, took
    assert "Traceback" not in err and err.strip().endswith(word), err
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_key_poses_nearer_than_the_printing_gap_stop_design_before_it_writes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A fixed block laid over the container at its first pose: bad input (exit 2), found
    before synth runs, so OUT is not even made."""
    design = json.loads((ROOT / "examples" / "garbage-truck" / "design.json").read_text())
    body = design["moving_bodies"][0]
    first = body["poses"][0]
    x, y = first["x"], first["y"]
    design["fixed_bodies"].append(
        {
            "name": "block",
            "polygon": [[x - 2, y - 2], [x + 2, y - 2], [x + 2, y + 2], [x - 2, y + 2]],
        }
    )
    path = tmp_path / "design.json"
    path.write_text(json.dumps(design))
    out = tmp_path / "out"
    assert cli.main(["design", str(path), "-o", str(out), "--samples", SAMPLES]) == 2
    err = capsys.readouterr().err
    assert "moving_bodies[0].poses[0]" in err and "block" in err and "printing gap" in err
    assert not out.exists()
