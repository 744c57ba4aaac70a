"""``linkwright studio [DESIGN|FOLDER] [--port N] [--out WORKSPACE]``: the page and its
server on 127.0.0.1; the URL is the first line on stdout, Ctrl-C stops it."""

from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path
from typing import Any

from linkwright.synthesis.errors import InputError, check_option

DEFAULT_WORKSPACE = Path("linkwright-studio")
HOST = "127.0.0.1"  # loopback only: the studio runs jobs and writes files for whoever asks


def register(sub: Any) -> None:
    p = sub.add_parser(
        "studio",
        help="the interactive tool in the browser",
        description="Serve the studio on 127.0.0.1 and print its URL on the first line of "
        "stdout: sketch a design, synthesize, verify, fabricate, and path synthesis. "
        "Every run is a folder in the workspace (--out). Ctrl-C stops it.",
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


def _studio(args: argparse.Namespace) -> int:
    import uvicorn

    from linkwright.studio.server import create_app
    from linkwright.synthesis.design import read_design

    check_option("--port", args.port, 0, 65535)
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
    app = create_app(workspace, target)
    config = uvicorn.Config(
        app,
        log_level="warning",
        timeout_graceful_shutdown=2,
        # The page's event streams end with their jobs; no proxy sits in front.
        proxy_headers=False,
    )
    server = uvicorn.Server(config)
    print(f"http://{HOST}:{port}/", flush=True)
    print(f"workspace {workspace.resolve()}; Ctrl-C stops the studio", file=sys.stderr, flush=True)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass  # uvicorn hands Ctrl-C back once it has shut down: that is a clean stop
    finally:
        sock.close()
    print("linkwright studio: stopped", file=sys.stderr, flush=True)
    return 0
