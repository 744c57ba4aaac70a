"""A real `linkwright studio` for the tests: the command in a subprocess, its URL read off
its first line and opened as a browser does (its token becomes the session's cookie),
requests over HTTP with that cookie, and a Ctrl-C at the end that must stop it cleanly."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


# The URL `linkwright studio` prints first: its address and the session's token.
PRINTED = re.compile(r"(http://127\.0\.0\.1:(\d+)/)\?token=([A-Za-z0-9_~.-]{16,256})")


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None  # the 303 itself is the answer


_RAW = urllib.request.build_opener(_NoRedirect)


def send(url: str, method: str = "GET", data: bytes | None = None,
         headers: dict[str, str] | None = None, timeout: float = 30.0,
         ) -> tuple[int, dict[str, str], bytes]:  # fmt: skip
    """(status, headers with lowercase names, body) of one request, as sent: a redirect is
    not followed, a 4xx or 5xx is an answer."""
    request = urllib.request.Request(url, data=data, method=method)
    for name, value in (headers or {}).items():
        request.add_header(name, value)
    try:
        with _RAW.open(request, timeout=timeout) as answer:
            return answer.status, {k.lower(): v for k, v in answer.headers.items()}, answer.read()
    except urllib.error.HTTPError as exc:
        return exc.code, {k.lower(): v for k, v in exc.headers.items()}, exc.read()


@dataclass
class Studio:
    url: str  # the page's clean address, http://127.0.0.1:PORT/
    token: str
    process: subprocess.Popen[str]
    workspace: Path
    log: Path  # its stderr
    cookie: str = ""  # what its first page load set: NAME=TOKEN
    stdout: list[str] = field(default_factory=list)  # what it printed after the URL

    @property
    def printed(self) -> str:
        """The URL it printed, with the token."""
        return f"{self.url}?token={self.token}"

    @property
    def port(self) -> int:
        return int(self.url.rstrip("/").rsplit(":", 1)[1])

    def _headers(self, headers: dict[str, str] | None, authorized: bool) -> dict[str, str]:
        return {**({"Cookie": self.cookie} if authorized else {}), **(headers or {})}

    def call(self, method: str, path: str, body: Any = None, raw: bytes | None = None,
             timeout: float = 30.0, headers: dict[str, str] | None = None,
             authorized: bool = True) -> tuple[int, Any]:  # fmt: skip
        """(status, decoded JSON answer) of one request with the session's cookie (none if
        not ``authorized``); ``headers``: more, or in place of the JSON content type."""
        data = raw if raw is not None else None if body is None else json.dumps(body).encode()
        status, _, answer = send(
            self.url.rstrip("/") + path,
            method,
            data,
            self._headers({"Content-Type": "application/json", **(headers or {})}, authorized),
            timeout,
        )
        return status, json.loads(answer or b"null")

    def fetch(self, path: str, authorized: bool = True) -> tuple[int, bytes]:
        """(status, body) of a GET."""
        status, _, body = send(self.url.rstrip("/") + path, headers=self._headers(None, authorized))
        return status, body

    def events(self, job: str, timeout: float = 120.0) -> Iterator[tuple[str, dict[str, Any]]]:
        """The job's server-sent events, parsed, until the stream ends."""
        request = urllib.request.Request(f"{self.url.rstrip('/')}/api/jobs/{job}/events")
        request.add_header("Cookie", self.cookie)
        with urllib.request.urlopen(request, timeout=timeout) as stream:
            event = ""
            for raw in stream:
                line = raw.decode().rstrip("\n")
                if line.startswith("event: "):
                    event = line[len("event: ") :]
                elif line.startswith("data: "):
                    yield event, json.loads(line[len("data: ") :])

    def run(self, body: dict[str, Any], timeout: float = 180.0) -> tuple[str, dict[str, Any]]:
        """Start a job and wait for its last event: (event, data)."""
        status, answer = self.call("POST", "/api/jobs", body)
        assert status == 202, answer
        events = list(self.events(answer["job"], timeout))
        return events[-1]


def start_studio(workspace: Path, *args: str, env: dict[str, str] | None = None,
                 sigint: Any = signal.SIG_DFL) -> Studio:  # fmt: skip
    """``linkwright studio`` on a free port (unless ``args`` name one); its URL is the first
    line it prints, and it must answer at once (it listens before printing it). ``env``:
    more environment variables; ``sigint``: the disposition of SIGINT it inherits."""
    inherited = {k: v for k, v in os.environ.items() if k != "LINKWRIGHT_STUDIO_TOKEN"}
    env = {**inherited, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", **(env or {})}
    workspace.parent.mkdir(parents=True, exist_ok=True)
    log = (workspace.parent / f"{workspace.name}.stderr").open("w")
    if "--port" not in args:
        args = (*args, "--port", "0")
    process = subprocess.Popen(
        [sys.executable, "-m", "linkwright", "studio", "--out", str(workspace), *args],
        stdout=subprocess.PIPE,
        stderr=log,
        text=True,
        cwd=ROOT,
        env=env,
        # A background job of a non-interactive shell (a CI run) inherits SIGINT ignored:
        # a user's studio in a terminal does not, unless ``sigint`` says so.
        preexec_fn=lambda: signal.signal(signal.SIGINT, sigint),
    )
    assert process.stdout is not None
    first = process.stdout.readline().strip()
    printed = PRINTED.fullmatch(first)
    if printed is None:
        process.kill()
        process.wait()
        log.close()
        err = Path(log.name).read_text()
        raise AssertionError(f"studio printed {first!r} first; stderr: {err}")
    studio = Studio(printed.group(1), printed.group(3), process, workspace, Path(log.name))
    # Whatever it prints later is drained so that a full pipe never blocks it.
    stdout = process.stdout

    def drain() -> None:
        for line in stdout:
            studio.stdout.append(line)

    threading.Thread(target=drain, daemon=True).start()
    studio.cookie = open_page(studio)
    status, _ = studio.call("GET", "/api/session")
    assert status == 200
    log.close()  # the child holds its own descriptor
    return studio


def open_page(studio: Studio) -> str:
    """Open the URL it printed as a browser does: a 303 to the clean address that sets the
    session's cookie, HttpOnly, SameSite=Strict, for the whole studio. The cookie, as the
    browser sends it back (NAME=TOKEN)."""
    status, headers, _ = send(studio.printed)
    assert (status, headers.get("location")) == (303, "/"), (status, headers)
    cookie = headers["set-cookie"]
    pair, *attributes = (part.strip() for part in cookie.split(";"))
    assert pair == f"linkwright-studio-{studio.port}={studio.token}", cookie
    assert {a.lower() for a in attributes} >= {"httponly", "samesite=strict", "path=/"}, cookie
    return pair


def stop_studio(studio: Studio, timeout_s: float = 10.0) -> tuple[int, str]:
    """Ctrl-C, as a user stops it; (exit status, stderr). It must stop within
    ``timeout_s``; if it does not, it is killed with everything it started."""
    if studio.process.poll() is None:
        studio.process.send_signal(signal.SIGINT)
    try:
        studio.process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        kill_studio(studio)
        raise AssertionError(f"linkwright studio did not stop within {timeout_s:g} s") from exc
    return studio.process.returncode, studio.log.read_text()


def process_stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command's name (state, ppid, pgrp, ...), or
    None if there is no such process."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        fields = process_stat(int(stat.parent.name))
        if fields is not None and int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def kill_studio(studio: Studio, *groups: int) -> None:
    """SIGKILL whatever is left of ``studio``: the server, every process under it, the
    process groups those lead (its worker runs in a session of its own, with the path
    portfolio's processes in its group) and the groups ``groups`` (a worker seen earlier,
    which outlives a server that exited). For every way out of a test, a failed assertion
    or a timeout included, so that no test leaves a server running."""
    leaders = set(groups)
    if studio.process.poll() is None:
        tree: set[int] = set()
        todo = [studio.process.pid]
        while todo:
            found = children(todo.pop()) - tree
            tree |= found
            todo.extend(found)
        for pid in tree:
            stat = process_stat(pid)
            if stat is not None and int(stat[2]) == pid:
                leaders.add(pid)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        studio.process.kill()
    studio.process.wait()
    for pgid in leaders:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, signal.SIGKILL)
