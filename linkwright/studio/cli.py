"""``linkwright studio [DESIGN|FOLDER] [--port N] [--out WORKSPACE]``: the page and its
server on 127.0.0.1; the URL, with the session's token, is the first line on stdout;
Ctrl-C stops it (exit 130)."""

from __future__ import annotations

import argparse
import os
import re
import secrets
import socket
import sys
from pathlib import Path
from typing import Any

from linkwright.synthesis.errors import InputError, check_option

DEFAULT_WORKSPACE = Path("linkwright-studio")
HOST = "127.0.0.1"  # loopback only: the studio runs jobs and writes files for whoever asks
# The session's secret, as Jupyter's: a new one each start unless this names one (tests,
# scripts that start the studio themselves). It goes in a URL and a cookie as it is.
TOKEN_ENV = "LINKWRIGHT_STUDIO_TOKEN"
_TOKEN = re.compile(r"[A-Za-z0-9_~.-]{16,256}")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "studio",
        help="the interactive tool in the browser",
        description="Serve the studio on 127.0.0.1 and print its URL on the first line of "
        "stdout: sketch a design, synthesize, verify, fabricate, and path synthesis. "
        "Every run is a folder in the workspace (--out). The URL carries the session's token "
        f"(or set {TOKEN_ENV}); Ctrl-C stops it.",
    )
    p.add_argument(
        "target",
        nargs="?",
        type=Path,
        help="a design.json or original .xml to open, or a stage folder to show",
    )
    p.add_argument("--port", type=int, default=0, help="port (default: a free one)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=DEFAULT_WORKSPACE,
        help=f"workspace folder for the runs (default ./{DEFAULT_WORKSPACE})",
    )
    p.set_defaults(handler=_studio)


def session_token() -> str:
    """The studio's token: `TOKEN_ENV` if set (an `InputError` unless it is 16 to 256 of
    ``A-Z a-z 0-9 _ ~ . -``), else 256 random bits."""
    given = os.environ.get(TOKEN_ENV)
    if given is None:
        return secrets.token_urlsafe(32)
    if not _TOKEN.fullmatch(given):
        raise InputError(
            TOKEN_ENV, None, "must be 16 to 256 letters, digits or '_~.-' (it goes in a URL)"
        )
    return given


def _studio(args: argparse.Namespace) -> int:
    from linkwright.studio.serve import serve
    from linkwright.studio.server import create_app
    from linkwright.synthesis.design import read_design

    check_option("--port", args.port, 0, 65535)
    token = session_token()
    target: Path | None = args.target
    if target is not None:
        # Read once here so that a bad file is exit 2 before anything starts.
        read_design(target / "design.json" if target.is_dir() else target)
    workspace: Path = args.out
    if workspace.exists() and not workspace.is_dir():
        raise InputError(str(workspace), None, "is a file; the workspace must be a folder")
    try:
        workspace.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(workspace), None, f"cannot write there: {exc.strerror}") from exc
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((HOST, args.port))
    except OSError as exc:
        sock.close()
        raise InputError("--port", None, f"cannot listen on {args.port}: {exc.strerror}") from exc
    # Listening before the URL is printed: a client that connects at once waits in the
    # backlog until uvicorn serves, instead of being refused.
    sock.listen(128)
    port = sock.getsockname()[1]
    app = create_app(workspace, target, token=token)
    # The token's one appearance: the page at this address sets it as a cookie.
    print(f"http://{HOST}:{port}/?token={token}", flush=True)
    print(f"workspace {workspace.resolve()}; Ctrl-C stops the studio", file=sys.stderr, flush=True)
    try:
        serve(app, sock)  # until a signal, raised again here: exit 130, 143 or 129
    finally:
        sock.close()
    return 0
