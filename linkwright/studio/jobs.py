"""The studio's jobs as the server sees them: one running at a time in the worker, each
with the log of its events for the page's event stream (replayed from the start, so a
page that connects late misses nothing). A live job (the page's quick synthesis while a
pose or a region is dragged) replaces the live job running before it."""

from __future__ import annotations

import asyncio
import itertools
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from linkwright.studio.worker import FINAL, SOFT_CANCEL, Message, Worker, log
from linkwright.synthesis.fileio import finite_json

_KEEPALIVE_S = 15.0
# How long a job cancelled in place (`worker.SOFT_CANCEL`) may take to stop before its
# worker is killed: its reports come a few hundredths of a second apart, and a kill costs
# the next job the worker's warm-up (a second or two).
SOFT_CANCEL_S = 2.0


class BusyError(Exception):
    """A job is running; the message names it."""


@dataclass
class Job:
    id: str
    kind: str
    request: dict[str, Any] = field(default_factory=dict, repr=False)  # as checked
    live: bool = False  # a live job: the next live job replaces it
    worker: Worker | None = field(default=None, repr=False)  # the worker it was sent to
    state: str = "running"  # running, done, failed, cancelled
    events: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    changed: asyncio.Event = field(default_factory=asyncio.Event)

    def add(self, event: str, data: dict[str, Any]) -> None:
        if self.state != "running":
            return  # a cancelled job's last messages, still in the pipe
        self.events.append((event, data))
        if event in FINAL:
            self.state = event
        self.changed.set()
        self.changed = asyncio.Event()

    def status(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "job": self.id,
            "kind": self.kind,
            "live": self.live,
            "state": self.state,
        }
        progress = [d for e, d in self.events if e == "progress"]
        out["progress"] = progress[-1] if progress else None
        for event, data in self.events:
            if event == "done":
                out["result"] = data["result"]
            elif event == "failed":
                out["error"] = data
        return out

    async def stream(self) -> AsyncIterator[str]:
        """The job's events as server-sent events, from the first, until its last."""
        import json

        sent = 0
        while True:
            while sent < len(self.events):
                event, data = self.events[sent]
                sent += 1
                yield f"event: {event}\ndata: {json.dumps(data, allow_nan=False)}\n\n"
            if self.state in FINAL:
                return
            waiter = self.changed
            try:
                await asyncio.wait_for(waiter.wait(), _KEEPALIVE_S)
            except TimeoutError:
                yield ": still working\n\n"


class Board:
    """The jobs of one server and the worker that runs them."""

    def __init__(self, workspace: Path) -> None:
        self.workspace = workspace
        self.jobs: dict[str, Job] = {}
        self._ids = itertools.count(1)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._worker: Worker | None = None
        self.running: Job | None = None
        self.ready = False  # the worker has loaded the kernels
        self.compiling: str | None = None  # what the worker is compiling, said once
        self._stopped = False  # for good: the studio is stopping
        self._watchdogs: set[asyncio.Task[None]] = set()

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._worker = Worker(self._from_worker)

    def _from_worker(self, message: Message) -> None:
        assert self._loop is not None
        self._loop.call_soon_threadsafe(self._dispatch, message)

    def _dispatch(self, message: Message) -> None:
        job_id, event, data = message
        if event == "ready":
            self.ready = True
            self.compiling = None
            return
        if event == "compiling":
            self.compiling = str(data.get("notice", "compiling the synthesis kernels"))
            return
        job = self.jobs.get(job_id)
        if job is None:
            return
        if event == "died":
            event, data = (
                "failed",
                {
                    "message": f"the worker process died (exit code {data['exitcode']}) "
                    "running this job; a fresh one is starting: try again",
                    "status": 3,
                },
            )
            self._restart()
        if "result" in data or event == "progress":
            data = finite_json(data)
        job.add(event, data)
        if job.state != "running" and self.running is job:
            self.running = None

    async def submit(self, kind: str, request: dict[str, Any], live: bool = False) -> Job:
        """Start a job; a ``live`` one cancels a live job that runs (any other job that
        runs is a `BusyError`)."""
        if self._stopped:
            raise BusyError("the studio is stopping")
        if self.running is not None and live and self.running.live:
            await self.cancel(self.running)
        if self.running is not None:
            raise BusyError(
                f"job {self.running.id} ({self.running.kind}) is running: wait for it or "
                "cancel it first; the studio runs one job at a time"
            )
        assert self._worker is not None
        job = Job(f"j{next(self._ids)}", kind, request, live, self._worker)
        self.jobs[job.id] = job
        self.running = job
        # A big design could fill the pipe while the worker warms up: off the event loop.
        await asyncio.to_thread(self._worker.submit, job.id, kind, request, self.workspace)
        return job

    async def cancel(self, job: Job) -> None:
        """End ``job`` now as far as its clients see: a synth stops in place in the warm
        worker (killed after `SOFT_CANCEL_S` if it has not), anything else is killed."""
        if job.state != "running":
            return
        job.add("cancelled", {})
        self.running = None
        worker = self._worker
        if job.kind in SOFT_CANCEL and worker is not None and worker.process.is_alive():
            worker.cancel(job.id)
            watchdog = asyncio.get_running_loop().create_task(self._stop_or_kill(job, worker))
            self._watchdogs.add(watchdog)
            watchdog.add_done_callback(self._watchdogs.discard)
        else:
            await asyncio.to_thread(self._restart)

    async def _stop_or_kill(self, job: Job, worker: Worker) -> None:
        """Kill ``worker`` if it still runs ``job`` after `SOFT_CANCEL_S`, and send the job
        that waited behind it to the fresh worker."""
        await asyncio.sleep(SOFT_CANCEL_S)
        if self._stopped or self._worker is not worker or not worker.holds(job.id):
            return
        log(f"job {job.id} did not stop within {SOFT_CANCEL_S:g} s of its cancel")
        await asyncio.to_thread(self._restart)
        waiting, fresh = self.running, self._worker
        if waiting is not None and waiting.worker is worker and fresh is not None:
            waiting.worker = fresh
            await asyncio.to_thread(
                fresh.submit, waiting.id, waiting.kind, waiting.request, self.workspace
            )

    def _restart(self) -> None:
        self.ready = False
        if self._worker is not None:
            self._worker.kill()
        if self._stopped:
            self._worker = None
            return
        log("worker stopped; a fresh one is warming up")
        self._worker = Worker(self._from_worker)

    def stop(self) -> None:
        """Cancel the running job and kill the worker's process group, for good (again: a
        no-op)."""
        self._stopped = True
        if self.running is not None:
            self.running.add("cancelled", {})
            self.running = None
        if self._worker is not None:
            self._worker.kill()
            self._worker = None
