"""The studio's server over real HTTP (`linkwright studio` in a subprocess): its answers
cross-checked against the commands and readers it wraps, its bad-request answers, one job
at a time, a cancel that kills the worker, and a clean Ctrl-C."""

from __future__ import annotations

import json
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from linkwright import cli
from linkwright.synthesis.design import parse_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.path.fourbar import parse_fourbar
from tests.linkwright.studio import EXAMPLES, Studio, start_studio, stop_studio
from tests.synthesis.test_design_xml import BED

pytestmark = pytest.mark.slow

TRUCK = json.loads((EXAMPLES / "garbage-truck" / "design.json").read_text())
QUICK = {"samples": 3000, "iterations": 5, "seed": 3}


def _children(pid: int) -> set[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.add(int(stat.parent.name))
    return out


def _workers(studio: Studio) -> set[int]:
    def spawned(pid: int) -> bool:
        try:
            return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False

    return {p for p in _children(studio.process.pid) if spawned(p)}


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    running = start_studio(tmp_path_factory.mktemp("workspace"), "--port", "0")
    yield running
    status, err = stop_studio(running)
    assert status == 0, err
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
        folder = studio.workspace / c["folder"]
        assert (folder / "stack.json").is_file() == c["layerable"]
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


def test_one_job_at_a_time_and_a_cancel_kills_the_worker(studio: Studio) -> None:
    wall_bed = json.loads((EXAMPLES / "wall-bed" / "design.json").read_text())
    status, answer = studio.call(
        "POST", "/api/jobs", {"kind": "synth", "design": wall_bed, "samples": 2_000_000}
    )
    assert status == 202
    job = answer["job"]
    for event, _ in studio.events(job):
        if event == "progress":
            break
    status, busy = studio.call("POST", "/api/jobs", {"kind": "synth", "design": TRUCK, **QUICK})
    assert status == 409
    assert job in busy["error"]["message"]
    before = _workers(studio)
    assert len(before) == 1
    status, answer = studio.call("POST", f"/api/jobs/{job}/cancel")
    assert (status, answer["state"]) == (200, "cancelled")
    assert [e for e, _ in studio.events(job)][-1] == "cancelled"
    time.sleep(0.5)
    after = _workers(studio)
    assert before.isdisjoint(after)  # killed, and a fresh one started
    event, data = studio.run({"kind": "synth", "design": TRUCK, **QUICK})
    assert event == "done", data


def test_no_linkage_is_an_answer_with_its_reason(studio: Studio) -> None:
    strict = dict(TRUCK, search={"min_transmission_deg": 89})
    event, data = studio.run({"kind": "synth", "design": strict, "samples": 500})
    assert event == "failed"
    assert data["status"] == 1
    assert "no valid linkage" in data["message"]
    assert "transmission" in data["message"]  # the constraint that removed them, and the fix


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
    assert status == 0, err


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
    assert code == 0, err
    assert session["opened"]["kind"] == "design"
    assert session["opened"]["design"] == load_xml_design(xml).to_json()


def test_a_bad_file_on_the_command_line_is_exit_2(tmp_path: Path) -> None:
    import subprocess
    import sys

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
    """A cache whose kernels are all there but the mark of a complete one: the worker runs
    the compile (here only loads), and /api/worker and the session say what it does until
    it is warm, and the terminal says it too."""
    from linkwright.synthesis.synth import jit

    assert jit.is_complete(jit.CACHE), "run `make kernels` (make test does)"
    cache = tmp_path / "cache"
    shutil.copytree(jit.CACHE, cache)
    (cache / jit.MANIFEST).unlink()
    server = start_studio(tmp_path / "w", env={"LINKWRIGHT_KERNEL_CACHE": str(cache)})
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
