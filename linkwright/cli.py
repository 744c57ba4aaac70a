"""The ``linkwright`` command line: argument parsing and printing over library calls.

Every command of DESIGN.md is listed; stages register their own subcommands
(``<stage>.cli.register``). Exit status: 0 success, 1 the work ran and its
answer is no, 2 bad input or usage, each failure on one line.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import NoReturn

from linkwright import __version__, entry
from linkwright.synthesis.errors import LinkwrightError, Terminated, stop_of

# Each stage's command line, in the order of the pipeline: the module whose
# ``register(subparsers)`` adds the subcommands listed. Registering imports nothing heavy
# (numpy, MuJoCo, trimesh, numba, ...): each handler imports its stage when it runs, so
# that ``--help`` is quick (tests/linkwright/test_light_start.py,
# benchmarks/light_start.py). A command line that names its command imports only that
# command's stage (`build_parser`): a synth pays for none of the others' modules.
STAGES: dict[str, tuple[str, ...]] = {
    "linkwright.synthesis.cli": ("simulate", "synth", "import"),
    "linkwright.sim.cli": ("verify",),
    "linkwright.fabrication.cli": ("fabricate",),
    "linkwright.rig.cli": ("drive", "virtual-servo"),
    "linkwright.pipeline": ("design", "demo", "report", "examples"),
    "linkwright.synthesis.path.cli": ("path",),
    "linkwright.studio.cli": ("studio",),
    "linkwright.batch": ("batch",),
}
COMMANDS = frozenset(c for commands in STAGES.values() for c in commands)


# The commands that run motion synthesis in this process: where the install did not compile
# its kernels, the first synthesis compiles them all, saying so once.
KERNEL_COMMANDS = ("synth", "design", "demo")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``linkwright`` command line: every stage's subcommands; or, where ``command``
    names one of them, only that command's stage (the others' modules stay unimported)."""
    parser = argparse.ArgumentParser(
        prog="linkwright",
        description="From a sketch of rigid bodies and key poses to a printed, "
        "servo-driven planar linkage.",
    )
    parser.add_argument("--version", action="version", version=f"linkwright {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    for module, commands in STAGES.items():
        if command not in COMMANDS or command in commands:
            importlib.import_module(module).register(sub)
    return parser


def named_command(argv: Sequence[str]) -> str | None:
    """The command that ``argv`` (the words after ``linkwright``) names, if its first word
    is one; None otherwise (an option first, such as ``--help``, or a misspelt command,
    which argparse answers with the list of every command)."""
    first = argv[0] if argv else None
    return first if first in COMMANDS else None


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def process_started() -> float:
    """When this process started, as a time.monotonic() value: from Linux's
    /proc/self/stat (in clock ticks after boot, 10 ms), or now where it cannot be read."""
    now = time.monotonic()
    try:
        stat = Path("/proc/self/stat").read_text()
        ticks = int(stat.rsplit(")", 1)[1].split()[19])  # field 22, starttime
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return now
    return now - age if 0.0 <= age < 3600.0 else now


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command of ``argv`` (default: this process's command line, whose clock
    started with the process: time limits count from there, imports included)."""
    started = time.monotonic()
    if argv is None:
        started = process_started()
    words = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(named_command(words)).parse_args(words)
    args.started = started
    # SIGTERM stops a command as Ctrl-C does (exit 143 rather than 130). Only the main
    # thread of the main interpreter may set handlers: in-process callers elsewhere keep
    # theirs.
    previous = None
    main_thread = threading.current_thread() is threading.main_thread()
    # (The command's own process already has its handlers: `linkwright.entry`.)
    if main_thread and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _handle(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


# The commands whose work is all in this process and done when `main` returns, every file
# written and closed: their process ends without the interpreter's teardown (`_end_now`).
ENDS_AT_ONCE = frozenset({"synth", "simulate", "import"})


def run() -> NoReturn:
    """The ``linkwright`` command: `main` on ``sys.argv``, then exit with its status.

    What is left is frozen out of the garbage collector first: the interpreter's
    collections at exit walk the whole heap, numba's compiled kernels and type tables
    included (about 0.4 s after a synth), for objects that the process's end frees anyway.
    """
    status = main()
    if "manifold3d" in sys.modules:
        # Cycles that hold manifold3d's solids (a failure's traceback, matplotlib's figures)
        # are collected first: its binding lists each solid alive at exit as leaked.
        gc.collect()
    gc.freeze()  # also time a command's time limit counts: 0.5 s at exit when loaded
    if named_command(sys.argv[1:]) in ENDS_AT_ONCE:
        _end_now(status)
    sys.exit(status)


def _end_now(status: int) -> NoReturn:
    """End the process with ``status`` as the interpreter's exit does, less its teardown.

    The exit's steps that anyone can see are taken: the threads are joined (a synthesis's
    idle worker pool), the ``atexit`` functions run, stdout and stderr are flushed (a
    failed flush is exit status 120, as Python's own). What is left out is freeing every
    module and object one by one (NumPy's, shapely's, SCIP's), which the end of the
    process does at once: 5-15 ms of a synth's process, more on a loaded machine.
    """
    threading._shutdown()  # type: ignore[attr-defined]
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # the reader is gone, or the stream was closed
            status = status or 120
    os._exit(status)


# What each command's handler imports, imported before its work begins: a signal during
# these imports ends the process at once (`linkwright.entry`), instead of surfacing inside
# an extension's import as its error.
_PRELOAD = {
    "synth": ("linkwright.synthesis.synth.run", "linkwright.synthesis.stage"),
    "simulate": ("linkwright.synthesis.motion", "linkwright.synthesis.stage"),
    "import": ("linkwright.synthesis.design_xml",),
    "verify": ("linkwright.sim.verify", "linkwright.sim.stage"),
    "fabricate": ("linkwright.fabrication.pipeline", "linkwright.fabrication.export"),
    "path": ("linkwright.synthesis.path.portfolio", "linkwright.synthesis.path.stage"),
    "drive": ("linkwright.rig.session",),
    "virtual-servo": ("linkwright.rig.virtual_servo",),
    "studio": ("linkwright.studio.server", "uvicorn"),
    "batch": ("distributed", "linkwright.synthesis.synth.run"),
}
for _command in ("design", "demo"):
    _PRELOAD[_command] = (
        *_PRELOAD["synth"],
        *_PRELOAD["verify"],
        *_PRELOAD["fabricate"],
        "linkwright.report",
    )


def _begin(command: str) -> None:
    """Import what ``command`` works with, then let signals stop its work cleanly."""
    for module in _PRELOAD.get(command, ()):
        importlib.import_module(module)
    entry.work_begins()


def _handle(args: argparse.Namespace) -> int:
    try:
        _begin(args.command)
        if args.command in KERNEL_COMMANDS:
            from linkwright.kernels import install_cold_start_hook

            install_cold_start_hook()
        status: int = args.handler(args)
    except LinkwrightError as exc:
        print(f"linkwright {args.command}: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt as exc:  # Ctrl-C, and SIGTERM and SIGHUP (`entry`)
        status, words = stop_of(exc)
        print(f"linkwright {args.command}: {words}", file=sys.stderr)
        entry.stop_told()
        return status
    except BrokenPipeError:
        # The reader of stdout went away (`| head`): nothing left to say, and no traceback.
        sys.stderr.close()
        return 1
    except Exception as exc:
        stop = _stop_under(exc)
        if stop is not None:
            # The stop landed inside a lock's or a condition's own code (a thread pool's
            # wait), which then failed on its way out ("cannot release un-acquired lock"):
            # it is the stop, not a bug.
            status, words = stop_of(stop)
            print(f"linkwright {args.command}: {words}", file=sys.stderr)
            entry.stop_told()
            return status
        # A bug, not bad input nor a "no": exit 3, so that a script can tell the three apart.
        hint = "; run again with LINKWRIGHT_TRACEBACK=1 for the traceback"
        if os.environ.get("LINKWRIGHT_TRACEBACK"):
            traceback.print_exc()
            hint = ""
        print(
            f"linkwright {args.command}: internal error: {type(exc).__name__}: {exc}{hint}; "
            "please report it with the command and its input files",
            file=sys.stderr,
        )
        return 3
    return status


def _stop_under(exc: BaseException) -> KeyboardInterrupt | None:
    """The stop (Ctrl-C, SIGTERM, SIGHUP) that ``exc`` was raised while handling, if any."""
    seen: set[int] = set()
    under = exc.__context__
    while under is not None and id(under) not in seen:
        if isinstance(under, KeyboardInterrupt):
            return under
        seen.add(id(under))
        under = under.__context__
    return None


if __name__ == "__main__":
    run()
