"""The studio's board of jobs (linkwright/studio/jobs.py) over a stand-in worker that obeys
or ignores a cancel: a live job replaces a live one and nothing else, a synth that stops in
place keeps its worker, and one that does not is killed with the next job sent to the fresh
worker, once."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, ClassVar

import pytest

from linkwright.studio import jobs
from linkwright.studio.jobs import Board, BusyError
from linkwright.studio.worker import Message


class _Process:
    def __init__(self) -> None:
        self.alive = True

    def is_alive(self) -> bool:
        return self.alive


class FakeWorker:
    """Runs nothing: it records what it is sent, and a cancel ends the job in place only
    when ``obeys``."""

    made: ClassVar[list[FakeWorker]] = []
    obeys: ClassVar[bool] = True

    def __init__(self, on_message: Callable[[Message], None]) -> None:
        self.on_message = on_message
        self.process = _Process()
        self.sent: list[str] = []
        self.pending: list[str] = []
        self.killed = False
        FakeWorker.made.append(self)

    def submit(self, job: str, kind: str, request: dict[str, Any], workspace: Path) -> None:
        self.sent.append(job)
        self.pending.append(job)

    def cancel(self, job: str) -> None:
        if FakeWorker.obeys and job in self.pending:
            self.pending.remove(job)
            self.on_message((job, "cancelled", {}))

    def holds(self, job: str) -> bool:
        return job in self.pending

    def kill(self) -> None:
        self.killed = True
        self.process.alive = False


def on_board(workspace: Path, play: Callable[[Board], Awaitable[None]]) -> None:
    """Run ``play`` on a started board in an event loop of its own, and stop the board."""

    async def run() -> None:
        board = Board(workspace)
        board.start()
        try:
            await play(board)
        finally:
            board.stop()

    asyncio.run(run())


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> type[FakeWorker]:
    FakeWorker.made = []
    FakeWorker.obeys = True
    monkeypatch.setattr(jobs, "Worker", FakeWorker)
    monkeypatch.setattr(jobs, "SOFT_CANCEL_S", 0.05)
    return FakeWorker


def test_a_live_job_replaces_a_live_one_and_a_cancelled_synth_keeps_its_worker(
    fake: type[FakeWorker], tmp_path: Path
) -> None:
    async def play(board: Board) -> None:
        first = await board.submit("synth", {}, live=True)
        second = await board.submit("synth", {}, live=True)
        assert first.state == "cancelled" and board.running is second
        with pytest.raises(BusyError):  # a live job that runs does not give way to a full one
            await board.submit("synth", {})
        await board.cancel(second)
        full = await board.submit("synth", {})
        with pytest.raises(BusyError):  # nor does a full one to a live one
            await board.submit("synth", {}, live=True)
        await asyncio.sleep(0.2)  # past the watchdog
        (worker,) = fake.made
        assert not worker.killed and worker.sent == [first.id, second.id, full.id]

    on_board(tmp_path, play)


def test_a_synth_that_does_not_stop_is_killed_and_the_next_job_sent_to_a_fresh_worker(
    fake: type[FakeWorker], tmp_path: Path
) -> None:
    async def play(board: Board) -> None:
        fake.obeys = False
        stuck = await board.submit("synth", {}, live=True)
        following = await board.submit("synth", {}, live=True)
        assert stuck.state == "cancelled"
        await asyncio.sleep(0.2)
        old, fresh = fake.made
        assert old.killed and not fresh.killed
        assert old.sent == [stuck.id, following.id]
        assert fresh.sent == [following.id]  # once, to the fresh worker
        assert following.worker is fresh and board.running is following

    on_board(tmp_path, play)


def test_a_job_that_is_not_synth_is_killed_at_once(fake: type[FakeWorker], tmp_path: Path) -> None:
    async def play(board: Board) -> None:
        path = await board.submit("path", {})
        await board.cancel(path)
        old, fresh = fake.made
        assert old.killed and fresh.sent == []

    on_board(tmp_path, play)
