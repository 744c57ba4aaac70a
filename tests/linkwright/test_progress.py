"""Progress that reads everywhere: a bar redrawn in place on a terminal and cleared before
the last line; plain lines elsewhere, at least every few seconds, with no carriage return."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import time
from pathlib import Path

from linkwright.pipeline import EXAMPLES
from linkwright.progress import Progress


def _screen(written: str) -> list[str]:
    """What a terminal shows after ``written``: each line as the last carriage return
    left it (a redraw overwrites from the line's start)."""
    shown = []
    for line in written.split("\n"):
        cells: list[str] = []
        for part in line.split("\r"):
            cells[: len(part)] = part
        shown.append("".join(cells))
    return shown


def test_on_a_terminal_the_bar_is_redrawn_and_cleared_before_the_last_line() -> None:
    stream = io.StringIO()
    with Progress(stream, tty=True) as bar:
        bar.update("synth: sampling a long stage name", 0.5)
        bar.update("synth: defects", 0.75)
    stream.write("wrote out/: linkage.json\n")
    screen = _screen(stream.getvalue())
    assert screen == ["wrote out/: linkage.json" + " " * (len(screen[0]) - 24), ""]
    assert "75%" in stream.getvalue() and "\n" not in stream.getvalue().split("wrote")[0]


def test_elsewhere_a_plain_line_per_step_and_one_at_least_every_interval() -> None:
    """Not a terminal: nothing in the first interval (a quick command, or a bad input's
    one line, stays alone), then a line at least every interval and one per new step."""
    quick = io.StringIO()
    with Progress(quick, every_s=30.0, tty=False) as bar:
        bar.update("verify: simulating")
    assert quick.getvalue() == ""
    stream = io.StringIO()
    with Progress(stream, every_s=0.1, tty=False) as bar:
        bar.update("synth: sampling", 0.25)
        bar.update("synth: sampling", 0.5)  # the same step: no line of its own
        deadline = time.monotonic() + 30.0
        while stream.getvalue().count("\n") < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        bar.update("synth: defects", 0.75)  # a new step after the first interval: its line
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert len(lines) >= 3, lines
    assert all(line.startswith("synth: sampling 50% (") for line in lines[:-1]), lines
    assert lines[-1].startswith("synth: defects 75% (")
    count = len(lines)
    time.sleep(0.3)
    assert len(stream.getvalue().splitlines()) == count, "a line after close"


def test_a_piped_synth_prints_plain_lines_and_a_terminal_one_ends_clean(tmp_path: Path) -> None:
    """``linkwright synth`` as a user runs it: through a pipe (``| tee``), and on a
    pseudo-terminal, where its last line must not be glued onto the bar."""
    design = str(EXAMPLES / "garbage-truck" / "design.json")
    argv = [sys.executable, "-m", "linkwright", "synth", design, "--jobs", "1", "-o"]
    env = {**os.environ, "LINKWRIGHT_PROGRESS_S": "0.2"}
    piped = subprocess.run([*argv, str(tmp_path / "a")], capture_output=True, text=True, env=env)
    assert piped.returncode == 0, piped.stderr
    assert "\r" not in piped.stderr and "sampling" in piped.stderr, piped.stderr

    leader, follower = pty.openpty()
    run = subprocess.Popen([*argv, str(tmp_path / "b")], stdout=follower, stderr=follower)
    os.close(follower)
    written = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the command ended and closed its side
            break
        if not chunk:
            break
        written += chunk
    os.close(leader)
    assert run.wait(timeout=120) == 0
    text = written.decode().replace("\r\n", "\n")
    assert "\r" in text, "no bar on a terminal"
    shown = [line.rstrip() for line in _screen(text) if line.strip()]
    assert shown[-1].startswith("wrote "), shown[-3:]
    assert not any("[" in line and "%" in line for line in shown), shown
