"""The studio's ASGI application (starlette): the page, its static files, the JSON
interface of docs/studio-api.md, and the workspace's files.

Every request body is read by the readers the command line uses (`parse_design`,
`load_xml_design`, `parse_curve`, `read_svg`), so a bad one is a 422 with the CLI's message
and the field it names, never a 500. Long work is a job for the worker process
(`linkwright.studio.jobs`); the event loop only validates, queues and streams.
"""

from __future__ import annotations

import json
import re
import tempfile
import traceback
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import ClientDisconnect, Request
from starlette.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from linkwright import __version__
from linkwright.studio import work
from linkwright.studio.guard import Guard
from linkwright.studio.jobs import Board, BusyError, Job
from linkwright.synthesis.design import (
    MAX_SEED,
    Design,
    SearchSettings,
    Weights,
    parse_design,
    read_design,
)
from linkwright.synthesis.errors import InputError, NoSolutionError
from linkwright.synthesis.linkage import Linkage

STATIC = Path(__file__).resolve().parent / "static"
MAX_BODY_BYTES = 8 * 1024 * 1024
_DRAIN_BYTES = 64 * 1024 * 1024
# The page's budget for a first answer: on garbage-truck, under a second once warm.
FIRST_ANSWER = {"samples": 4000, "iterations": 10}
# The live loop's quick run, while a pose or a region is dragged: chosen so that each
# bundled one-body example shows a new candidate within 1.5 s of the mouse's release on
# two busy cores (benchmarks/studio.py --live, benchmarks/RESULTS.md). One candidate: the
# three more cost as much again as the search (picked apart and written), and the first
# answer's budget with one candidate missed the target at a load of 6.
LIVE_BUDGET = {"samples": 2000, "iterations": 5, "candidates": 1}
MAX_CANDIDATES = 8
# What a path job may ask for: the CLI's own bounds, with a studio's patience.
MAX_PATH_SECONDS = 600.0
_RUN = re.compile(r"(run|live|path|edit)-\d{1,9}|opened")
OPENED_RUN = "opened"  # the run that is the folder named on the command line

Handler = Callable[[Request], Awaitable[Response]]


class RequestError(Exception):
    """A 4xx answer: status and the `error` object of docs/studio-api.md."""

    def __init__(
        self, status: int, message: str, source: str | None = None, field: str | None = None
    ) -> None:
        super().__init__(message)
        self.status, self.source, self.field = status, source, field

    @classmethod
    def from_input(cls, exc: InputError, status: int = 422) -> RequestError:
        return cls(status, str(exc), exc.source, exc.field)

    def response(self) -> JSONResponse:
        error = {"message": str(self), "source": self.source, "field": self.field}
        return JSONResponse({"error": error}, status_code=self.status)


def _guarded(handler: Handler) -> Handler:
    """Every `InputError` a 422 naming its field, a `RequestError` its own answer, and a bug
    a 500 with the same shape (the traceback on the terminal, not in the answer)."""

    async def run(request: Request) -> Response:
        try:
            return await handler(request)
        except RequestError as exc:
            return exc.response()
        except InputError as exc:
            return RequestError.from_input(exc).response()
        except HTTPException:
            raise
        except ClientDisconnect:
            # The client went away mid-request: nobody to answer, nothing to report.
            return Response(status_code=400)
        except Exception as exc:
            traceback.print_exc()
            return RequestError(
                500, f"internal error: {type(exc).__name__}: {exc}; please report it"
            ).response()

    return run


async def _body(request: Request) -> dict[str, Any]:
    """The request's JSON object (413 past `MAX_BODY_BYTES`, 422 if not a JSON object)."""
    raw = bytearray()
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size <= MAX_BODY_BYTES:
            raw += chunk
        elif size > _DRAIN_BYTES:
            break
    if size > MAX_BODY_BYTES:
        # Read to the end (up to _DRAIN_BYTES) so the client hears the answer instead of a
        # connection reset halfway through its upload.
        raise RequestError(413, f"the request is over {MAX_BODY_BYTES // 2**20} MB")
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RequestError(422, f"the request is not JSON: {exc}", "request") from None
    except RecursionError:  # a body nested 100,000 deep: bad input, not a bug
        raise RequestError(422, "the request is not JSON: nested too deeply", "request") from None
    if not isinstance(data, dict):
        raise RequestError(422, "the request must be a JSON object", "request")
    return data


def _field(data: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    if key not in data:
        raise RequestError(422, f"request: {key}: missing", "request", key)
    value = data[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise RequestError(
            422, f"request: {key}: wrong type, got {type(value).__name__}", "request", key
        )
    return value


def _number(data: dict[str, Any], key: str, low: float, high: float, integer: bool) -> Any:
    """The optional number ``key`` of the request, in ``[low, high]``, or None."""
    if data.get(key) is None:
        return None
    value = _field(data, key, int if integer else (int, float))
    if not low <= value <= high:
        raise RequestError(
            422, f"request: {key}: must be in [{low:g}, {high:g}], got {value:g}", "request", key
        )
    return value


def create_app(workspace: Path, opened: Path | None = None, *, token: str) -> Starlette:
    """The studio for ``workspace`` (its runs are written there), showing ``opened`` (a
    design file or a stage folder, checked by the caller) when the page loads, to requests
    that carry ``token`` (`guard.Guard`). Its `Board` is ``app.state.board``."""
    workspace = workspace.resolve()
    board = Board(workspace)

    @asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        board.start()
        try:
            yield
        finally:
            board.stop()

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    async def session(request: Request) -> Response:
        from linkwright.pipeline import bundled_examples

        return JSONResponse(
            {
                "version": __version__,
                "workspace": str(workspace),
                "examples": bundled_examples(),
                "example_notes": _example_notes(),
                "curves": sorted(
                    p.stem for p in _curves_folder().iterdir() if p.suffix in (".json", ".svg")
                ),
                "defaults": {"weights": asdict(Weights()), "search": asdict(SearchSettings())},
                "first_answer": FIRST_ANSWER,
                "live": LIVE_BUDGET,
                # False while the worker loads the compiled kernels (a second or two): a job
                # sent meanwhile waits for it. worker_compiling says what it compiles, when
                # an install did not (once: about a minute and a half).
                "worker_ready": board.ready,
                "worker_compiling": board.compiling,
                "opened": _opened(workspace, opened),
            }
        )

    async def worker(request: Request) -> Response:
        return JSONResponse({"ready": board.ready, "compiling": board.compiling})

    async def example(request: Request) -> Response:
        from linkwright.pipeline import EXAMPLES, bundled_examples

        name = request.path_params["name"]
        if name not in bundled_examples():
            raise RequestError(404, f"no bundled example {name!r}", "example")
        return JSONResponse({"design": read_design(EXAMPLES / name / "design.json").to_json()})

    async def curve(request: Request) -> Response:
        from linkwright.synthesis.path.curve import load_curve

        name = request.path_params["name"]
        found = [p for p in _curves_folder().glob(f"{name}.*") if p.suffix in (".json", ".svg")]
        if not re.fullmatch(r"[\w.-]+", name) or not found:
            raise RequestError(404, f"no bundled curve {name!r}", "curve")
        return JSONResponse({"curve": load_curve(found[0]).to_json()})

    async def check_design(request: Request) -> Response:
        data = await _body(request)
        design: Design = parse_design(_field(data, "design", dict), "design")
        work.check_for_synth(design)
        return JSONResponse({"design": design.to_json(), "summary": design.summary()})

    async def evaluate_linkage(request: Request) -> Response:
        design, linkage = _design_and_linkage(await _body(request))
        view = await run_in_threadpool(work.edited_view, design, linkage)
        return JSONResponse({"evaluation": view})

    async def save_linkage(request: Request) -> Response:
        data = await _body(request)
        design, linkage = _design_and_linkage(data)
        source = data.get("from") if isinstance(data.get("from"), str) else None
        try:
            candidate = await run_in_threadpool(
                work.save_edited, workspace, design, linkage, source
            )
        except NoSolutionError as exc:
            raise RequestError(422, str(exc), "linkage") from None
        return JSONResponse({"run": candidate["folder"].split("/")[0], "candidate": candidate})

    async def import_xml(request: Request) -> Response:
        from linkwright.synthesis.design_xml import DEFAULT_MM_PER_UNIT, load_xml_design

        data = await _body(request)
        text = _field(data, "xml", str)
        scale = _number(data, "mm_per_unit", 1e-3, 1e3, integer=False) or DEFAULT_MM_PER_UNIT
        name = str(data.get("name") or "design")
        design = _from_text(text, _safe_name(name, ".xml"), lambda p: load_xml_design(p, scale))
        return JSONResponse({"design": design.to_json()})

    async def check_curve(request: Request) -> Response:
        from linkwright.synthesis.path.curve import parse_curve

        data = await _body(request)
        return JSONResponse({"curve": parse_curve(_field(data, "curve", dict), "curve").to_json()})

    async def import_svg(request: Request) -> Response:
        from linkwright.synthesis.path.curve import read_svg

        data = await _body(request)
        text = _field(data, "svg", str)
        name = str(data.get("name") or "curve")
        return JSONResponse(
            {"curve": _from_text(text, _safe_name(name, ".svg"), read_svg).to_json()}
        )

    async def start_job(request: Request) -> Response:
        data = await _body(request)
        kind = _field(data, "kind", str)
        if kind not in work.JOBS:
            raise RequestError(
                422,
                f"request: kind: must be one of {', '.join(work.JOBS)}, got {kind!r}",
                "request",
                "kind",
            )
        checked = _CHECKS[kind](data, workspace)
        try:
            job = await board.submit(kind, checked, live=bool(checked.get("live")))
        except BusyError as exc:
            raise RequestError(409, str(exc), "jobs") from None
        return JSONResponse({"job": job.id, "kind": kind}, status_code=202)

    def _job(request: Request) -> Job:
        job = board.jobs.get(request.path_params["job"])
        if job is None:
            raise RequestError(404, f"no job {request.path_params['job']!r}", "jobs")
        return job

    async def job_status(request: Request) -> Response:
        return JSONResponse(_job(request).status())

    async def job_events(request: Request) -> Response:
        job = _job(request)
        return StreamingResponse(
            job.stream(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    async def job_cancel(request: Request) -> Response:
        job = _job(request)
        await board.cancel(job)
        return JSONResponse({"job": job.id, "state": job.state})

    # Where /files/ may lead: the workspace, and the folder named on the command line
    # (linked into it as the run "opened"). Any other link is not followed.
    roots = [workspace] + ([opened.resolve()] if opened is not None and opened.is_dir() else [])

    async def files(request: Request) -> Response:
        relative = request.path_params["path"]
        target = workspace / relative
        if ".." in Path(relative).parts or Path(relative).is_absolute() or not target.is_file():
            raise RequestError(404, f"no file {relative!r} in the workspace", "files")
        real = target.resolve()
        if not any(real.is_relative_to(root) for root in roots):
            raise RequestError(404, f"no file {relative!r} in the workspace", "files")
        return FileResponse(real)

    routes = [
        Route("/", page),
        Route("/api/session", _guarded(session)),
        Route("/api/worker", _guarded(worker)),
        Route("/api/examples/{name}", _guarded(example)),
        Route("/api/curves/{name}", _guarded(curve)),
        Route("/api/design/check", _guarded(check_design), methods=["POST"]),
        Route("/api/linkage/evaluate", _guarded(evaluate_linkage), methods=["POST"]),
        Route("/api/linkage/save", _guarded(save_linkage), methods=["POST"]),
        Route("/api/import/xml", _guarded(import_xml), methods=["POST"]),
        Route("/api/curve/check", _guarded(check_curve), methods=["POST"]),
        Route("/api/import/svg", _guarded(import_svg), methods=["POST"]),
        Route("/api/jobs", _guarded(start_job), methods=["POST"]),
        Route("/api/jobs/{job}", _guarded(job_status)),
        Route("/api/jobs/{job}/events", _guarded(job_events)),
        Route("/api/jobs/{job}/cancel", _guarded(job_cancel), methods=["POST"]),
        Route("/files/{path:path}", _guarded(files)),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]

    async def not_found(request: Request, exc: Exception) -> Response:
        status = exc.status_code if isinstance(exc, HTTPException) else 500
        message = exc.detail if isinstance(exc, HTTPException) else "internal error"
        return RequestError(status, f"{message}: {request.url.path}").response()

    app = Starlette(
        routes=routes,
        lifespan=lifespan,
        exception_handlers={HTTPException: not_found},
        middleware=[Middleware(Guard, token=token)],
    )
    app.state.board = board
    return app


# Checking a job request before it reaches the worker -------------------------------------


def _check_synth(data: dict[str, Any], workspace: Path) -> dict[str, Any]:
    from linkwright.synthesis.limits import MAX_ITERATIONS, MAX_SAMPLES

    design = parse_design(_field(data, "design", dict), "design")
    work.check_for_synth(design)
    return {
        "design": design.to_json(),
        "samples": _number(data, "samples", 1, MAX_SAMPLES, integer=True),
        "iterations": _number(data, "iterations", 0, MAX_ITERATIONS, integer=True),
        "seed": _number(data, "seed", 0, MAX_SEED, integer=True),
        "candidates": _number(data, "candidates", 1, MAX_CANDIDATES, integer=True) or 4,
        # A live job replaces the live job running before it, and is written as live-N.
        "live": data.get("live") is not None and _field(data, "live", bool),
    }


def _design_and_linkage(data: dict[str, Any]) -> tuple[Design, Linkage]:
    """The request's design and linkage, read as the commands read the files; the linkage
    must carry the design's moving bodies."""
    from linkwright.synthesis.linkage import parse_linkage

    design = parse_design(_field(data, "design", dict), "design")
    linkage = parse_linkage(_field(data, "linkage", dict), "linkage")
    linkage.check_against_design([b.name for b in design.moving_bodies])
    return design, linkage


def _check_candidate(data: dict[str, Any], workspace: Path) -> dict[str, Any]:
    run = _field(data, "run", str)
    candidate = _field(data, "candidate", int)
    folder = workspace / run / f"c{candidate}"
    if not _RUN.fullmatch(run) or not (folder / "linkage.json").is_file():
        raise RequestError(
            404,
            f"request: no candidate {candidate} of run {run!r} in the workspace",
            "request",
            "candidate",
        )
    return {"run": run, "candidate": candidate}


def _check_path(data: dict[str, Any], workspace: Path) -> dict[str, Any]:
    from linkwright.synthesis.path.curve import parse_curve
    from linkwright.synthesis.path.portfolio import COUPLERS, METHODS

    curve = parse_curve(_field(data, "curve", dict), "curve")
    if not curve.traced:
        raise RequestError(
            422,
            "curve: points: the studio traces curves; a task of target points alone is run "
            "by `linkwright path CURVE.json -o OUT`",
            "curve",
            "points",
        )
    method = data.get("method") or "auto"
    if method not in METHODS:
        raise RequestError(
            422,
            f"request: method: must be one of {', '.join(METHODS)}, got {method!r}",
            "request",
            "method",
        )
    if curve.task is not None and method == "ga":
        raise RequestError(
            422, "request: method: the GA takes no task constraints", "request", "method"
        )
    coupler = data.get("coupler") or "collinear"
    if coupler not in COUPLERS:
        raise RequestError(
            422,
            f"request: coupler: must be one of {', '.join(COUPLERS)}, got {coupler!r}",
            "request",
            "coupler",
        )
    return {
        "curve": curve.to_json(),
        "coupler": coupler,
        "time_limit_s": _number(data, "time_limit_s", 0.1, MAX_PATH_SECONDS, integer=False),
        "threshold_q": _number(data, "threshold_q", 1e-6, 100.0, integer=False),
        "method": method,
        "seed": _number(data, "seed", 0, MAX_SEED, integer=True),
    }


_CHECKS: dict[str, Callable[[dict[str, Any], Path], dict[str, Any]]] = {
    "synth": _check_synth,
    "verify": _check_candidate,
    "fabricate": _check_candidate,
    "report": _check_candidate,
    "path": _check_path,
}
assert set(_CHECKS) == set(work.JOBS)


# Helpers ---------------------------------------------------------------------------------


def _example_notes() -> dict[str, str]:
    """What the page says beside a bundled example it offers: for one without a
    ``stack.json``, that no linkage for it can be layered yet (its ``linkage.json``, if
    any, is a hand-made starting point; linkwright/examples/README.md)."""
    from linkwright.pipeline import EXAMPLES, bundled_examples

    return {
        name: "no layerable linkage is known for it: synth may find none that can be printed "
        "(examples/README.md)"
        for name in bundled_examples()
        if not (EXAMPLES / name / "stack.json").is_file()
    }


def _curves_folder() -> Path:
    from linkwright.pipeline import EXAMPLES

    return EXAMPLES / "curves"


def _safe_name(name: str, suffix: str) -> str:
    stem = re.sub(r"[^\w.-]+", "_", Path(name).name)[:80].removesuffix(suffix) or "upload"
    return stem + suffix


def _from_text(text: str, name: str, read: Callable[[Path], Any]) -> Any:
    """Read an uploaded file with the CLI's file reader: its errors then name the file
    as the user called it (the temporary folder is cut from the message)."""
    with tempfile.TemporaryDirectory(prefix="linkwright-studio-") as tmp:
        path = Path(tmp) / name
        path.write_text(text, encoding="utf-8")
        try:
            return read(path)
        except InputError as exc:
            source = exc.source.replace(str(path), name)
            raise RequestError(422, str(exc).replace(str(path), name), source, exc.field) from None


def _opened(workspace: Path, opened: Path | None) -> dict[str, Any] | None:
    """What the command line named, as the page shows it on load."""
    if opened is None:
        return None
    if not opened.is_dir():
        return {"kind": "design", "source": str(opened), "design": read_design(opened).to_json()}
    design = read_design(opened / "design.json")
    out: dict[str, Any] = {
        "kind": "folder",
        "source": str(opened),
        "design": design.to_json(),
        "files": sorted(p.name for p in opened.iterdir() if not p.name.startswith(".")),
        "synth": None,
        "verify": None,
        "fabricate": None,
    }
    # The folder is served as candidate 0 of the run "opened": a link in the workspace, so
    # that verify and fabricate write into it as the commands would.
    link = workspace / OPENED_RUN / "c0"
    link.parent.mkdir(parents=True, exist_ok=True)
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(opened.resolve(), target_is_directory=True)
    folder = link
    if (opened / "linkage.json").is_file():
        record_file = opened / "synthesis.json"
        record = json.loads(record_file.read_text()) if record_file.is_file() else None
        out["synth"] = {
            "run": OPENED_RUN,
            "design": design.to_json(),
            "summary": work.summary(design, record) if record else f"{design.name}: linkage.json",
            "record": record,
            "candidates": [work.candidate_view(workspace, folder, design, 0)],
        }
    if (opened / "verify.json").is_file():
        out["verify"] = work.verify_view(workspace, folder)
    if (opened / "fabrication.json").is_file():
        out["fabricate"] = work.fabricate_view(workspace, folder)
    return out
