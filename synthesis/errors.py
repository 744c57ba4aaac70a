"""The exception tree of linkwright.

One root, `LinkwrightError`, with a subclass per kind of failure. The command
line maps `InputError` (bad input or usage) to exit status 2 and every other
`LinkwrightError` (the work ran, and its answer is no) to exit status 1.
"""

from __future__ import annotations


class LinkwrightError(Exception):
    """Root of every error linkwright raises on purpose."""

    exit_status: int = 1


class InputError(LinkwrightError):
    """A file, a field or a command-line argument is not acceptable.

    The message names the source (a file path or ``--option``) and, where there
    is one, the path of the offending field, e.g.
    ``examples/wall-bed/design.json: moving_bodies[1].poses[2].x: expected a
    finite number, got 'abc'``.
    """

    exit_status = 2

    def __init__(self, source: str, field: str | None, message: str) -> None:
        self.source = source
        self.field = field
        self.reason = message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")


class DesignError(InputError):
    """A ``design.json`` is malformed or describes an impossible problem."""


class LinkageError(InputError):
    """A ``linkage.json`` is malformed, or its graph is not a 1-DOF mechanism."""


class CurveError(InputError):
    """A curve file (``curve.json`` or SVG) for path synthesis is malformed."""


class AssemblyError(LinkwrightError):
    """A linkage cannot be assembled at some crank angle (a loop does not close)."""


class NoSolutionError(LinkwrightError):
    """The work ran, and found no answer (no valid linkage, a failed check)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C (every path that stops cleanly on a
    Ctrl-C, the servo's torque-off included, stops the same way), reported as itself."""


class HungUp(Terminated):
    """SIGHUP (the terminal or the ssh session closed), stopping a command as SIGTERM
    does; exit 129."""


# What each stop is, as a command reports it: its exit status and the end of its one line.
STOPPED = {HungUp: (129, "hung up (SIGHUP)"), Terminated: (143, "terminated (SIGTERM)")}
INTERRUPTED = (130, "interrupted")


def stop_of(exc: KeyboardInterrupt) -> tuple[int, str]:
    """The exit status and the words of a stop (Ctrl-C, SIGTERM, SIGHUP)."""
    for kind, stop in STOPPED.items():
        if isinstance(exc, kind):
            return stop
    return INTERRUPTED


# Threads or processes one --jobs may ask for.
MAX_JOBS = 256


def check_option(option: str, value: float | None, low: float, high: float) -> None:
    """`InputError` naming ``option`` unless ``value`` (None: not given) is finite and in
    ``[low, high]``: one number on a command line must not ask for unbounded work."""
    if value is not None and not low <= value <= high:  # also False for NaN
        raise InputError(option, None, f"must be in [{low:g}, {high:g}], got {value:g}")
