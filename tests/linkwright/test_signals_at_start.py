"""A signal at any moment of a command's start-up (its imports take seconds on a loaded
machine): one line, the exit status of docs/exit-status.md, no traceback (issue 26, item 10: a
KeyboardInterrupt traceback, "ImportError: initialization failed", a bare -15)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
STOPS = [
    (signal.SIGINT, 130, "interrupted"),
    (signal.SIGTERM, 143, "terminated (SIGTERM)"),
    (signal.SIGHUP, 129, "hung up (SIGHUP)"),
]


def _catches(pid: int, signum: int) -> bool:
    """True once process ``pid`` has a handler of its own for ``signum`` (Linux's
    /proc/PID/status SigCgt): the command's first lines have run."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) >> (signum - 1) & 1)


@pytest.mark.parametrize("after_s", [0.0, 0.05, 0.2, 0.5])
@pytest.mark.parametrize(("signum", "status", "word"), STOPS)
def test_a_signal_during_start_up_is_one_line_and_its_status(
    tmp_path: Path, signum: int, status: int, word: str, after_s: float
) -> None:
    design = ROOT / "examples" / "power-shovel" / "design.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "linkwright", "synth", str(design), "-o", str(tmp_path / "o")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A background job of a non-interactive shell (a CI run) inherits SIGINT ignored.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    give_up = time.monotonic() + 120.0  # the interpreter's own start, at load 8
    while not _catches(proc.pid, signal.SIGTERM):
        assert proc.poll() is None and time.monotonic() < give_up, proc.communicate()
        time.sleep(0.005)
    time.sleep(after_s)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert "Traceback" not in err and "Error" not in err, err  # an import's, surfacing
    assert err.strip().endswith(word) and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


# A stop raised in a synth's work and then lost (`lost`: caught by code that clears every
# error; `hung`: said, then the exit waits on a lock for ever), as `entry.run` sets it up.
LOST_STOP = """
import os, signal, sys, time
sys.argv = ["linkwright", "synth"]
from linkwright import entry
entry._own_process = True
entry.install_stops()
entry.work_begins()
try:
    os.kill(os.getpid(), signal.SIGHUP)
    time.sleep(5)
except BaseException:
    if sys.argv[-1] == "hung":
        print("linkwright synth: hung up (SIGHUP)", file=sys.stderr, flush=True)
        entry.stop_told()
time.sleep(120)
"""


@pytest.mark.parametrize("how", ["lost", "hung"])
def test_a_stop_lost_in_the_work_ends_the_process_after_its_grace(how: str) -> None:
    """Its status and one line, `STOP_GRACE_S` after the signal, not the work's end or never."""
    from linkwright.entry import STOP_GRACE_S

    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", LOST_STOP, how], capture_output=True, text=True, timeout=100
    )
    assert done.returncode == 129, done.stderr
    assert done.stderr.splitlines() == ["linkwright synth: hung up (SIGHUP)"]
    assert time.monotonic() - t0 >= STOP_GRACE_S
