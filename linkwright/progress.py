"""Progress on stderr that reads wherever it goes.

On a terminal: one line redrawn in place (what is being done and a bar), cleared before
the command prints its last line. Anywhere else (a pipe, ``| tee``, a log file, CI): once
the work has run a few seconds, a plain line when it moves to a new step and at least
every few seconds while it stays on one, so a long stretch is never silent, a log has no
carriage returns, and a command that ends (or fails) sooner prints only its own lines.
The interval is ``LINKWRIGHT_PROGRESS_S`` seconds where that is set.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from types import TracebackType
from typing import Any, TextIO

# Without a terminal, the longest stretch without a line.
EVERY_S = 5.0


def _interval() -> float:
    try:
        return max(0.05, float(os.environ["LINKWRIGHT_PROGRESS_S"]))
    except (KeyError, ValueError):
        return EVERY_S


_WIDTH = 30  # the bar's characters


class Progress:
    """A command's progress: `update` it as the work goes, `close` it before the last line
    (or use it as a context manager: closed on any exit, an error or Ctrl-C included)."""

    def __init__(
        self, stream: TextIO | None = None, every_s: float | None = None, tty: bool | None = None
    ) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.every_s = _interval() if every_s is None else every_s
        self.started = time.monotonic()
        self._label = ""
        self._fraction: float | None = None
        self._drawn = 0  # characters of the bar line on the terminal
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat: threading.Thread | None = None
        if not self.tty:
            self._beat = threading.Thread(target=self._heartbeat, name="progress", daemon=True)
            self._beat.start()

    def update(self, label: str, fraction: float | None = None) -> None:
        """Now doing ``label``, ``fraction`` (0-1, or None where unknown) of the way."""
        if fraction is not None:
            fraction = min(1.0, max(0.0, fraction))
        with self._lock:
            if self._stop.is_set():
                return
            moved = label != self._label
            self._label, self._fraction = label, fraction
            if self.tty:
                self._draw()
            elif moved and time.monotonic() - self.started >= self.every_s:
                self._line()

    def close(self) -> None:
        """Clear the bar (on a terminal) and stop the heartbeat; idempotent."""
        with self._lock:
            if self._stop.is_set():
                return
            self._stop.set()
            if self.tty and self._drawn:
                self.stream.write("\r" + " " * self._drawn + "\r")
                self.stream.flush()
        if self._beat is not None and self._beat is not threading.current_thread():
            self._beat.join(timeout=1.0)

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    def synth(self, stage: str, fraction: float, /, **detail: Any) -> None:
        """The synthesis's progress callback (`synthesis.synth.run.Progress`)."""
        self.update(stage, fraction)

    def _text(self) -> str:
        if self._fraction is None:
            return self._label
        filled = int(_WIDTH * self._fraction)
        bar = "#" * filled + "." * (_WIDTH - filled)
        return f"{self._label:<44.44} [{bar}] {100 * self._fraction:3.0f}%"

    def _draw(self) -> None:
        text = self._text()
        pad = max(0, self._drawn - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._drawn = len(text)

    def _line(self) -> None:
        done = "" if self._fraction is None else f" {100 * self._fraction:.0f}%"
        elapsed = time.monotonic() - self.started
        self.stream.write(f"{self._label}{done} ({elapsed:.0f} s)\n")
        self.stream.flush()

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.every_s):
            with self._lock:
                if self._label and not self._stop.is_set():
                    self._line()
