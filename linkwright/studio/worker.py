"""The studio's worker: one warm process that runs the jobs, one at a time, so that no
synthesis ever runs in the server's event loop and a cancel always stops the work.

The process is spawned (not forked from a server with threads), loads the compiled
kernels before its first job (`work.warm_up`), and leads a process group of its own. A
synth job is cancelled in place: its next progress report raises (`Worker.cancel`), and
the warm worker takes the next job at once, as the live loop needs. Any other job, or a
synth that does not stop soon enough, is killed with its group (path synthesis's
portfolio processes with it), and a fresh worker starts warming at once. Messages go over
two one-way pipes, each with one writer, so a killed worker can leave no lock held: the
reader sees the pipe close.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

# (job id, event, data): event is "progress", "done", "failed", "cancelled"; ("",
# "compiling", {"notice": text}) before a compile of the kernels (once after an install, if
# it did not compile them), ("", "ready", {}) once warm.
Message = tuple[str, str, dict[str, Any]]
FINAL = ("done", "failed", "cancelled")
# The jobs that stop in place when cancelled: synthesis reports progress every block of
# samples and every filter iteration (a few hundredths of a second apart), and its
# callbacks run in the worker's main thread. Path synthesis's come from a clock thread.
SOFT_CANCEL = frozenset({"synth"})
_PARENT_CHECK_S = 1.0


class _Cancelled(BaseException):
    """Raised in a job's progress report once the job is cancelled: a BaseException, as
    KeyboardInterrupt is, so that no ``except Exception`` on the way swallows it."""


def _serve(requests: Connection, events: Connection, parent: int, cancelled: Any) -> None:
    """The worker process: warm up, then run each job it is sent until the pipe closes
    or the server is gone. ``cancelled`` (shared memory) holds the serial number of the
    last job cancelled: that job, and every one before it, stops at its next report."""
    os.setsid()  # a process group of its own: Ctrl-C in the terminal reaches the server only
    from linkwright.studio import work
    from linkwright.synthesis.errors import LinkwrightError

    lock = threading.Lock()  # path's progress comes from a clock thread too

    def send(message: Message) -> None:
        with lock:
            events.send(message)

    try:
        from linkwright.kernels import compile_notice, ensure_kernels, kernels_ready

        if not kernels_ready():
            send(("", "compiling", {"notice": compile_notice()}))
            log(compile_notice())
            ensure_kernels(say=None)
        work.warm_up()
    except Exception:
        traceback.print_exc()  # the jobs will say what is wrong
    send(("", "ready", {}))
    while True:
        if not requests.poll(_PARENT_CHECK_S):
            if os.getppid() != parent:
                return  # the server died without stopping us
            continue
        try:
            job, serial, kind, request, workspace = requests.recv()
        except EOFError:
            return
        if serial <= cancelled.value:
            send((job, "cancelled", {}))  # cancelled while it waited in the pipe
            continue

        def emit(
            event: str, data: dict[str, Any], job: str = job, serial: int = serial, kind: str = kind
        ) -> None:
            if event == "progress" and kind in SOFT_CANCEL and serial <= cancelled.value:
                raise _Cancelled
            send((job, event, data))

        try:
            result = work.JOBS[kind](request, Path(workspace), emit)
        except _Cancelled:
            send((job, "cancelled", {}))
            continue
        except LinkwrightError as exc:
            emit("failed", {"message": str(exc), "status": exc.exit_status})
        except Exception as exc:
            traceback.print_exc()
            emit(
                "failed",
                {
                    "message": f"internal error: {type(exc).__name__}: {exc}; please report it "
                    "with the design (the traceback is on the studio's terminal)",
                    "status": 3,
                },
            )
        else:
            emit("done", {"result": result})


class Worker:
    """The parent's handle on one worker process.

    ``on_message(message)`` is called on a reader thread for every message, and with
    ``(job, "died", {"exitcode": n})`` if the process ends while a job runs; the owner
    hands it to its event loop.
    """

    def __init__(self, on_message: Callable[[Message], None]) -> None:
        ctx = mp.get_context("spawn")
        self._on_message = on_message
        requests_in, self._requests = ctx.Pipe(duplex=False)
        self._events, events_out = ctx.Pipe(duplex=False)
        # One writer (this process), one reader: an aligned 64-bit store needs no lock.
        self._cancelled = ctx.RawValue("q", 0)
        self._serials: dict[str, int] = {}
        self.process = ctx.Process(
            target=_serve,
            args=(requests_in, events_out, os.getpid(), self._cancelled),
            name="linkwright-studio-worker",
            # Not daemonic: path synthesis starts processes of its own, which a daemonic
            # process may not. `kill` stops it; a worker whose server died stops itself.
        )
        self.process.start()
        requests_in.close()
        events_out.close()
        # The jobs sent and not yet ended, in order: a cancelled synth may still be
        # finishing its report when the next job is sent behind it.
        self.pending: list[str] = []
        self._lock = threading.Lock()
        self._stopping = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def submit(self, job: str, kind: str, request: dict[str, Any], workspace: Path) -> None:
        """Send a job (blocks while the pipe is full: call it off the event loop)."""
        with self._lock:
            serial = self._serials[job] = len(self._serials) + 1
            self.pending.append(job)
        self._requests.send((job, serial, kind, request, str(workspace)))

    def cancel(self, job: str) -> None:
        """Stop ``job`` (and any job sent before it) at its next progress report; a job
        of a kind not in `SOFT_CANCEL` goes on until `kill`."""
        serial = self._serials.get(job)
        if serial is not None and serial > self._cancelled.value:
            self._cancelled.value = serial

    def holds(self, job: str) -> bool:
        """Whether ``job`` was sent and has not ended."""
        with self._lock:
            return job in self.pending

    def _read(self) -> None:
        while True:
            try:
                message: Message = self._events.recv()
            except (EOFError, OSError):
                break
            if message[1] in FINAL:
                with self._lock:
                    if message[0] in self.pending:
                        self.pending.remove(message[0])
            self._on_message(message)
        with self._lock:
            last = self.pending[-1] if self.pending else None
        if not self._stopping and last is not None:
            self.process.join(timeout=1.0)
            self._on_message((last, "died", {"exitcode": self.process.exitcode}))

    def kill(self) -> None:
        """Stop the worker and everything it started, now."""
        self._stopping = True
        pid = self.process.pid
        if pid is not None and self.process.is_alive():
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                self.process.kill()
        self.process.join(timeout=5.0)
        self._requests.close()
        self._reader.join(timeout=5.0)
        self._events.close()


def log(text: str) -> None:
    print(f"linkwright studio: {text}", file=sys.stderr, flush=True)
