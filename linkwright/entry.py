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
# Whether `run` holds the garbage collector until the work begins: only the command's own
# process, not an in-process caller of `linkwright.cli.main`.
_collector_held = False


def _named() -> str | None:
    """The command's first word, if it is not an option."""
    return next((a for a in sys.argv[1:2] if not a.startswith("-")), None)


def _command_name() -> str:
    named = _named()
    return f"linkwright {named}" if named else "linkwright"


def _stop(signum: int, frame: FrameType | None) -> None:
    stop = _RAISES[signum]()
    if not _starting:
        raise stop
    status, words = stop_of(stop)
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


def work_begins() -> None:
    """From here a signal raises where the process is, for the work to stop cleanly; and
    the garbage collector, held by `run` while the command imported its modules, runs
    again, over what the work makes."""
    global _starting, _collector_held
    _starting = False
    if _collector_held:
        _collector_held = False
        gc.freeze()
        gc.enable()


def run() -> NoReturn:
    """The ``linkwright`` command (and ``python -m linkwright``)."""
    global _collector_held
    install_stops()
    if gc.isenabled():
        gc.disable()
        _collector_held = True
    read_ahead_for(_named())
    from linkwright.cli import run as command

    command()
    raise AssertionError("the command returns by sys.exit")  # pragma: no cover
