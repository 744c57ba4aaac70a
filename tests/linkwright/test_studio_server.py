"""The studio's server over real HTTP (`linkwright studio` in a subprocess): its answers
cross-checked against the commands and readers it wraps, its bad-request answers, its
session token, one job at a time, a cancel that stops a synthesis in the warm worker and
kills it for anything else, live jobs that replace each other, and a clean Ctrl-C within 2 s
whatever its clients hold open."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from linkwright import cli
from linkwright.studio.cli import TOKEN_ENV
from linkwright.studio.server import STATIC
from linkwright.synthesis.design import parse_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.path.fourbar import parse_fourbar
from tests.linkwright.studio import (
    EXAMPLES,
    Studio,
    children,
    kill_studio,
    open_page,
    process_stat,
    send,
    start_studio,
    stop_studio,
)
from tests.synthesis.test_design_xml import BED

pytestmark = pytest.mark.slow

TRUCK = json.loads((EXAMPLES / "garbage-truck" / "design.json").read_text())
QUICK = {"samples": 3000, "iterations": 5, "seed": 3}


def _workers(studio: Studio) -> set[int]:
    def spawned(pid: int) -> bool:
        try:
            return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False

    return {p for p in children(studio.process.pid) if spawned(p)}


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    running = start_studio(tmp_path_factory.mktemp("workspace"), "--port", "0")
    yield running
    status, err = stop_studio(running)
    assert status == 130, err  # Ctrl-C, as for every command (docs/exit-status.md)
    assert "Traceback" not in err, err


def test_the_url_is_loopback_and_the_session_lists_the_examples(studio: Studio) -> None:
    assert studio.url.startswith("http://127.0.0.1:")
    status, session = studio.call("GET", "/api/session")
    assert status == 200
    assert set(session["examples"]) >= {"garbage-truck", "wall-bed", "bulldozer"}
    assert session["opened"] is None
    assert Path(session["workspace"]) == studio.workspace.resolve()
    # Nothing answers on another address of this machine.
    address = socket.gethostbyname(socket.gethostname())
    if not address.startswith("127."):
        port = int(studio.url.rsplit(":", 1)[1].strip("/"))
        with pytest.raises(OSError), socket.create_connection((address, port), timeout=2):
            pass


def test_design_check_is_the_readers_answer(studio: Studio) -> None:
    status, answer = studio.call("POST", "/api/design/check", {"design": TRUCK})
    assert status == 200
    assert answer["design"] == parse_design(TRUCK, "design").to_json()
    broken = json.loads(json.dumps(TRUCK))
    broken["moving_bodies"][0]["poses"][2]["x"] = "a"
    status, answer = studio.call("POST", "/api/design/check", {"design": broken})
    assert status == 422
    with pytest.raises(InputError) as expected:
        parse_design(broken, "design")
    assert answer["error"] == {
        "message": str(expected.value),
        "source": "design",
        "field": "moving_bodies[0].poses[2].x",
    }


@pytest.mark.parametrize(
    ("x", "says"),
    [(240, "container overlaps truck"), (260.2, "container is 0.20 mm from truck")],
)
def test_design_check_refuses_what_synth_refuses_with_its_message(
    studio: Studio, tmp_path: Path, capsys: pytest.CaptureFixture[str], x: float, says: str
) -> None:
    """A key pose in the fixed body, or nearer it than the printing gap: `linkwright synth`
    refuses it (exit 2) before it searches; the check and a synth job refuse it with the
    same message and name the pose."""
    near = json.loads(json.dumps(TRUCK))
    near["moving_bodies"][0]["poses"][1 if x == 240 else 0]["x"] = x
    (tmp_path / "design.json").write_text(json.dumps(near))
    assert cli.main(["synth", str(tmp_path / "design.json"), "-o", str(tmp_path / "out")]) == 2
    refused = capsys.readouterr().err.strip().removeprefix("linkwright synth: ")
    assert says in refused
    assert not (tmp_path / "out").exists()
    field = f"moving_bodies[0].poses[{1 if x == 240 else 0}]"
    expected = {"message": refused, "source": "design", "field": field}
    status, answer = studio.call("POST", "/api/design/check", {"design": near})
    assert (status, answer["error"]) == (422, expected)
    status, answer = studio.call("POST", "/api/jobs", {"kind": "synth", "design": near, **QUICK})
    assert (status, answer["error"]) == (422, expected)
    # 10 mm away, it checks.
    near["moving_bodies"][0]["poses"][1 if x == 240 else 0]["x"] = x + 30
    status, answer = studio.call("POST", "/api/design/check", {"design": near})
    assert status == 200, answer


def test_the_examples_without_a_layerable_linkage_say_so(studio: Studio) -> None:
    status, session = studio.call("GET", "/api/session")
    assert status == 200
    notes = session["example_notes"]
    assert "car-roof-3" in notes and "no layerable linkage" in notes["car-roof-3"]
    unstacked = {n for n in session["examples"] if not (EXAMPLES / n / "stack.json").is_file()}
    assert set(notes) == unstacked


@pytest.mark.parametrize(
    ("path", "raw", "status", "says"),
    [
        ("/api/design/check", b"{not json", 422, "not JSON"),
        ("/api/design/check", b"[1, 2]", 422, "JSON object"),
        ("/api/design/check", b"{}", 422, "design: missing"),
        ("/api/jobs", b'{"kind": "bake"}', 422, "kind: must be one of"),
        ("/api/jobs", b'{"kind": "verify", "run": "../..", "candidate": 0}', 404, "candidate"),
        ("/api/jobs", b'{"kind": "synth", "design": {}, "samples": 5}', 422, "format"),
        ("/api/import/xml", b'{"xml": "<design><fixed_body>"}', 422, "design.xml: not valid XML"),
        ("/api/import/svg", b'{"svg": "<svg/>", "name": "a.svg"}', 422, "a.svg"),
        ("/api/design/check", b" " * (8 * 2**20 + 1), 413, "8 MB"),
        (
            "/api/jobs",
            b'{"kind": "path", "curve": {"format": "linkwright/curve@1", "task": {"targets": '
            b'[{"point": [0, 0], "tolerance_mm": 1}]}}}',
            422,
            "task of target points alone is run by `linkwright path",
        ),
    ],
)
def test_bad_requests_name_what_is_wrong(
    studio: Studio, path: str, raw: bytes, status: int, says: str
) -> None:
    got, answer = studio.call("POST", path, raw=raw)
    assert got == status, answer
    assert says in answer["error"]["message"]


def test_the_workspace_serves_nothing_outside_it(studio: Studio) -> None:
    for path in ("/files/../../etc/passwd", "/files/%2e%2e/%2e%2e/etc/passwd", "/files/nope"):
        status, answer = studio.call("GET", path)
        assert status == 404, path
        assert "error" in answer


def test_a_link_in_the_workspace_leads_nowhere_outside_it(studio: Studio, tmp_path: Path) -> None:
    """A link planted in the workspace (run-999 -> /etc) is not followed (issue 26: it
    served /etc/passwd)."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.txt").write_text("not yours")
    link = studio.workspace / "run-999"
    link.symlink_to(outside, target_is_directory=True)
    try:
        status, answer = studio.call("GET", "/files/run-999/secret.txt")
        assert status == 404, answer
    finally:
        link.unlink()


def test_a_body_nested_too_deep_is_bad_input_not_a_bug(studio: Studio) -> None:
    """100,000 nested lists was a 500 and a RecursionError traceback (issue 26, item 8)."""
    deep = b"[" * 100_000 + b"]" * 100_000
    status, answer = studio.call("POST", "/api/design/check", raw=deep)
    assert status == 422 and "nested too deeply" in answer["error"]["message"], answer
    assert "Traceback" not in studio.log.read_text()


def test_another_sites_requests_are_refused(studio: Studio) -> None:
    """What a web page elsewhere could send the studio is a 403 that starts nothing: a
    "simple" cross-site POST (text/plain, its Origin), any request under another host name
    (DNS rebinding); the page's own requests pass (issue 26, items 5 and 6)."""
    design = json.loads((EXAMPLES / "garbage-truck" / "design.json").read_text())
    body = json.dumps({"kind": "synth", "design": design}).encode()
    status, answer = studio.call(
        "POST",
        "/api/jobs",
        raw=body,
        headers={"Content-Type": "text/plain", "Origin": "http://evil.example"},
    )
    assert status == 403 and "another site" in answer["error"]["message"], answer
    status, answer = studio.call(
        "POST", "/api/jobs", raw=body, headers={"Content-Type": "text/plain"}
    )
    assert status == 403 and "application/json" in answer["error"]["message"], answer
    port = studio.url.rstrip("/").rsplit(":", 1)[1]
    hosts = ("evil.example", f"evil.example:{port}", f"127.0.0.1.evil.example:{port}",
             "127.0.0.1", f"127.0.0.1:{int(port) + 1}")  # fmt: skip
    for host in hosts:
        status, answer = studio.call("GET", "/api/session", headers={"Host": host})
        assert status == 403 and "loopback" in answer["error"]["message"], (host, answer)
    status, _ = studio.call("GET", "/api/session", headers={"Host": f"localhost:{port}"})
    assert status == 200
    origin = {"Origin": f"http://127.0.0.1:{port}"}
    status, _ = studio.call("POST", "/api/design/check", {"design": design}, headers=origin)
    assert status == 200


# Each thing a client may hold that is not the session's token.
NOT_THE_TOKEN = {
    "none": None,
    "empty": "",
    "a prefix": lambda t: t[:-1],
    "a suffix added": lambda t: t + "A",
    "case swapped": lambda t: t.swapcase(),
    "another": lambda t: t[::-1],
}


def _wrong(token: str, kind: str) -> str | None:
    make = NOT_THE_TOKEN[kind]
    return make(token) if callable(make) else make


@pytest.mark.parametrize("kind", NOT_THE_TOKEN)
def test_without_the_token_the_api_and_the_files_are_refused(studio: Studio, kind: str) -> None:
    """Every route but the page's first load needs the session's token, as a cookie or a
    header; anything else is a 403 that says to open the URL the studio printed, and starts
    nothing."""
    wrong = _wrong(studio.token, kind)
    assert wrong != studio.token
    (studio.workspace / "run-77").mkdir(exist_ok=True)
    (studio.workspace / "run-77" / "note.txt").write_text("yours")
    status, _ = studio.fetch("/files/run-77/note.txt")
    assert status == 200  # with the cookie
    runs = sorted(p.name for p in studio.workspace.iterdir())
    cookie = f"linkwright-studio-{studio.port}"
    ways = [{}] if wrong is None else [{"Cookie": f"{cookie}={wrong}"},
                                       {"Authorization": f"token {wrong}"}]  # fmt: skip
    requests = [("GET", "/api/session", None), ("GET", "/api/worker", None),
                ("GET", "/files/run-77/note.txt", None), ("GET", "/static/studio.js", None),
                ("POST", "/api/jobs", {"kind": "synth", "design": TRUCK, **QUICK}),
                ("POST", "/api/design/check", {"design": TRUCK})]  # fmt: skip
    for headers in ways:
        for method, path, body in requests:
            data = None if body is None else json.dumps(body).encode()
            got, answer_headers, answer = send(
                studio.url.rstrip("/") + path,
                method,
                data,
                {"Content-Type": "application/json", **headers},
            )
            assert got == 403, (method, path, headers, answer)
            error = json.loads(answer)["error"]
            assert "open the URL that `linkwright studio` printed" in error["message"]
            assert error["source"] == "token"
            assert "set-cookie" not in answer_headers
    assert sorted(p.name for p in studio.workspace.iterdir()) == runs  # no job ran
    assert studio.call("GET", "/api/worker")[0] == 200  # and the cookie still works


@pytest.mark.parametrize("kind", NOT_THE_TOKEN)
def test_the_page_without_its_token_is_a_page_saying_where_to_find_it(
    studio: Studio, kind: str
) -> None:
    wrong = _wrong(studio.token, kind)
    url = studio.url if wrong is None else f"{studio.url}?token={wrong}"
    status, headers, body = send(url)
    assert status == 403
    assert headers["content-type"].startswith("text/html")
    assert "set-cookie" not in headers
    text = body.decode()
    assert "open the URL that `linkwright studio` printed on its terminal" in text
    if wrong is not None:
        assert "not this studio" in text
    assert studio.token not in text


def test_the_printed_url_sets_the_cookie_and_the_token_or_its_header_opens_all(
    studio: Studio,
) -> None:
    """The URL the studio printed: a 303 to the clean address with the cookie (`open_page`
    checks its attributes), and the page and the API answer the cookie; a script's
    ``Authorization: token ...`` header opens the same, with no cookie."""
    assert re.fullmatch(r"[A-Za-z0-9_-]{43}", studio.token)  # 256 random bits
    cookie = open_page(studio)
    status, _, page = send(studio.url, headers={"Cookie": cookie})
    assert status == 200 and b"<title>" in page, page[:200]
    assert page == (STATIC / "index.html").read_bytes()
    for header in ({"Cookie": cookie}, {"Authorization": f"token {studio.token}"},
                   {"Authorization": f"Token  {studio.token} "}):  # fmt: skip
        status, session = studio.call("GET", "/api/session", headers=header, authorized=False)
        assert status == 200 and session["workspace"], header
        status, _ = studio.call(
            "POST", "/api/design/check", {"design": TRUCK}, headers=header, authorized=False
        )
        assert status == 200, header
    for header in ({"Authorization": f"Bearer {studio.token}"},
                   {"Authorization": studio.token},
                   {"Cookie": f"linkwright-studio-{studio.port + 1}={studio.token}"},
                   {"Cookie": f"token={studio.token}"}):  # fmt: skip
        status, _ = studio.call("GET", "/api/session", headers=header, authorized=False)
        assert status == 403, header
    # A cross-site request is refused for what it is, token or not.
    status, answer = studio.call("GET", "/api/session", headers={"Host": "evil.example"})
    assert status == 403 and "loopback" in answer["error"]["message"]


def test_a_token_named_in_the_environment_is_the_studios(tmp_path: Path) -> None:
    token = "scripted-studio-token-0123456789"
    named = start_studio(tmp_path / "ws", env={TOKEN_ENV: token})
    try:
        assert named.token == token
        assert named.call("GET", "/api/worker")[0] == 200
        assert named.call("GET", "/api/worker", authorized=False)[0] == 403
    finally:
        status, err = stop_studio(named)
    assert status == 130, err
    for bad in ("", "short", "has space in it 0123456789", "x" * 257, "ünïcode-token-0123456789"):
        done = subprocess.run(
            [sys.executable, "-m", "linkwright", "studio", "--out", str(tmp_path / "w")],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, TOKEN_ENV: bad},
        )
        assert done.returncode == 2, (bad, done.stderr)
        assert TOKEN_ENV in done.stderr and "Traceback" not in done.stderr
        assert done.stdout == ""


def test_an_original_xml_imports_as_the_cli_imports_it(studio: Studio, tmp_path: Path) -> None:
    status, answer = studio.call("POST", "/api/import/xml", {"xml": BED, "name": "bed.xml"})
    assert status == 200
    (tmp_path / "bed.xml").write_text(BED)
    assert cli.main(["import", str(tmp_path / "bed.xml"), "-o", str(tmp_path / "d.json")]) == 0
    assert answer["design"] == json.loads((tmp_path / "d.json").read_text())


def test_synthesis_gives_synths_linkage_and_cheaper_candidates_first(
    studio: Studio, tmp_path: Path
) -> None:
    event, data = studio.run({"kind": "synth", "design": TRUCK, "candidates": 3, **QUICK})
    assert event == "done", data
    result = data["result"]
    # Candidate 0 is what `linkwright synth` writes with the same settings.
    out = tmp_path / "cli"
    args = ["--samples", str(QUICK["samples"]), "--seed", str(QUICK["seed"])]
    design = dict(TRUCK, search={"iterations": QUICK["iterations"]})
    (tmp_path / "design.json").write_text(json.dumps(design))
    assert cli.main(["synth", str(tmp_path / "design.json"), "-o", str(out), *args]) == 0
    first = result["candidates"][0]
    assert first["linkage"] == json.loads((out / "linkage.json").read_text())
    costs = [c["cost"]["total"] for c in result["candidates"]]
    assert len(costs) >= 2
    assert costs == sorted(costs)
    joints = [
        np.array([j["xy"] for j in c["linkage"]["joints"].values()]) for c in result["candidates"]
    ]
    assert all(np.max(np.abs(a - b)) > 0.1 for i, a in enumerate(joints) for b in joints[:i])
    # Each candidate's motion starts at its linkage and reaches the key poses.
    for c in result["candidates"]:
        motion, linkage = c["motion"], c["linkage"]
        assert np.allclose(motion["joints"]["q0"][0], linkage["joints"]["q0"]["xy"])
        crank = np.array(motion["crank_deg"])
        reached = [int(np.argmin(np.abs(crank - a))) for a in linkage["pose_angles_deg"]]
        for body, poses in motion["bodies"].items():
            for i, step in enumerate(reached):
                achieved = linkage["achieved_poses"][body][i]
                assert poses[step]["x"] == pytest.approx(achieved["x"], abs=1e-4)
        # Its dimensions are its linkage's and its motion's.
        dims = c["dimensions"]
        assert dims["transmission_deg"] == {
            "min": pytest.approx(min(motion["transmission_deg"]), abs=1e-4),
            "max": pytest.approx(max(motion["transmission_deg"]), abs=1e-4),
        }
        assert dims["crank"]["from_deg"] == pytest.approx(motion["crank_deg"][0], abs=1e-4)
        for link in dims["links"]:
            for a, b, mm in link["lengths_mm"]:
                ends = (np.array(linkage["joints"][n]["xy"]) for n in (a, b))
                assert mm == pytest.approx(float(np.hypot(*(next(ends) - next(ends)))), abs=1e-3)
        folder = studio.workspace / c["folder"]
        assert (folder / "stack.json").is_file() == c["layerable"]
        record = json.loads((folder / "synthesis.json").read_text())
        assert c["outside_regions"] == record["outside_regions"]
        assert c["region_enlargement"] == record["region_enlargement"]
        status, svg = studio.fetch(c["files"]["preview.svg"])
        assert status == 200
        assert svg == (folder / "preview.svg").read_bytes()


def test_progress_reports_samples_rejections_and_the_filter(studio: Studio) -> None:
    status, answer = studio.call("POST", "/api/jobs", {"kind": "synth", "design": TRUCK, **QUICK})
    assert status == 202
    events = list(studio.events(answer["job"]))
    progress = [d for e, d in events if e == "progress"]
    sampled = [p for p in progress if "samples" in p]
    assert sampled[-1]["samples"] == QUICK["samples"]
    assert sum(sampled[-1]["removed"].values()) > 0
    iterations = [p["iteration"] for p in progress if "iteration" in p]
    assert iterations == list(range(1, QUICK["iterations"] + 1))
    best = [p["best_cost"] for p in progress if "best_cost" in p]
    assert best == sorted(best, reverse=True)
    assert events[-1][0] == "done"
    # The stream replays from the start for a page that connects late.
    assert list(studio.events(answer["job"])) == events


def _running(studio: Studio, body: dict[str, object]) -> str:
    """Start a job and wait for its first progress report; its id."""
    status, answer = studio.call("POST", "/api/jobs", body)
    assert status == 202, answer
    for event, _ in studio.events(answer["job"]):
        if event == "progress":
            return str(answer["job"])
    raise AssertionError(f"job {answer['job']} ended before its first progress report")


def _cancel(studio: Studio, job: str) -> None:
    status, answer = studio.call("POST", f"/api/jobs/{job}/cancel")
    assert (status, answer["state"]) == (200, "cancelled")
    assert [e for e, _ in studio.events(job)][-1] == "cancelled"


def test_one_job_at_a_time_and_a_cancelled_synth_stops_in_the_warm_worker(studio: Studio) -> None:
    wall_bed = json.loads((EXAMPLES / "wall-bed" / "design.json").read_text())
    job = _running(studio, {"kind": "synth", "design": wall_bed, "samples": 2_000_000})
    status, busy = studio.call("POST", "/api/jobs", {"kind": "synth", "design": TRUCK, **QUICK})
    assert status == 409
    assert job in busy["error"]["message"]
    before = _workers(studio)
    assert len(before) == 1
    _cancel(studio, job)
    # The next job runs at once in the same worker: it stopped at its next report.
    started = time.monotonic()
    event, data = studio.run({"kind": "synth", "design": TRUCK, **QUICK})
    assert event == "done", data
    assert _workers(studio) == before
    # 2,000,000 samples of wall-bed take minutes: the cancelled job did not run on first.
    assert time.monotonic() - started < 60


def test_a_cancelled_path_job_kills_the_worker(studio: Studio) -> None:
    curve = json.loads((EXAMPLES / "curves" / "kidney.json").read_text())
    job = _running(studio, {"kind": "path", "curve": curve, "time_limit_s": 300})
    before = _workers(studio)
    _cancel(studio, job)
    time.sleep(0.5)
    assert before.isdisjoint(_workers(studio))  # killed, and a fresh one started
    event, data = studio.run({"kind": "synth", "design": TRUCK, **QUICK})
    assert event == "done", data


LIVE = {"kind": "synth", "live": True, "design": TRUCK, "candidates": 1}


def test_a_live_job_replaces_the_live_job_before_it_and_no_other(studio: Studio) -> None:
    first = _running(studio, {**LIVE, "samples": 2_000_000})
    status, second = studio.call("POST", "/api/jobs", {**LIVE, "samples": 1000, "iterations": 2})
    assert status == 202
    assert [e for e, _ in studio.events(first)][-1] == "cancelled"
    events = list(studio.events(second["job"]))
    assert events[-1][0] == "done", events[-1]
    result = events[-1][1]["result"]
    assert re.fullmatch(r"live-\d+", result["run"])
    assert len(result["candidates"]) == 1
    status, job = studio.call("GET", f"/api/jobs/{second['job']}")
    assert job["live"] is True
    # Its candidate is one verify takes, as any run's.
    event, data = studio.run({"kind": "report", "run": result["run"], "candidate": 0})
    assert event == "done", data

    # A job that is not live is not replaced: the live one is refused as any other.
    full = _running(studio, {"kind": "synth", "design": TRUCK, "samples": 2_000_000})
    status, refused = studio.call("POST", "/api/jobs", {**LIVE, "samples": 1000})
    assert status == 409 and full in refused["error"]["message"]
    _cancel(studio, full)


def test_the_workspace_keeps_the_newest_live_runs_and_those_worked_on(studio: Studio) -> None:
    from linkwright.studio.work import LIVE_KEEP

    runs = []
    for seed in range(LIVE_KEEP + 2):
        event, data = studio.run({**LIVE, "samples": 1000, "iterations": 1, "seed": seed})
        assert event == "done", data
        runs.append(data["result"]["run"])
        if seed == 0:  # worked on: its report was written
            event, _ = studio.run({"kind": "report", "run": runs[0], "candidate": 0})
            assert event == "done"
    kept = [r for r in runs if (studio.workspace / r).is_dir()]
    assert kept == [runs[0], *runs[-LIVE_KEEP:]]


def test_no_linkage_is_an_answer_with_its_reason(studio: Studio) -> None:
    strict = dict(TRUCK, search={"min_transmission_deg": 89})
    event, data = studio.run({"kind": "synth", "design": strict, "samples": 500})
    assert event == "failed"
    assert data["status"] == 1
    assert "no valid linkage" in data["message"]
    assert "transmission" in data["message"]  # the constraint that removed them, and the fix
    # The advice names the page's field, not the command line's flag.
    assert "(the Samples field)" in data["message"] and "--samples" not in data["message"]


def test_verify_and_fabricate_a_candidate_as_the_commands_do(studio: Studio) -> None:
    event, data = studio.run({"kind": "synth", "design": TRUCK, "candidates": 1, **QUICK})
    run = data["result"]["run"]
    event, checked = studio.run({"kind": "verify", "run": run, "candidate": 0})
    assert event == "done", checked
    folder = studio.workspace / run / "c0"
    record = json.loads((folder / "verify.json").read_text())
    assert checked["result"]["passed"] is record["passed"]
    assert checked["result"]["failures"] == record["failures"]
    for url in checked["result"]["files"].values():
        assert (studio.workspace / url.removeprefix("/files/")).is_file()
    event, made = studio.run({"kind": "fabricate", "run": run, "candidate": 0})
    assert event == "done", made
    parts = made["result"]["parts"]
    record = json.loads((folder / "fabrication.json").read_text())
    assert [p["file"] for p in parts] == [p["file"] for p in record["parts"]]
    assert all((studio.workspace / p["png"].removeprefix("/files/")).is_file() for p in parts)
    event, page = studio.run({"kind": "report", "run": run, "candidate": 0})
    assert event == "done", page
    text = (studio.workspace / page["result"]["url"].removeprefix("/files/")).read_text()
    assert "garbage-truck" in text


def test_path_synthesis_draws_the_four_bar_it_found(studio: Studio) -> None:
    curve = json.loads((EXAMPLES / "curves" / "kidney.json").read_text())
    event, data = studio.run({"kind": "path", "curve": curve, "time_limit_s": 2})
    assert event == "done", data
    result = data["result"]
    fb = parse_fourbar(result["fourbar"], "fourbar")
    assert result["Q"] == pytest.approx(fb.Q)
    assert np.allclose(result["coupler"], fb.coupler_curve(360), atol=1e-3)
    frames = result["frames"]
    # The frames are a four-bar: its link lengths hold at every crank angle.
    C, D, E = (np.array(frames[k]) for k in ("C", "D", "E"))
    assert np.allclose(np.hypot(*(C - np.array(frames["A"])).T), fb.AC, atol=1e-3)
    assert np.allclose(np.hypot(*(D - np.array(frames["B"])).T), fb.BD, atol=1e-3)
    assert np.allclose(np.hypot(*(D - C).T), fb.CD, atol=1e-3)
    assert np.allclose(np.hypot(*(E - C).T), fb.CE, atol=1e-3)


def test_a_folder_named_on_the_command_line_is_shown(tmp_path: Path) -> None:
    out = tmp_path / "truck"
    assert cli.main(["synth", str(EXAMPLES / "garbage-truck" / "design.json"), "-o", str(out),
                     "--samples", "2000"]) == 0  # fmt: skip
    opened = start_studio(tmp_path / "ws", str(out))
    try:
        status, session = opened.call("GET", "/api/session")
        shown = session["opened"]
        assert shown["kind"] == "folder"
        assert shown["synth"]["candidates"][0]["linkage"] == json.loads(
            (out / "linkage.json").read_text()
        )
        assert shown["verify"] is None
        event, data = opened.run({"kind": "verify", "run": "opened", "candidate": 0})
        assert event == "done", data
        assert (out / "verify.json").is_file()  # written into the folder, as verify would
    finally:
        status, err = stop_studio(opened)
    assert status == 130, err


def test_an_original_xml_named_on_the_command_line_opens(tmp_path: Path) -> None:
    from linkwright.synthesis.design_xml import load_xml_design

    xml = tmp_path / "bed.xml"
    xml.write_text(BED)
    opened = start_studio(tmp_path / "ws", str(xml), "--port", "0")
    try:
        status, session = opened.call("GET", "/api/session")
    finally:
        code, err = stop_studio(opened)
    assert status == 200
    assert code == 130, err
    assert session["opened"]["kind"] == "design"
    assert session["opened"]["design"] == load_xml_design(xml).to_json()


def test_a_bad_file_on_the_command_line_is_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    done = subprocess.run(
        [sys.executable, "-m", "linkwright", "studio", str(bad), "--out", str(tmp_path / "w")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert str(bad) in done.stderr
    assert done.stdout == ""


@pytest.mark.slow
def test_a_worker_that_must_compile_says_so_until_it_is_ready(tmp_path: Path) -> None:
    """Kernels compiled at run time, from a cache whose kernels are all there but the mark
    of a complete one: the worker runs
    the compile (here only loads), and /api/worker and the session say what it does until
    it is warm, and the terminal says it too."""
    from linkwright.synthesis.synth import jit

    assert jit.is_complete(jit.CACHE), "run `make kernels` (make test does)"
    cache = tmp_path / "cache"
    shutil.copytree(jit.CACHE, cache)
    (cache / jit.MANIFEST).unlink()
    env = {"LINKWRIGHT_KERNELS": "jit", "LINKWRIGHT_KERNEL_CACHE": str(cache)}
    server = start_studio(tmp_path / "w", env=env)
    try:
        seen = []
        deadline = time.monotonic() + 300.0  # the compile's loads, at load 8 on 2 cores
        while time.monotonic() < deadline:
            status, worker = server.call("GET", "/api/worker")
            assert status == 200
            seen.append(worker)
            if worker["ready"]:
                break
            time.sleep(0.05)
        compiling = [w["compiling"] for w in seen if w["compiling"]]
        assert compiling and "compiling the synthesis kernels" in compiling[0], seen[-3:]
        assert "once" in compiling[0] and str(cache) in compiling[0]
        assert seen[-1] == {"ready": True, "compiling": None}
        session = server.call("GET", "/api/session")[1]
        assert session["worker_ready"] is True and session["worker_compiling"] is None
        assert jit.is_complete(cache)
        assert "compiling the synthesis kernels" in server.log.read_text()
    finally:
        stop_studio(server)


# Stopping whatever is open --------------------------------------------------------------


def _group(pgid: int) -> set[int]:
    """The live processes of process group ``pgid``."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        fields = process_stat(int(stat.parent.name))
        if fields is not None and fields[0] != "Z" and int(fields[2]) == pgid:
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    fields = process_stat(pid)
    return fields is not None and fields[0] != "Z"


def _warm(studio: Studio) -> None:
    """Wait for its worker to load the kernels (minutes of margin on a loaded machine)."""
    deadline = time.monotonic() + 300.0
    while not studio.call("GET", "/api/worker")[1]["ready"]:
        assert time.monotonic() < deadline, "the studio's worker never became ready"
        time.sleep(0.1)


def _interrupted(studio: Studio) -> tuple[int, str, float]:
    """Ctrl-C: its exit status, its stderr, and the seconds from the signal to its exit."""
    sent = time.monotonic()
    studio.process.send_signal(signal.SIGINT)
    studio.process.wait(timeout=60)
    return studio.process.returncode, studio.log.read_text(), time.monotonic() - sent


def _connect(studio: Studio, request: str) -> socket.socket:
    """A connection that has sent ``request`` (its head: the Host and cookie are added)."""
    method_line, _, rest = request.partition("\r\n")
    head = f"{method_line}\r\nHost: 127.0.0.1:{studio.port}\r\nCookie: {studio.cookie}\r\n"
    sock = socket.create_connection(("127.0.0.1", studio.port), timeout=60)
    sock.sendall((head + rest).encode())
    return sock


def _read_until(sock: socket.socket, marker: bytes) -> bytes:
    got = b""
    while marker not in got:
        chunk = sock.recv(65536)
        assert chunk, f"closed before {marker!r}: {got!r}"
        got += chunk
    return got


def _read_to_end(sock: socket.socket) -> bytes:
    got = b""
    while chunk := sock.recv(65536):
        got += chunk
    return got


@pytest.mark.alone  # times a stop against a bare one measured beside it
def test_ctrl_c_stops_it_within_2_s_whatever_its_clients_hold_open(tmp_path: Path) -> None:
    """Issue 26, item 9: with a half-sent request open it took 6.5 s to stop. Here it holds
    a half-sent request, an idle keep-alive connection and the event stream of a path job
    whose portfolio runs in processes of the worker's own; Ctrl-C must end it within 2 s
    more than a studio with nothing open takes (measured just before: the interpreter's
    exit on this machine, now), exit 130, with every process of the worker gone, each
    client answered or closed, and no traceback."""
    bare = start_studio(tmp_path / "bare")
    try:
        _warm(bare)
        status, err, bare_s = _interrupted(bare)
    finally:
        kill_studio(bare)
    assert status == 130 and "Traceback" not in err, err

    busy = start_studio(tmp_path / "busy")
    workers: set[int] = set()
    try:
        _warm(busy)
        workers = _workers(busy)
        (worker,) = workers
        curve = json.loads((EXAMPLES / "curves" / "kidney.json").read_text())
        # SCIP's global search runs in processes, and no Q is low enough to stop it early.
        job = {"kind": "path", "curve": curve, "method": "global", "time_limit_s": 300,
               "threshold_q": 1e-6}  # fmt: skip
        status, answer = busy.call("POST", "/api/jobs", job)
        assert status == 202, answer
        stream = _connect(busy, f"GET /api/jobs/{answer['job']}/events HTTP/1.1\r\n\r\n")
        _read_until(stream, b"event: progress")
        deadline = time.monotonic() + 120.0
        while len(group := _group(worker)) < 2:  # the portfolio's processes are running
            assert time.monotonic() < deadline, "the path job started no processes"
            time.sleep(0.1)
        half = _connect(
            busy,
            "POST /api/jobs HTTP/1.1\r\nContent-Type: application/json\r\n"
            "Content-Length: 1000\r\n\r\n{",
        )
        idle = _connect(busy, "GET /api/worker HTTP/1.1\r\n\r\n")
        _read_until(idle, b'"compiling":null}')  # answered; the connection stays open
        time.sleep(0.3)  # the half-sent body has reached the server's handler

        status, err, took_s = _interrupted(busy)
        assert status == 130, err
        assert err.strip().endswith("linkwright studio: interrupted"), err
        assert "Traceback" not in err and "ERROR" not in err, err
        assert took_s <= 2.0 + bare_s, (
            f"stopped in {took_s:.2f} s; with nothing open {bare_s:.2f} s"
        )
        assert [pid for pid in group if _alive(pid)] == []
        assert _read_to_end(half).startswith(b"HTTP/1.1 503 ")  # told, not left hanging
        assert b"event: cancelled" in _read_to_end(stream)
        assert _read_to_end(idle) == b""
    finally:
        kill_studio(busy, *workers)


@pytest.mark.parametrize(
    ("signum", "status", "words"),
    [(signal.SIGTERM, 143, "terminated (SIGTERM)"), (signal.SIGHUP, 129, "hung up (SIGHUP)")],
)
def test_sigterm_and_sighup_stop_it_as_every_command_and_an_ignored_sigint_stays_ignored(
    tmp_path: Path, signum: int, status: int, words: str
) -> None:
    """A studio started with SIGINT ignored (``nohup``, a script's background job) keeps
    serving on Ctrl-C; SIGTERM and SIGHUP stop it with a request half sent, with their
    exit status and line (docs/exit-status.md), its worker gone and the request answered."""
    studio = start_studio(tmp_path / "ws", sigint=signal.SIG_IGN)
    workers: set[int] = set()
    try:
        workers = _workers(studio)
        (worker,) = workers
        half = _connect(
            studio,
            "POST /api/design/check HTTP/1.1\r\nContent-Type: application/json\r\n"
            "Content-Length: 1000\r\n\r\n{",
        )
        studio.process.send_signal(signal.SIGINT)
        time.sleep(0.5)
        assert studio.process.poll() is None
        assert studio.call("GET", "/api/worker")[0] == 200
        studio.process.send_signal(signum)
        studio.process.wait(timeout=60)
        err = studio.log.read_text()
        assert studio.process.returncode == status, err
        assert err.strip().endswith(f"linkwright studio: {words}"), err
        assert "Traceback" not in err and "ERROR" not in err, err
        assert not _alive(worker)
        assert _read_to_end(half).startswith(b"HTTP/1.1 503 ")
    finally:
        kill_studio(studio, *workers)
