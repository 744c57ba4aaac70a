"""What the studio's jobs do, in its worker process: synthesis with its best few
candidates, verify, fabricate, the report, and path synthesis, each written into a run
folder of the workspace the way the commands write theirs.

Each job takes its request (already checked by the server with the CLI's readers), the
workspace and ``emit(event, data)`` for progress, and returns the result the page shows
(docs/studio-api.md). Errors are the library's own: `LinkwrightError` (exit status 1 or
2) or, for a bug, anything else.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.errors import LinkwrightError, NoSolutionError
from linkwright.synthesis.geometry import wrap_angle
from linkwright.synthesis.linkage import Linkage, load_linkage

if TYPE_CHECKING:  # the kernels load when a job or a linkage is assessed, not on import
    from linkwright.synthesis.assess import Assessment

Emit = Callable[[str, dict[str, Any]], None]

# How far off a key pose may be before the page says why: a printed part is this exact.
POSE_TOLERANCE_MM = 0.5
POSE_TOLERANCE_DEG = 0.5
# Four-bar path frames the page animates, and points of the drawn coupler curve.
PATH_FRAMES = 72
COUPLER_POINTS = 360
# Live runs (live-N) the workspace keeps: the newest few, for the page that still shows
# one, and any whose candidate was verified, fabricated or reported. A drag writes one a
# second or so; the rest are deleted as each new one is written.
LIVE_KEEP = 3
_WORKED_ON = ("verify.json", "fabrication.json", "report.html")


def file_url(workspace: Path, path: Path) -> str:
    return "/files/" + path.relative_to(workspace).as_posix()


def new_run(workspace: Path, prefix: str) -> Path:
    """A fresh ``prefix-N`` folder in the workspace (N one above the highest there)."""
    workspace.mkdir(parents=True, exist_ok=True)
    taken = [
        int(p.name.rsplit("-", 1)[1])
        for p in workspace.glob(f"{prefix}-*")
        if p.name.rsplit("-", 1)[1].isdigit()
    ]
    n = max(taken, default=0) + 1
    while True:
        folder = workspace / f"{prefix}-{n}"
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            n += 1


# Synthesis ---------------------------------------------------------------------------------


def check_for_synth(design: Design) -> None:
    """What `linkwright synth` refuses before it searches, beyond reading the design (which
    `parse_design` did): a key pose nearer a fixed or another moving body than the printing
    gap (`check_pose_gaps`, the gap `synthesize` itself uses). The studio's design check and
    its synth job both call this, so a design the page calls valid is one synth takes."""
    from linkwright.synthesis.stack import FabParams
    from linkwright.synthesis.synth.run import check_pose_gaps

    check_pose_gaps(design, FabParams().snapped().gap_mm)


def synth(request: dict[str, Any], workspace: Path, emit: Emit) -> dict[str, Any]:
    """``synth`` with its best ``candidates``, each in a folder ``run-N/cI`` of its own
    (``c0`` the winner), as ``linkwright synth`` would write it; ``live-N`` for a live
    request (`LIVE_KEEP`)."""
    from linkwright.synthesis.stage import write_synth
    from linkwright.synthesis.synth.run import synthesize

    design = _searched(parse_design(request["design"], "design"), request)
    start = time.perf_counter()

    def progress(stage: str, fraction: float, /, **detail: Any) -> None:
        emit(
            "progress",
            {
                "stage": stage,
                "fraction": fraction,
                "elapsed_s": time.perf_counter() - start,
                **detail,
            },
        )

    try:
        result = synthesize(design, progress=progress, candidates=int(request.get("candidates", 4)))
    except NoSolutionError as exc:
        # The advice names the command line's flag and the design's field; on the page they
        # are the Samples and the Min. transmission angle fields.
        message = str(exc).replace("(--samples)", "(the Samples field)")
        message = message.replace(
            "a lower search.min_transmission_deg", "a lower Min. transmission angle"
        )
        raise NoSolutionError(message) from None
    live = bool(request.get("live"))
    run = new_run(workspace, "live" if live else "run")
    candidates = []
    try:
        for i in range(len(result.candidates)):
            progress("writing", (i + 1) / len(result.candidates))  # a cancel stops here too
            folder = run / f"c{i}"
            write_synth(design, result.for_candidate(i), folder, design.search.step_deg)
            candidates.append(candidate_view(workspace, folder, design, i))
    except BaseException:
        shutil.rmtree(run, ignore_errors=True)  # no half-written run is left
        raise
    if live:
        prune_live_runs(workspace)
    return {
        "run": run.name,
        "design": design.to_json(),
        "summary": summary(design, result.record),
        "record": result.record,
        "candidates": candidates,
        "seconds": time.perf_counter() - start,
    }


def prune_live_runs(workspace: Path) -> None:
    """Delete the live runs older than the newest `LIVE_KEEP` that nobody worked on."""
    runs = [p for p in workspace.glob("live-*") if p.name[5:].isdigit() and p.is_dir()]
    runs.sort(key=lambda p: int(p.name[5:]))
    for run in runs[:-LIVE_KEEP]:
        if not any(any(run.glob(f"c*/{name}")) for name in _WORKED_ON):
            shutil.rmtree(run, ignore_errors=True)


def _searched(design: Design, request: dict[str, Any]) -> Design:
    """``design`` with the request's samples, iterations and seed, where it gives them."""
    given = {k: request[k] for k in ("samples", "iterations", "seed") if request.get(k) is not None}
    return replace(design, search=replace(design.search, **given)) if given else design


def summary(design: Design, record: dict[str, Any]) -> str:
    counts = record["counts"]
    return (
        f"{design.name}: {record['topology']}, cost {record['cost']['total']:.4g}; "
        f"{counts['valid']} of {counts['samples']} samples valid; "
        f"{record['times_s']['total']:.1f} s"
    )


def candidate_view(workspace: Path, folder: Path, design: Design, index: int) -> dict[str, Any]:
    """What the page shows of one candidate folder: synth's files in it, or a folder with
    only a design and a linkage (its motion and pose errors computed, no costs)."""
    from linkwright.synthesis.motion import simulate_motion

    record_file = folder / "synthesis.json"
    record = json.loads(record_file.read_text()) if record_file.is_file() else {}
    linkage = load_linkage(folder / "linkage.json")
    motion_file = folder / "motion.json"
    if motion_file.is_file():
        motion = json.loads(motion_file.read_text())
    else:
        motion = simulate_motion(design, linkage, design.search.step_deg).to_json()
    pose_errors = record.get("pose_errors") or achieved_errors(design, linkage)
    files = {
        p.name: file_url(workspace, p)
        for p in sorted(folder.iterdir())
        if p.is_file() and not p.name.startswith(".")
    }
    return {
        "index": index,
        "folder": folder.relative_to(workspace).as_posix(),
        "mechanism": record.get("mechanism", linkage.mechanism),
        "topology": record.get("topology", linkage.mechanism),
        "label": label(record.get("topology", ""), linkage),
        "cost": record.get("cost"),
        "layerable": bool(record.get("layerable", (folder / "stack.json").is_file())),
        "mean_link_mm": record.get("mean_link_mm"),
        "min_transmission_deg": record.get(
            "min_transmission_deg", float(min(motion["transmission_deg"]))
        ),
        "pose_errors": pose_errors,
        # How far the joints lie outside their linkage regions, and whether the search had
        # to enlarge the regions (synthesis/synth/regions.py); None for a bare linkage.
        "outside_regions": record.get("outside_regions"),
        "region_enlargement": record.get("region_enlargement"),
        "off": off_reasons(design, record.get("topology", ""), pose_errors),
        "dimensions": dimensions(linkage, motion["crank_deg"], motion["transmission_deg"]),
        "linkage": linkage.to_json(),
        "motion": motion,
        "files": files,
    }


def dimensions(
    linkage: Linkage, crank_deg: list[float], transmission_deg: list[float]
) -> dict[str, Any]:
    """The page's dimensions panel: the joints at the first pose, each link's lengths (every
    pair of its joints), the crank and how far it turns over ``crank_deg`` (the motion's
    steps), the range of the worst loop's transmission angle over them (90 ideal, 0 a dead
    centre) and each loop's Grashof type (`grashof.loops`). Lengths in mm, angles in deg."""
    from itertools import combinations

    from linkwright.synthesis.grashof import loops

    xy = {j.name: j.xy for j in linkage.joints}

    def mm(a: str, b: str) -> float:
        return round(math.dist(xy[a], xy[b]), 4)

    crank = linkage.crank
    slider = linkage.slider
    return {
        "joints": [
            {
                "name": j.name,
                "x_mm": round(float(j.xy[0]), 4),
                "y_mm": round(float(j.xy[1]), 4),
                "ground": j.ground,
            }
            for j in linkage.joints
        ],
        "links": [
            {
                "name": link.name,
                "body": link.body,
                "lengths_mm": [[a, b, mm(a, b)] for a, b in combinations(link.joints, 2)],
            }
            for link in linkage.links
        ],
        "slider": None
        if slider is None
        else {"joint": slider.joint, "stroke_mm": [round(v, 4) for v in slider.stroke_mm]},
        "crank": {
            "link": linkage.crank_link.name,
            "ground": crank.ground,
            "tip": crank.tip,
            "length_mm": mm(crank.ground, crank.tip),
            "from_deg": round(float(crank_deg[0]), 4),
            "to_deg": round(float(crank_deg[-1]), 4),
        },
        "transmission_deg": {
            "min": round(float(min(transmission_deg)), 4),
            "max": round(float(max(transmission_deg)), 4),
        },
        "loops": [loop.to_json() for loop in loops(linkage)],
    }


def label(topology: str, linkage: Linkage) -> str:
    """The linkage's name as an engineer says it: 4R four-bar, Watt-I six-bar, ..."""
    if linkage.slider is not None:
        return "RRRP slider-crank"
    bars = len(linkage.links) + 1  # the ground is a link too
    named = {4: "4R four-bar", 6: "Watt-I six-bar"}
    if topology == "series":
        return f"{len(linkage.body_links())} four-bars in series"
    return named.get(bars, f"{bars}-bar chain")


def achieved_errors(design: Design, linkage: Linkage) -> dict[str, list[dict[str, float]]]:
    """Per body and key pose, how far the linkage's achieved pose is from the input one:
    the frame origin [mm] and the angle [deg]."""
    out = {}
    for body in design.moving_bodies:
        rows = []
        for want, got in zip(body.poses, linkage.achieved_poses[body.name], strict=True):
            turn = float(wrap_angle(got.theta_rad - want.theta_rad))
            rows.append(
                {
                    "position_mm": math.hypot(got.x_mm - want.x_mm, got.y_mm - want.y_mm),
                    "angle_deg": abs(math.degrees(turn)),
                }
            )
        out[body.name] = rows
    return out


def off_reasons(
    design: Design, topology: str, pose_errors: dict[str, list[dict[str, float]]]
) -> list[str]:
    """Why a key pose is missed by more than a print's tolerance, one line per pose."""
    weights = design.weights
    others = {
        "smoothness": weights.smoothness,
        "location": weights.location,
        "size": weights.size,
    }
    traded = [f"{name} ({w:g})" for name, w in others.items() if w > 0]
    exact = _exact_poses(topology, len(design.moving_bodies))
    reasons = []
    for body, errors in pose_errors.items():
        for i, e in enumerate(errors):
            mm, deg = e["position_mm"], e["angle_deg"]
            if mm <= POSE_TOLERANCE_MM and deg <= POSE_TOLERANCE_DEG:
                continue
            why = []
            if exact is not None and design.n_poses > exact:
                kind = "four-bar" if topology == "chain" else topology
                why.append(f"a {kind} passes through at most {exact} poses exactly")
            if traded:
                why.append(
                    f"the cost trades accuracy ({weights.accuracy:g}) against "
                    f"{', '.join(traded)}: raise accuracy or try the accuracy-only preset"
                )
            if not why:
                why.append("the hard constraints (defects, collisions) keep it from the pose")
            reasons.append(
                f"{body}, pose {i + 1}: off by {mm:.2f} mm and {deg:.2f} deg; " + ("; ".join(why))
            )
    return reasons


def _exact_poses(topology: str, n_bodies: int) -> int | None:
    """How many poses a body of this linkage can meet exactly, where known: Burmester's
    five for the four-bar's coupler (the one-body chain: its two RR dyads), four for the
    slider-crank's (its slider point, on a line through four poses at most: Ball's
    points)."""
    if topology == "chain" and n_bodies == 1:
        return 5
    return 4 if topology == "slider-crank" else None


# A linkage whose joints were moved --------------------------------------------------------


def edited_view(design: Design, linkage: Linkage) -> dict[str, Any]:
    """What the page shows of ``linkage`` (a candidate whose joints were dragged) for
    ``design``: synthesis's verdict on it (`synthesis.assess`), its motion through the key
    poses and the pose errors there, or, for one that does not move through them, the
    linkage standing at the first pose and why (``failed``, ``failure``)."""
    from linkwright.synthesis.assess import assess
    from linkwright.synthesis.motion import simulate_motion

    verdict = assess(design, linkage)
    shown = verdict.matched or linkage
    if verdict.motion is not None:
        motion = verdict.motion.to_json()
    else:
        # Standing at its first crank angle, where its own joints assemble it.
        first = [linkage.first_crank_angle_deg] * design.n_poses
        standing = replace(linkage, pose_angles_deg=np.array(first))
        motion = simulate_motion(design, standing, design.search.step_deg).to_json()
    pose_errors = achieved_errors(design, verdict.matched) if verdict.matched else {}
    topology = verdict.family.topology
    return {
        "mechanism": verdict.family.name,
        "topology": topology,
        "label": label(topology, shown),
        "moves": verdict.matched is not None,
        **_verdict(design, verdict),
        "min_transmission_deg": verdict.min_transmission_deg,
        "pose_errors": pose_errors,
        "off": off_reasons(design, topology, pose_errors),
        "dimensions": dimensions(shown, motion["crank_deg"], motion["transmission_deg"]),
        "linkage": shown.to_json(),
        "motion": motion,
    }


def _verdict(design: Design, verdict: Assessment) -> dict[str, Any]:
    """The assessment's parts that a saved edited candidate keeps too."""
    from linkwright.synthesis.assess import FAILURE

    failure = None if verdict.failed is None else FAILURE[verdict.failed]
    if verdict.failed == "transmission":
        failure = (
            f"{failure} ({verdict.min_transmission_deg:.1f}° against "
            f"{design.search.min_transmission_deg:g}°)"
        )
    return {
        "failed": verdict.failed,
        "failure": failure,
        "checks": verdict.checks,
        "cost": verdict.cost,
        "mean_link_mm": verdict.mean_link_mm,
        "outside_regions": verdict.outside_regions,
    }


def save_edited(
    workspace: Path, design: Design, linkage: Linkage, source: str | None
) -> dict[str, Any]:
    """Write ``linkage`` (dragged from the candidate in folder ``source``) as candidate 0
    of a new run ``edit-N``, with its depth stack planned as synth plans one (none, and
    ``no_layering`` says why, when no collision-free ordering exists), so that verify and
    fabricate take it; the page's candidate for it, marked ``edited``. `NoSolutionError`
    for a linkage that does not move through the key poses."""
    from linkwright.synthesis.assess import assess
    from linkwright.synthesis.layering import NoLayeringError
    from linkwright.synthesis.stack import plan_stack
    from linkwright.synthesis.stage import write_edited

    verdict = assess(design, linkage)
    if verdict.matched is None:
        why = _verdict(design, verdict)["failure"]
        raise NoSolutionError(f"the edited linkage does not move through the key poses: {why}")
    no_layering = None
    try:
        stack = plan_stack(design, verdict.matched)
    except NoLayeringError as exc:
        stack, no_layering = None, str(exc)
    folder = new_run(workspace, "edit") / "c0"
    try:
        write_edited(design, verdict.matched, stack, folder, design.search.step_deg)
    except BaseException:
        shutil.rmtree(folder.parent, ignore_errors=True)  # no half-written run is left
        raise
    return {
        **candidate_view(workspace, folder, design, 0),
        **_verdict(design, verdict),
        "layerable": stack is not None,
        "no_layering": no_layering,
        "edited": {"from": source},
    }


# Verify, fabricate, report -----------------------------------------------------------------


def candidate_folder(workspace: Path, request: dict[str, Any]) -> Path:
    return workspace / str(request["run"]) / f"c{int(request['candidate'])}"


def verify(request: dict[str, Any], workspace: Path, emit: Emit) -> dict[str, Any]:
    """``linkwright verify`` of a candidate folder; a failed verdict is a result, not an
    error (the page shows why)."""
    from linkwright.sim.stage import write_verification
    from linkwright.sim.verify import VerifySettings, verify_folder

    folder = candidate_folder(workspace, request)
    emit("progress", {"stage": "verify: simulating", "fraction": 0.1})
    result = verify_folder(folder, VerifySettings())

    def progress(text: str) -> None:
        emit("progress", {"stage": text, "fraction": 0.7})

    write_verification(result, folder, render=True, progress=progress)
    return verify_view(workspace, folder)


def verify_view(workspace: Path, folder: Path) -> dict[str, Any]:
    record = json.loads((folder / "verify.json").read_text())
    files = {
        name: file_url(workspace, folder / name)
        for name in ("torque.png", "clearance.png", "animation.gif", "model.xml")
        if (folder / name).is_file()
    }
    return {
        "passed": bool(record.get("passed")),
        "failures": list(record.get("failures", [])),
        "verify": record,
        "files": files,
    }


def fabricate(request: dict[str, Any], workspace: Path, emit: Emit) -> dict[str, Any]:
    """``linkwright fabricate`` of a candidate folder, with a picture of each part."""
    from linkwright.fabrication.pipeline import fabricate as make
    from linkwright.report import part_pictures

    folder = candidate_folder(workspace, request)
    emit("progress", {"stage": "fabricate: parts and checks", "fraction": 0.1})
    record = make(folder, None, folder, pictures=True).record
    emit("progress", {"stage": "fabricate: part pictures", "fraction": 0.8})
    files = sorted({p["file"] for p in record["parts"]})
    pictures = folder / "pictures"
    pictures.mkdir(exist_ok=True)
    for name, png in part_pictures(folder, files).items():
        (pictures / (Path(name).stem + ".png")).write_bytes(png)
    return fabricate_view(workspace, folder)


def fabricate_view(workspace: Path, folder: Path) -> dict[str, Any]:
    record = json.loads((folder / "fabrication.json").read_text())
    parts = []
    for part in record["parts"]:
        png = folder / "pictures" / (Path(part["file"]).stem + ".png")
        parts.append(
            {
                "name": part.get("name", Path(part["file"]).stem),
                "file": part["file"],
                "count": part.get("count", 1),
                "stl": file_url(workspace, folder / part["file"]),
                "png": file_url(workspace, png) if png.is_file() else None,
            }
        )
    files: dict[str, Any] = {
        name: file_url(workspace, folder / name)
        for name in ("assembly.3mf", "assembly.svg")
        if (folder / name).is_file()
    }
    files["plates"] = [file_url(workspace, p) for p in sorted((folder / "plates").glob("*.3mf"))]
    return {"fabrication": record, "parts": parts, "files": files}


def report(request: dict[str, Any], workspace: Path, emit: Emit) -> dict[str, Any]:
    """The ``design`` command's report.html, from what the candidate folder holds; its
    command box gives the stage commands that make the folder again."""
    from linkwright.report import folder_report

    folder = candidate_folder(workspace, request)
    emit("progress", {"stage": "report: writing", "fraction": 0.2})
    return {"url": file_url(workspace, folder_report(folder))}


# Path synthesis ----------------------------------------------------------------------------


def path(request: dict[str, Any], workspace: Path, emit: Emit) -> dict[str, Any]:
    """``linkwright path`` of the request's curve, its progress the best Q so far and the
    time spent against the time limit."""
    from linkwright.synthesis.kinematics import compile_plan, solve
    from linkwright.synthesis.path.curve import parse_curve
    from linkwright.synthesis.path.portfolio import PathSettings, synthesize
    from linkwright.synthesis.path.stage import synthesis_deadline, write_path

    started = time.monotonic()
    curve = parse_curve(request["curve"], "curve")
    limit = float(request.get("time_limit_s") or 5.0)
    settings = PathSettings(
        method=str(request.get("method") or "auto"),
        time_limit_s=limit,
        threshold_q=float(request.get("threshold_q") or 0.5),
        jobs=2,
        seed=int(request.get("seed") or 0),
        coupler=str(request.get("coupler") or "collinear"),
    )
    start = time.perf_counter()
    best = {"q": math.inf, "stage": ""}
    done = threading.Event()

    def tell() -> None:
        elapsed = time.perf_counter() - start
        data: dict[str, Any] = {
            "stage": f"path: {best['stage'] or 'searching'}",
            "fraction": min(1.0, elapsed / limit),
            "elapsed_s": elapsed,
        }
        if math.isfinite(best["q"]):  # type: ignore[arg-type]
            data["best_q"] = best["q"]
        emit("progress", data)

    def better(q: float, stage: str) -> None:
        best.update(q=q, stage=stage)
        tell()

    def ticker() -> None:
        while not done.wait(0.25):
            tell()

    clock = threading.Thread(target=ticker, daemon=True)
    clock.start()
    try:
        result = synthesize(
            curve, settings, on_better=better, deadline=synthesis_deadline(started, limit)
        )
    finally:
        done.set()
        clock.join()
    run = new_run(workspace, "path")
    write_path(curve, result, run)
    fb = result.fourbar
    angles = np.linspace(0.0, 2.0 * np.pi, PATH_FRAMES, endpoint=False)
    points = fb.points(angles)
    linkage = fb.to_linkage()
    conf = solve(compile_plan(linkage), linkage.xy, angles)
    turn = np.degrees(conf.worst_transmission_rad()[0][conf.valid[0]])
    return {
        "run": run.name,
        "Q": fb.Q,
        "met": result.met_threshold,
        "fourbar": fb.to_json(),
        "target": np.round(curve.points, 4).tolist(),
        "coupler": np.round(fb.coupler_curve(COUPLER_POINTS), 4).tolist(),
        "frames": {
            "A": np.round(fb.A, 4).tolist(),
            "B": np.round(fb.B, 4).tolist(),
            **{k: np.round(getattr(points, k)[0], 4).tolist() for k in ("C", "D", "E")},
        },
        # The four-bar as the one Linkage model (A q0, B r0, C p1, D q1) over a whole turn.
        "dimensions": dimensions(linkage, np.degrees(angles).tolist(), turn.tolist()),
        "bound": fb.bound,
        "bound_text": fb.bound_text(),
        "task": fb.task,
        "result_text": fb.result_text(),
        "files": {
            name: file_url(workspace, run / name)
            for name in ("fourbar.png", "fourbar.json", "linkage.json")
            if (run / name).is_file()
        },
    }


# The worker's start-up: the compiled kernels, loaded once before the first job ------------


def warm_up() -> None:
    """Run a tiny synthesis of each mechanism family on bundled designs, so that the
    first job does not pay for loading (or, on a fresh install, compiling) the kernels."""
    from linkwright.pipeline import EXAMPLES
    from linkwright.synthesis.design import load_design
    from linkwright.synthesis.synth.run import synthesize

    for name in ("garbage-truck", "bulldozer"):
        design = load_design(EXAMPLES / name / "design.json")
        design = replace(design, search=replace(design.search, samples=256, iterations=1))
        # 256 samples may find nothing: the kernels ran, which is the point.
        with contextlib.suppress(LinkwrightError):
            synthesize(design, jobs=1)


JOBS: dict[str, Callable[[dict[str, Any], Path, Emit], dict[str, Any]]] = {
    "synth": synth,
    "verify": verify,
    "fabricate": fabricate,
    "report": report,
    "path": path,
}
