"""The ``linkwright`` command's first lines: its signals are handled before anything heavy
is imported, so that Ctrl-C, SIGTERM or SIGHUP at any moment ends it with one line and the
exit status docs/exit-status.md gives (130, 143, 129), never a traceback.

While the command starts (its imports, which take seconds on a loaded machine, and
reading its arguments), a signal ends the process at once: nothing is written, locked or
started yet, and an exception raised inside an extension's import would surface as that
extension's error ("ImportError: initialization failed"). Once the command's work begins
(`work_begins`), a signal raises KeyboardInterrupt, `Terminated` or `HungUp` where the
process is, so that the work stops cleanly (a servo's torque off, temporary files
removed, worker processes stopped).

A stop raised in the work can land where it is lost: in code that clears every error (a
compiled library's own), or between a lock's acquire and the block that releases it (a
thread pool's own locks, which the process's exit then waits on for ever). The first was
seen in a fresh clone's CI (a synth ran on to its end), the second once in sixty SIGHUPs
sent to a synth at random moments of its start. So for the commands whose work runs on
thread pools (`GRACE_COMMANDS`), a stop also starts a grace period: if the process has not
ended `STOP_GRACE_S` after it, a daemon thread ends it with the stop's line (if not said
yet) and status.

A signal the process inherited as ignored (``nohup``, a background job of a
non-interactive shell) stays ignored, as Unix tools do; ``drive`` takes SIGINT anyway, for
the motor's sake.

Before anything heavy is imported, a command that synthesizes has the kernel read ahead the
compiled libraries it will load, where the page cache does not hold them
(`linkwright.readahead`): the disk then works while the interpreter imports.

The garbage collector waits while the command starts, too: its imports make hundreds of
thousands of objects that live as long as the process, and the collections they set off
walk them again and again (about 15 ms of a synth's 0.3 s of imports) for almost no
garbage. When the work begins, what the imports made is frozen out of later collections
and collecting resumes.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import NoReturn

from linkwright.readahead import read_ahead_for
from linkwright.synthesis.errors import HungUp, Terminated, stop_of

_RAISES: dict[int, type[KeyboardInterrupt]] = {
    signal.SIGINT: KeyboardInterrupt,
    signal.SIGTERM: Terminated,
    signal.SIGHUP: HungUp,
}
_starting = True
# The commands whose stops have a grace period (their work's threads are the kernels'; a
# path's worker processes are stopped by its own code), and its length [s]: a clean stop
# ends a synth within a chunk's time, well under a second (the tests allow 8 s at load 8).
GRACE_COMMANDS = frozenset({"synth", "design", "demo"})
STOP_GRACE_S = 10.0
# Set by a stop raised in the work of a command with a grace period: (status, words).
_raised: list[tuple[int, str]] = []
_raised_event = threading.Event()
_told = False  # the stop's line has been said
# Whether `run` holds the garbage collector until the work begins: only the command's own
# process, not an in-process caller of `linkwright.cli.main`.
_collector_held = False
_own_process = False  # `run` is this process's entry (not an in-process caller of the CLI)


def _named() -> str | None:
    """The command's first word, if it is not an option."""
    return next((a for a in sys.argv[1:2] if not a.startswith("-")), None)


def _command_name() -> str:
    named = _named()
    return f"linkwright {named}" if named else "linkwright"


def _stop(signum: int, frame: FrameType | None) -> None:
    stop = _RAISES[signum]()
    if not _starting:
        if not _raised:
            _raised.append(stop_of(stop))
            _raised_event.set()  # the grace period starts, where the command has one
        raise stop
    _end(*stop_of(stop))


def _end(status: int, words: str | None) -> NoReturn:
    """End the process at once with ``status``, after the line ``words`` (None: none)."""
    if words is not None:
        try:
            sys.stderr.write(f"{_command_name()}: {words}\n")
            sys.stderr.flush()
        except (OSError, ValueError):  # the terminal is gone (SIGHUP): nothing to tell
            pass
    os._exit(status)


def install_stops() -> None:
    """Ctrl-C, SIGTERM and SIGHUP stop the command (`_stop`), unless inherited ignored."""
    for signum in _RAISES:
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, _stop)


def stop_told() -> None:
    """The command has said its stop's line (the grace period's end then says none)."""
    global _told
    _told = True


def _grace() -> None:
    """Wait for a stop raised in the work; if the process still runs `STOP_GRACE_S` after
    it, end it with the stop's line and status."""
    _raised_event.wait()
    time.sleep(STOP_GRACE_S)
    status, words = _raised[0]
    _end(status, None if _told else words)


def work_begins() -> None:
    """From here a signal raises where the process is, for the work to stop cleanly; and
    the garbage collector, held by `run` while the command imported its modules, runs
    again, over what the work makes. A command with a grace period (`GRACE_COMMANDS`) gets
    its waiting thread here, before its work starts any other."""
    global _starting, _collector_held
    if _own_process and _named() in GRACE_COMMANDS:
        threading.Thread(target=_grace, name="stop-grace", daemon=True).start()
    _starting = False
    if _collector_held:
        _collector_held = False
        gc.freeze()
        gc.enable()


def run() -> NoReturn:
    """The ``linkwright`` command (and ``python -m linkwright``)."""
    global _collector_held, _own_process
    _own_process = True
    install_stops()
    if gc.isenabled():
        gc.disable()
        _collector_held = True
    read_ahead_for(_named())
    from linkwright.cli import run as command

    command()
    raise AssertionError("the command returns by sys.exit")  # pragma: no cover
