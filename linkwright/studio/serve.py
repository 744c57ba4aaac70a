"""Running the studio's application on uvicorn until a signal stops it: within a second
of Ctrl-C or SIGTERM whatever its clients hold open, its worker and the worker's
processes ended first, and then the signal's own exit (130, 143) as for every command."""

from __future__ import annotations

import contextlib
import logging
import signal
import socket
from collections.abc import Iterator
from types import FrameType

import uvicorn
from starlette.applications import Starlette

from linkwright.studio.jobs import Board

# How long requests still open may take to finish once the studio is told to stop (whole
# seconds, uvicorn's unit): on the loopback a response is written in milliseconds, so what
# is left after this is a client that holds a request open (half a body sent), and that is
# not waited for.
GRACE_S = 1
_STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class _Server(uvicorn.Server):
    """uvicorn's server, which ends the studio's job before its connections, stops on
    SIGHUP as on SIGTERM (uvicorn takes only those two), and leaves a stop signal that the
    command inherited ignored (``nohup``) ignored."""

    def __init__(self, config: uvicorn.Config, board: Board) -> None:
        super().__init__(config)
        self.board = board
        self.ignored = {s for s in _STOPS if signal.getsignal(s) is signal.SIG_IGN}

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        hangup = signal.getsignal(signal.SIGHUP)
        if hangup is not signal.SIG_IGN:
            signal.signal(signal.SIGHUP, self.handle_exit)
        with super().capture_signals():
            try:
                yield
            finally:
                # Given back before uvicorn raises the signals it caught again on its way
                # out, so that a SIGHUP is then the command's own (`linkwright.entry`).
                signal.signal(signal.SIGHUP, hangup)

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if sig not in self.ignored:
            super().handle_exit(sig, frame)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        # The running job is cancelled and the worker's process group killed first: its
        # event streams then end (`cancelled`) instead of holding their connections open,
        # and the worker stops whatever the clients do.
        self.board.stop()
        await super().shutdown(sockets)


class _NoCancelNotice(logging.Filter):
    """uvicorn says ERROR when it drops the requests left after `GRACE_S`: for the studio
    that is how a stop goes (`guard.Guard` answers them 503), not an error."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "timeout graceful shutdown exceeded" not in record.getMessage()


def serve(app: Starlette, sock: socket.socket) -> None:
    """Serve ``app`` (`server.create_app`) on ``sock`` (bound and listening) until a signal
    stops it; the signal is then raised again, as KeyboardInterrupt or `Terminated`
    (`linkwright.entry`), once the worker is stopped."""
    board: Board = app.state.board
    config = uvicorn.Config(
        app,
        log_level="warning",
        timeout_graceful_shutdown=GRACE_S,
        # The page's event streams end with their jobs; no proxy sits in front.
        proxy_headers=False,
    )
    logging.getLogger("uvicorn.error").addFilter(_NoCancelNotice())
    server = _Server(config, board)
    try:
        server.run(sockets=[sock])
    finally:
        board.stop()  # however it ended
    if not server.started:
        raise RuntimeError("the studio's server did not start (its error is above)")
