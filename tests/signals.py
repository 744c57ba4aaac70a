"""Stopping a real ``linkwright`` process with a signal, as a user's Ctrl-C or a
supervisor's SIGTERM would."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

# (signal, exit status, the end of the one line it prints)
STOPS = [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated (SIGTERM)")]


def stop_after(argv: list[str], signum: int, after_s: float) -> tuple[int, str, float]:
    """Run ``python -m linkwright ARGV``, send ``signum`` after ``after_s``; its exit
    status, its stderr and how long it took to exit after the signal."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "linkwright", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A background job of a non-interactive shell (a CI run) inherits SIGINT ignored.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(after_s)
    assert proc.poll() is None, proc.communicate()
    sent = time.perf_counter()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, time.perf_counter() - sent
