"""Stopping a real ``linkwright`` process with a signal, as a user's Ctrl-C or a
supervisor's SIGTERM would."""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

# (signal, exit status, the end of the one line it prints)
STOPS = [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated (SIGTERM)")]
# How long a stopped command may take to exit. On an idle machine it takes well under a
# second (docs/exit-status.md says "a second or two"); on a loaded one (load 8 on 2 cores: a
# quarter of a core each) the same work takes four times as long, and more while the
# scheduler catches up: the bound is that, not the idle figure. A command that does not
# hear the signal runs on for its whole work (15 s and more here), far past it.
# The bound holds at any load a CI run meets, so the tests that use it run in the suite's
# parallel part, not alone: with two CPU-bound processes and the other worker beside them
# (load 17) every one stopped within it (benchmarks/RESULTS.md, 2026-12-24 10:13 UTC).
STOP_BOUND_S = 8.0
# The longest a command may take to reach its work (imports, reading, the kernels loaded)
# before the test gives up on it: minutes of margin on a loaded machine.
_START_BOUND_S = 120.0


def _locked(folder: Path) -> bool:
    """True if another process holds ``folder``'s lock (`synthesis.fileio.folder_lock`)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases a lock taken here
    return False


def stop_after(
    argv: list[str], signum: int, after_s: float, working_in: Path | None = None
) -> tuple[int, str, float]:
    """Run ``python -m linkwright ARGV``, send ``signum`` ``after_s`` after it is at work;
    its exit status, its stderr and how long it took to exit after the signal.

    At work: with ``working_in`` (an output folder, made empty here if it does not exist),
    once the command holds that folder's lock, which it takes after its imports and its
    input are read, however long a loaded machine takes for those; without it, at once.
    """
    if working_in is not None:
        working_in.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [sys.executable, "-m", "linkwright", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A background job of a non-interactive shell (a CI run) inherits SIGINT ignored.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    if working_in is not None:
        give_up = time.monotonic() + _START_BOUND_S
        while not _locked(working_in):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < give_up, f"{argv[0]} never took {working_in}"
            time.sleep(0.05)
    time.sleep(after_s)
    assert proc.poll() is None, proc.communicate()
    sent = time.perf_counter()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, time.perf_counter() - sent
