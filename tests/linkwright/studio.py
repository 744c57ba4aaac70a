"""A real `linkwright studio` for the tests: the command in a subprocess, its URL read off
its first line, requests over HTTP, and a Ctrl-C at the end that must stop it cleanly."""

from __future__ import annotations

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


@dataclass
class Studio:
    url: str
    process: subprocess.Popen[str]
    workspace: Path
    log: Path  # its stderr
    stdout: list[str] = field(default_factory=list)  # what it printed after the URL

    def call(self, method: str, path: str, body: Any = None, raw: bytes | None = None,
             timeout: float = 30.0, headers: dict[str, str] | None = None,
             ) -> tuple[int, Any]:  # fmt: skip
        """(status, decoded JSON answer) of one request (``headers``: more, or in place of
        the JSON content type)."""
        data = raw if raw is not None else None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method)
        for name, value in {"Content-Type": "application/json", **(headers or {})}.items():
            request.add_header(name, value)
        try:
            with urllib.request.urlopen(request, timeout=timeout) as answer:
                return answer.status, json.loads(answer.read() or b"null")
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read() or b"null")

    def fetch(self, path: str) -> tuple[int, bytes]:
        """(status, body) of a GET."""
        try:
            with urllib.request.urlopen(self.url.rstrip("/") + path, timeout=30) as answer:
                return answer.status, answer.read()
        except urllib.error.HTTPError as exc:
            return exc.code, exc.read()

    def events(self, job: str, timeout: float = 120.0) -> Iterator[tuple[str, dict[str, Any]]]:
        """The job's server-sent events, parsed, until the stream ends."""
        request = urllib.request.Request(f"{self.url.rstrip('/')}/api/jobs/{job}/events")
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


def start_studio(workspace: Path, *args: str, env: dict[str, str] | None = None) -> Studio:
    """``linkwright studio`` on a free port (unless ``args`` name one); its URL is the first
    line it prints, and it must answer at once (it listens before printing it). ``env``:
    more environment variables."""
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", **(env or {})}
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
    )
    assert process.stdout is not None
    first = process.stdout.readline().strip()
    if not re.fullmatch(r"http://127\.0\.0\.1:\d+/", first):
        process.kill()
        process.wait()
        log.close()
        err = Path(log.name).read_text()
        raise AssertionError(f"studio printed {first!r} first; stderr: {err}")
    studio = Studio(first, process, workspace, Path(log.name))
    # Whatever it prints later is drained so that a full pipe never blocks it.
    stdout = process.stdout

    def drain() -> None:
        for line in stdout:
            studio.stdout.append(line)

    threading.Thread(target=drain, daemon=True).start()
    status, _ = studio.call("GET", "/api/session")
    assert status == 200
    log.close()  # the child holds its own descriptor
    return studio


def stop_studio(studio: Studio, timeout_s: float = 10.0) -> tuple[int, str]:
    """Ctrl-C, as a user stops it; (exit status, stderr). It must stop within
    ``timeout_s``."""
    if studio.process.poll() is None:
        studio.process.send_signal(signal.SIGINT)
    try:
        studio.process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        studio.process.kill()
        studio.process.wait()
        raise AssertionError(f"linkwright studio did not stop within {timeout_s:g} s") from exc
    return studio.process.returncode, studio.log.read_text()
