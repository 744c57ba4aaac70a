"""``report.html``: one self-contained page over a `design` run's folder.

Everything is inside the file (SVG inline, PNG/GIF as base64 data URIs, CSS inline, no
network), so the page can be mailed or archived alone. A run that stopped at a stage
says so at the top, and the sections it did not reach say "not reached".
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.linkage import Linkage

# The page's sections, in order: (id, heading). Tests check for every one.
SECTIONS: tuple[tuple[str, str], ...] = (
    ("summary", "Summary"),
    ("sketch", "Input sketch"),
    ("mechanism", "The mechanism in motion"),
    ("linkage", "Linkage dimensions"),
    ("synthesis", "Synthesis: cost and rejections"),
    ("verification", "MuJoCo verification"),
    ("parts", "Parts"),
    ("plate", "Print plate"),
    ("drive", "Drive it on the rig"),
)
# The element the page's script adds once every image has decoded: a headless browser's
# DOM dump shows it only if the page loaded without a broken picture or a script error.
LOADED_MARKER = "report-loaded"

_BODY_COLOURS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")


@dataclass(frozen=True)
class StageOutcome:
    """One stage of the run: passed, failed (with its reason) or not reached (``seconds`` None)."""

    name: str
    passed: bool
    seconds: float | None = None
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        status = "passed" if self.passed else ("not reached" if self.seconds is None else "failed")
        out: dict[str, Any] = {"stage": self.name, "status": status}
        if self.seconds is not None:
            out["seconds"] = round(self.seconds, 3)
        if self.reason:
            out["reason"] = self.reason
        return out


@dataclass(frozen=True)
class ReportInput:
    """What the page shows: the run's outcome and what each stage left in ``out``.

    The records are those this run produced (None for a stage that did not finish), so a
    stale file from an earlier run in the same folder is never shown as this run's.
    """

    design: Design
    out: Path
    stages: tuple[StageOutcome, ...]
    linkage: Linkage | None = None
    synthesis: dict[str, Any] | None = None
    verification: dict[str, Any] | None = None
    fabrication: dict[str, Any] | None = None
    part_pictures: dict[str, bytes] = field(default_factory=dict)  # part file -> PNG bytes
    servo: str = "xm430-w350"
    command: str = ""  # the command line that made the run, shown in the summary

    @property
    def failed(self) -> StageOutcome | None:
        return next((s for s in self.stages if not s.passed and s.seconds is not None), None)


def build_report(run: ReportInput) -> str:
    """The HTML text of ``report.html``."""
    name = html.escape(run.design.name)
    body = [
        _summary(run),
        _sketch(run),
        _mechanism(run),
        _linkage(run),
        _synthesis(run),
        _verification(run),
        _parts(run),
        _plate(run),
        _drive(run),
    ]
    toc = " · ".join(f'<a href="#{sid}">{html.escape(title)}</a>' for sid, title in SECTIONS)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>linkwright report: {name}</title><style>{_CSS}</style></head>\n"
        f"<body><header><h1>linkwright: {name}</h1><nav>{toc}</nav></header>\n"
        + "\n".join(body)
        + f"\n<script>{_SCRIPT}</script></body></html>\n"
    )


def folder_report(folder: Path, command: str = "") -> Path:
    """Write ``folder/report.html`` from what a stage folder holds: synth's folder at least
    (design.json, linkage.json), with verify's and fabricate's records where those ran.

    Each stage's time is the one its record gives; a stage whose record is missing is "not
    reached". ``command`` is shown as the run's command; by default, the stage commands
    that reproduce the folder.
    """
    import json

    from linkwright.synthesis.fileio import write_text_atomic
    from linkwright.synthesis.stage import read_stage

    folder = Path(folder)
    design, linkage = read_stage(folder)
    records: dict[str, dict[str, Any] | None] = {}
    for key, name in (
        ("synthesis", "synthesis.json"),
        ("verification", "verify.json"),
        ("fabrication", "fabrication.json"),
    ):
        path = folder / name
        records[key] = json.loads(path.read_text()) if path.is_file() else None
    synthesis, verification, fabrication = (
        records["synthesis"], records["verification"], records["fabrication"]
    )  # fmt: skip
    stages = [StageOutcome("synth", True, _seconds(synthesis, "times_s"))]
    if verification is not None:
        failures = "; ".join(verification.get("failures", []))
        seconds = _seconds(verification, "timing_s")
        stages.append(StageOutcome("verify", bool(verification.get("passed")), seconds, failures))
    else:
        stages.append(StageOutcome("verify", False))
    if fabrication is not None:
        stages.append(StageOutcome("fabricate", True, _seconds(fabrication, "times_s")))
    else:
        stages.append(StageOutcome("fabricate", False))
    pictures = {}
    if fabrication is not None:
        pictures = part_pictures(folder, sorted({p["file"] for p in fabrication["parts"]}))
    servo = ((verification or {}).get("servo") or {}).get("name", "xm430-w350")
    page = build_report(
        ReportInput(
            design=design,
            out=folder,
            stages=tuple(stages),
            linkage=linkage,
            synthesis=synthesis,
            verification=verification,
            fabrication=fabrication,
            part_pictures=pictures,
            servo=servo,
            command=command or _stage_commands(folder, synthesis, verification, fabrication),
        )
    )
    report = folder / "report.html"
    write_text_atomic(page, report)
    return report


def _seconds(record: dict[str, Any] | None, key: str) -> float:
    """A stage record's time: its ``total``, or the sum of its parts."""
    times = (record or {}).get(key) or {}
    if "total" in times:
        return float(times["total"])
    return float(sum(v for v in times.values() if isinstance(v, (int, float))))


def _stage_commands(
    folder: Path,
    synthesis: dict[str, Any] | None,
    verification: dict[str, Any] | None,
    fabrication: dict[str, Any] | None,
) -> str:
    """The stage commands that make ``folder`` again, one line each. Without a
    ``synthesis.json`` no synth run is on record for its linkage.json (a linkage edited by
    hand in the studio, a copied example): the synth line is a comment, since running it
    would replace that linkage with a new one."""
    out = shlex.quote(str(folder))
    synth = ["linkwright", "synth", str(folder / "design.json"), "-o", str(folder)]
    if synthesis is not None:
        synth += [
            "--samples",
            str(synthesis["search"]["samples"]),
            "--seed",
            str(synthesis["seed"]),
        ]
        lines = [shlex.join(synth)]
    else:
        lines = [
            "# no synthesis.json: no synth run is on record for linkage.json (edited by hand, "
            "or copied); this would replace it with a new one:",
            f"# {shlex.join(synth)}",
        ]
    if verification is not None:
        servo = (verification.get("servo") or {}).get("name")
        lines.append(f"linkwright verify {out}" + (f" --servo {servo}" if servo else ""))
    if fabrication is not None:
        from linkwright.fabrication.cli import LENGTH_OPTIONS
        from linkwright.synthesis.fab_params import FabParams

        defaults, params = FabParams(), fabrication.get("params", {})
        words = [
            f"{option} {params[name]:g}"
            for option, (name, _) in LENGTH_OPTIONS.items()
            if name in params and params[name] != getattr(defaults, name)
        ]
        if params.get("servo_hub") is False:
            words.append("--no-servo-hub")
        lines.append(" ".join([f"linkwright fabricate {out}", *words]))
    return "\n".join(lines)


# Sections ----------------------------------------------------------------------------


def _section(sid: str, inner: str) -> str:
    title = dict(SECTIONS)[sid]
    return f'<section id="{sid}"><h2>{html.escape(title)}</h2>\n{inner}\n</section>'


def _not_reached(run: ReportInput) -> str:
    failed = run.failed
    where = f" at <code>{failed.name}</code>" if failed is not None else ""
    return f'<p class="missing">Not reached: the run stopped{where}.</p>'


def _summary(run: ReportInput) -> str:
    failed = run.failed
    ran = [s.name for s in run.stages if s.seconds is not None]
    not_run = [s.name for s in run.stages if s.seconds is None]
    if failed is None and not_run:
        banner = (
            f'<p class="verdict missing" id="verdict">Passed {", ".join(ran)}; not run yet: '
            f"{', '.join(not_run)} (<code>linkwright {not_run[0]} OUT</code>, then "
            "<code>linkwright report OUT</code>).</p>"
        )
    elif failed is None:
        banner = (
            '<p class="verdict pass" id="verdict">Passed: synthesized, verified in MuJoCo and '
            "ready to print.</p>"
        )
    else:
        banner = (
            f'<p class="verdict fail" id="verdict">FAILED at stage <code>{failed.name}</code>: '
            f"{html.escape(failed.reason)}</p>"
        )
        if failed.name == "synth" and (run.out / "linkage.json").exists():
            banner += (
                '<p class="missing">The other files in this folder are from an earlier run.</p>'
            )
    rows = []
    for s in run.stages:
        status = s.to_json()["status"]
        secs = "" if s.seconds is None else f"{s.seconds:.1f} s"
        reason = f"<td>{html.escape(s.reason)}</td>" if failed is not None else ""
        rows.append(
            f'<tr class="{status.replace(" ", "-")}"><td><code>{s.name}</code></td>'
            f"<td>{status}</td><td>{secs}</td>{reason}</tr>"
        )
    design = run.design
    k = len(design.moving_bodies)
    facts = (
        f"<p>{k} moving bod{'y' if k == 1 else 'ies'}"
        f" ({', '.join(html.escape(b.name) for b in design.moving_bodies)}), "
        f"{len(design.moving_bodies[0].poses)} key poses, mechanism "
        f"<code>{html.escape(design.mechanism)}</code>; folder <code>{html.escape(str(run.out))}"
        "</code>.</p>"
    )
    command = f"<pre>{html.escape(run.command)}</pre>" if run.command else ""
    table = (
        "<table><tr><th>stage</th><th>status</th><th>time</th>"
        + ("<th>reason</th>" if failed is not None else "")
        + "</tr>"
        + "".join(rows)
        + "</table>"
    )
    return _section("summary", banner + facts + command + table)


def _sketch(run: ReportInput) -> str:
    design = run.design
    rows = []
    for b, body in enumerate(design.moving_bodies):
        colour = _BODY_COLOURS[b % len(_BODY_COLOURS)]
        for i, pose in enumerate(body.poses):
            rows.append(
                f'<tr><td><span class="swatch" style="background:{colour}"></span>'
                f"{html.escape(body.name)}</td><td>{i + 1}</td><td>{pose.x_mm:.1f}</td>"
                f"<td>{pose.y_mm:.1f}</td><td>{np.degrees(pose.theta_rad):.1f}</td></tr>"
            )
    fixed = ", ".join(html.escape(f.name) for f in design.fixed_bodies) or "none"
    table = (
        "<table><tr><th>body</th><th>pose</th><th>x [mm]</th><th>y [mm]</th>"
        "<th>&theta; [deg]</th></tr>" + "".join(rows) + "</table>"
    )
    text = (
        "<p>What was drawn: fixed bodies in grey (" + fixed + "), each moving body at its key "
        "poses (numbered, in the order they are visited) with its linkage region shaded "
        "and outlined in its colour"
        + (", the avoid regions in red" if design.avoid_regions else "")
        + ".</p>"
    )
    figure = f'<figure class="svg">{design_sketch_svg(design)}</figure>'
    return _section("sketch", text + '<div class="row">' + figure + table + "</div>")


def _mechanism(run: ReportInput) -> str:
    animation = _read_svg(run.out / "animation.svg") if run.linkage is not None else None
    preview = _read_svg(run.out / "preview.svg") if run.linkage is not None else None
    if animation is None or preview is None:
        return _section("mechanism", _not_reached(run) if run.linkage is None else "")
    inner = (
        '<div class="row"><figure class="svg" id="animation">'
        + animation
        + "<figcaption>The synthesized linkage swept from the first to the last pose "
        "(animation.svg; plays in the browser).</figcaption></figure>"
        '<figure class="svg">'
        + preview
        + "<figcaption>The linkage at every input pose (preview.svg): input poses dashed, "
        "later poses darker.</figcaption></figure></div>"
    )
    return _section("mechanism", inner)


def _linkage(run: ReportInput) -> str:
    linkage = run.linkage
    if linkage is None:
        return _section("linkage", _not_reached(run))
    xy = {j.name: j.xy for j in linkage.joints}
    joint_rows = "".join(
        f"<tr><td><code>{html.escape(j.name)}</code></td><td>{j.xy[0]:.2f}</td>"
        f"<td>{j.xy[1]:.2f}</td><td>{'ground' if j.ground else 'moving'}</td></tr>"
        for j in linkage.joints
    )
    link_rows = []
    grounds = [j.name for j in linkage.joints if j.ground]
    links = [(lk.name, lk.joints, lk.body) for lk in linkage.links]
    if len(grounds) >= 2:
        links.insert(0, ("ground", tuple(grounds), None))
    for name, joints, body in links:
        lengths = ", ".join(
            f"{a}&ndash;{b} {float(np.hypot(*(xy[a] - xy[b]))):.2f}"
            for a, b in itertools.combinations(joints, 2)
        )
        link_rows.append(
            f"<tr><td>{html.escape(name)}</td><td>{html.escape(' '.join(joints))}</td>"
            f"<td>{lengths}</td><td>{html.escape(body or '')}</td></tr>"
        )
    crank = linkage.crank
    crank_len = float(np.hypot(*(xy[crank.tip] - xy[crank.ground])))
    angles = ", ".join(f"{a:.1f}" for a in linkage.pose_angles_deg)
    slider = ""
    if linkage.slider is not None:
        s = linkage.slider
        slider = (
            f"<p>Slider: joint <code>{html.escape(s.joint)}</code> on the line through "
            f"({s.origin[0]:.2f}, {s.origin[1]:.2f}) along ({s.direction[0]:.3f}, "
            f"{s.direction[1]:.3f}), stroke {s.stroke_mm[0]:.2f} to {s.stroke_mm[1]:.2f} mm.</p>"
        )
    inner = (
        f"<p><code>{html.escape(linkage.mechanism)}</code>, {len(linkage.joints)} joints, "
        f"{len(linkage.links)} links. Crank <code>{crank.ground}</code>&rarr;"
        f"<code>{crank.tip}</code>, {crank_len:.2f} mm; the poses are reached at crank "
        f"angles {angles} deg. Coordinates at the first pose, in mm.</p>"
        + slider
        + '<div class="row"><table><tr><th>joint</th><th>x</th><th>y</th><th></th></tr>'
        + joint_rows
        + "</table><table><tr><th>link</th><th>joints</th><th>lengths [mm]</th>"
        "<th>carries</th></tr>" + "".join(link_rows) + "</table></div>"
    )
    return _section("linkage", inner)


def _synthesis(run: ReportInput) -> str:
    record = run.synthesis
    if record is None:
        failed = run.failed
        if failed is None or failed.name != "synth":
            return _section("synthesis", _not_reached(run))
        inner = f'<p class="verdict fail">{html.escape(failed.reason)}</p>' + _plain_counts(
            failed.reason
        )
        return _section("synthesis", inner)
    cost = record["cost"]
    cost_rows = "".join(
        f"<tr><td>{k}</td><td>{float(v):.4g}</td></tr>" for k, v in cost.items() if k != "total"
    )
    cost_rows += f'<tr class="total"><td>total</td><td>{float(cost["total"]):.4g}</td></tr>'
    counts = record["counts"]
    # Families the pivot locks ruled out ran no search: no counts of theirs.
    families = [f for f in record.get("families", []) if "skipped" not in f]
    split = families if len(families) > 1 else []  # one family: its column is "samples"
    headers = "".join(f"<th>of which {html.escape(f['mechanism'])}</th>" for f in split)
    headers += "<th>in refinement</th>"
    reject_rows = "".join(
        f"<tr><td>{html.escape(name)}</td><td>{n}</td>"
        + "".join(f"<td>{f['rejected'].get(name, 0)}</td>" for f in split)
        + f"<td>{sum(f.get('pfo_rejected', {}).get(name, 0) for f in families)}</td></tr>"
        for name, n in record["rejected"].items()
    )
    times = ", ".join(f"{k} {v:.2f} s" for k, v in record["times_s"].items())
    inner = (
        f"<p>Chose a <code>{html.escape(record['mechanism'])}</code>: {counts['valid']} of "
        f"{counts['samples']} samples valid ({counts['valid_before_collision']} before the "
        f"collision check); worst transmission angle "
        f"{record['min_transmission_deg']:.1f} deg (at least "
        f"{record['min_transmission_bound_deg']:g} required). Seed {record['seed']}, "
        f"{record['jobs']} thread(s); {times}.</p>"
        '<div class="row"><table><tr><th>cost term</th><th>value</th></tr>'
        + cost_rows
        + f"</table><table><tr><th>rejected by</th><th>samples</th>{headers}</tr>"
        + reject_rows
        + "</table></div>"
        + '<p class="note">Samples rejected by each hard constraint, in the order they are '
        "checked (a sample counts once, at the first it fails); <em>in refinement</em>: "
        "particle-filter perturbations rejected. Costs: "
        + html.escape(record.get("cost_units", ""))
        + ".</p>"
    )
    return _section("synthesis", inner)


def _plain_counts(reason: str) -> str:
    """The per-constraint counts of a no-solution message, as a table."""
    rows = "".join(
        f"<tr><td>{html.escape(name)}</td><td>{n}</td></tr>"
        for name, n in re.findall(r"\b([a-z_]+) (\d+)\b", reason.split("removed by", 1)[-1])
    )
    if not rows:
        return ""
    return f"<table><tr><th>rejected by</th><th>samples</th></tr>{rows}</table>"


def _verification(run: ReportInput) -> str:
    record = run.verification
    if record is None:
        return _section("verification", _not_reached(run))
    passed = bool(record["passed"])
    verdict = (
        '<p class="verdict pass">MuJoCo: passed.</p>'
        if passed
        else '<p class="verdict fail">MuJoCo: FAILED.</p><ul>'
        + "".join(f"<li>{html.escape(f)}</li>" for f in record["failures"])
        + "</ul>"
    )
    torque, clearance = record["torque"], record["clearance"]
    clear = "n/a" if clearance["min_mm"] is None else f"{clearance['min_mm']:.2f} mm"
    if clearance.get("pair"):
        clear += f" ({html.escape(' / '.join(clearance['pair']))})"
    if clearance.get("gap_mm") is not None:
        clear += f"; printing gap {clearance['gap_mm']:g} mm"
    servo = record["servo"]
    facts = [
        ("servo", f"{servo['name']} at {record['speed_rpm']:g} rpm, gravity {record['gravity']}"),
        ("loop closure", f"{record['loop_closure']['max_mm']:.2g} mm"),
        (
            "pose error",
            f"{record['pose_error']['max_mm']:.2g} mm at the pins / "
            f"{record['pose_error']['max_deg']:.2g} deg",
        ),
        (
            "peak crank torque",
            f"{torque['peak_Nm']:.3f} N m (allowed {torque['allowed_Nm']:.2f} N m)",
        ),
        ("least clearance", clear),
        ("transmission", f"&ge; {record['transmission']['min_deg']:.1f} deg"),
        ("forbidden contacts", str(len(record["contacts"]))),
    ]
    table = "<table>" + "".join(f"<tr><td>{k}</td><td>{v}</td></tr>" for k, v in facts) + "</table>"
    files = record.get("files", {})
    pictures = []
    for key, caption in (
        ("torque_plot", "Crank torque, forward simulation and inverse dynamics"),
        ("clearance_plot", "Least clearance between parts that must not touch"),
        ("animation", "MuJoCo's render of the simulated motion"),
    ):
        img = _img(run.out / files[key], caption) if files.get(key) else None
        pictures.append(
            img or f'<p class="missing">{caption}: not rendered (--no-render or no OpenGL).</p>'
        )
    inner = verdict + '<div class="row">' + table + "</div>" + '<div class="row">'
    inner += "".join(pictures) + "</div>"
    return _section("verification", inner)


def _parts(run: ReportInput) -> str:
    record = run.fabrication
    if record is None:
        return _section("parts", _not_reached(run))
    rows = []
    for p in record["parts"]:
        png = run.part_pictures.get(p["file"])
        picture = (
            f'<img class="part" alt="{html.escape(p["name"])}" src="{_data_uri(png, "png")}">'
            if png
            else ""
        )
        size = " &times; ".join(f"{v:.1f}" for v in p["print_size_mm"])
        rows.append(
            f"<tr><td>{picture}</td><td><code>{html.escape(p['file'])}</code></td>"
            f"<td>{html.escape(p['kind'])}</td><td>{p['count']}</td><td>{p['layer']}</td>"
            f"<td>{size}</td><td>{p['volume_mm3'] / 1000:.1f}</td>"
            f"<td>{'yes' if p['supports'] else 'no'}</td>"
            f"<td>{html.escape(p.get('note', ''))}</td></tr>"
        )
    count = sum(p["count"] for p in record["parts"])
    warnings = "".join(f"<li>{html.escape(w)}</li>" for w in record.get("warnings", []))
    sheet = _read_svg(run.out / "assembly.svg")
    inner = (
        f"<p>{count} parts ({len(record['parts'])} distinct) on {record['layers']} layers; "
        "every part is a closed volume and none intersects another over the motion. Files: "
        "<code>parts/*.stl</code>, <code>assembly.3mf</code> (as assembled), "
        "<code>plates/plate-N.3mf</code> (laid out to print, one file per plate).</p>"
        + (f'<ul class="warn">{warnings}</ul>' if warnings else "")
        + "<table><tr><th>(each to its own scale)</th><th>file</th><th>kind</th>"
        "<th>count</th><th>layer</th>"
        "<th>print size [mm]</th><th>volume [cm&sup3;]</th><th>supports</th><th></th></tr>"
        + "".join(rows)
        + "</table>"
        + '<div class="row">'
        + (
            f'<figure class="svg sheet">{sheet}<figcaption>Assembly sheet: what goes where, '
            "in which order (assembly.svg).</figcaption></figure>"
            if sheet
            else ""
        )
        + (_img(run.out / "assembly.png", "The assembly, top and side views") or "")
        + "</div>"
    )
    return _section("parts", inner)


def _plate(run: ReportInput) -> str:
    record = run.fabrication
    if record is None:
        return _section("plate", _not_reached(run))
    bed = record["params"].get("bed_size_mm")
    picture = _img(run.out / "plate.png", "The print plates, seen from above") or (
        '<p class="missing">Not rendered (--no-render).</p>'
    )
    text = f"<p>{record['plates']} plate(s)"
    text += f" of {bed:g} &times; {bed:g} mm" if isinstance(bed, int | float) else ""
    files = record.get("plate_files") or ["plate.3mf"]
    text += "; print " + ", ".join(f"<code>{html.escape(f)}</code>" for f in files) + "."
    split = record.get("split") or []
    if split:
        text += " Larger than the bed, and printed in pieces to glue edge to edge: " + ", ".join(
            f"{html.escape(s['part'])} ({len(s['pieces'])} pieces)" for s in split
        )
        text += "."
    text += "</p>"
    return _section("plate", text + picture)


def _drive(run: ReportInput) -> str:
    out = shlex.quote(str(run.out))
    model = shlex.quote(run.servo)
    first = f"{run.linkage.pose_angles_deg[0]:.1f}" if run.linkage is not None else "?"
    if run.failed is not None:
        return _section(
            "drive",
            f'<p class="missing">Nothing to drive: the run stopped at <code>{run.failed.name}'
            "</code>. Once <code>linkwright design</code> passes, this section lists the "
            "commands.</p>",
        )
    hub = run.fabrication is None or run.fabrication.get("servo_hub", True)
    warning = (
        ""
        if hub
        else '<p class="missing">The crank was built without the servo-horn hub (see '
        '<a href="#parts">Parts</a>): couple the servo to the crank\'s ground pin yourself.</p>'
    )
    steps = [
        (
            "Try the motion without hardware (writes the planned trajectory's log into "
            f"<code>{html.escape(out)}/rig/</code>):",
            f"linkwright drive {out} --dry-run",
        ),
        (
            "On a simulated servo: start it in one terminal (it prints its port, e.g. "
            "<code>/dev/pts/3</code>), then drive it from another:",
            f"linkwright virtual-servo --servo {model}\n"
            f"linkwright drive {out} --port /dev/pts/3 --servo {model} --assume-calibrated",
        ),
        (
            f"On the rig, the {html.escape(run.servo)} on the crank hub, powered, on USB: "
            "calibrate and drive. With the torque off it asks you to turn the crank by hand "
            f"to the first pose (crank angle {first} deg) and press Enter; that position "
            "becomes the servo's home:",
            f"linkwright drive {out} --port auto --servo {model}",
        ),
        (
            "Later runs keep that calibration:",
            f"linkwright drive {out} --port auto --servo {model} --keep-homing --cycles 3",
        ),
        (
            "Unsure of the printer's fit? Print the clearance coupon first and pass the "
            "clearance that snaps well to <code>linkwright fabricate --clearance</code>:",
            "linkwright fabricate --coupon -o coupon",
        ),
    ]
    items = "".join(f"<li>{text}<pre>{html.escape(cmd)}</pre></li>" for text, cmd in steps)
    inner = (
        warning + f"<ol>{items}</ol>"
        '<p class="note">Every run logs each control cycle to '
        f"<code>{html.escape(out)}/rig/&lt;time&gt;.csv</code> and compares the measured "
        "torque with MuJoCo's prediction (verify.json). It stops with the torque off on a "
        "jam, a following error, low voltage, lost communication or Ctrl-C. "
        "From a checkout, <code>linkwright</code> is <code>.venv/bin/linkwright</code>.</p>"
    )
    return _section("drive", inner)


# The input sketch ----------------------------------------------------------------------


def design_sketch_svg(design: Design, width_px: int = 560) -> str:
    """The design as drawn: fixed bodies, linkage regions, avoid regions, every key pose."""
    shapes: list[tuple[np.ndarray, str]] = []
    labels: list[tuple[np.ndarray, str, str]] = []
    for b, body in enumerate(design.moving_bodies):
        colour = _BODY_COLOURS[b % len(_BODY_COLOURS)]
        shapes.append(
            (
                body.linkage_region,
                f'fill="{colour}" fill-opacity="0.07" stroke="{colour}" '
                'stroke-dasharray="3 3" stroke-width="0.6"',
            )
        )
    for region in design.avoid_regions:
        shapes.append((region, 'fill="#d62728" fill-opacity="0.15" stroke="#d62728"'))
    for fixed in design.fixed_bodies:
        shapes.append((fixed.polygon, 'fill="#bbbbbb" stroke="#555555"'))
    for b, body in enumerate(design.moving_bodies):
        colour = _BODY_COLOURS[b % len(_BODY_COLOURS)]
        n = len(body.poses)
        for i, pose in enumerate(body.poses):
            poly = pose.apply(body.polygon)
            opacity = 0.15 + 0.5 * i / max(1, n - 1)
            shapes.append((poly, f'fill="{colour}" fill-opacity="{opacity:.2f}" stroke="{colour}"'))
            labels.append((poly.mean(axis=0), str(i + 1), colour))
    points = np.concatenate([p for p, _ in shapes])
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.04 * float(max(hi - lo)) + 1.0
    lo, hi = lo - pad, hi + pad
    span = hi - lo
    font = 0.035 * float(max(span))
    height_px = int(width_px * span[1] / span[0])

    def pts(poly: np.ndarray) -> str:
        # y up in the design, down in SVG
        return " ".join(f"{x:.2f},{hi[1] + lo[1] - y:.2f}" for x, y in poly)

    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="{lo[0]:.2f} {lo[1]:.2f} '
        f'{span[0]:.2f} {span[1]:.2f}" width="{width_px}" height="{height_px}" '
        'class="sketch">',
        f'<rect x="{lo[0]:.2f}" y="{lo[1]:.2f}" width="{span[0]:.2f}" height="{span[1]:.2f}" '
        'fill="white"/>',
    ]
    stroke = 0.004 * float(max(span))
    for poly, attrs in shapes:
        out.append(f'<polygon points="{pts(poly)}" {attrs} stroke-width="{stroke:.2f}"/>')
    for (x, y), text, colour in labels:
        out.append(
            f'<text x="{x:.2f}" y="{hi[1] + lo[1] - y:.2f}" font-size="{font:.2f}" '
            f'fill="{colour}" text-anchor="middle" dominant-baseline="middle" '
            f'font-family="sans-serif" font-weight="bold">{text}</text>'
        )
    out.append("</svg>")
    return "".join(out)


# Embedding -----------------------------------------------------------------------------


def _data_uri(data: bytes, kind: str) -> str:
    return f"data:image/{kind};base64,{base64.b64encode(data).decode('ascii')}"


def _img(path: Path, caption: str) -> str | None:
    if not path.is_file():
        return None
    kind = {".png": "png", ".gif": "gif", ".jpg": "jpeg"}[path.suffix.lower()]
    return (
        f'<figure><img alt="{html.escape(caption)}" src="{_data_uri(path.read_bytes(), kind)}">'
        f"<figcaption>{html.escape(caption)} ({html.escape(path.name)}).</figcaption></figure>"
    )


def _read_svg(path: Path) -> str | None:
    """An SVG file's root element, ready to inline: no XML prolog, and a viewBox so that
    CSS can scale it."""
    if not path.is_file():
        return None
    text = re.sub(r"^\s*<\?xml[^>]*\?>\s*", "", path.read_text())
    text = re.sub(r"^\s*<!DOCTYPE[^>]*>\s*", "", text)
    root = re.match(r"<svg\b[^>]*>", text)
    if root is not None and "viewBox" not in root.group(0):
        w = re.search(r'\bwidth="([\d.]+)"', root.group(0))
        h = re.search(r'\bheight="([\d.]+)"', root.group(0))
        if w and h:
            text = text.replace("<svg", f'<svg viewBox="0 0 {w.group(1)} {h.group(1)}"', 1)
    return text


def part_pictures(out: Path, files: Sequence[str], size_px: int = 160) -> dict[str, bytes]:
    """A small shaded 3D view of each STL in ``files`` (paths relative to ``out``) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import trimesh
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # type: ignore[import-untyped]

    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    pictures: dict[str, bytes] = {}
    for name in files:
        mesh = trimesh.load_mesh(out / name)
        triangles = mesh.vertices[mesh.faces]  # (F, 3, 3) mm
        shade = 0.35 + 0.65 * np.clip(mesh.face_normals @ light, 0.0, 1.0)
        colours = np.column_stack([0.12 + 0.5 * shade, 0.35 + 0.5 * shade, 0.55 + 0.45 * shade])
        fig = plt.figure(figsize=(size_px / 80, size_px / 80), dpi=80)
        ax = fig.add_subplot(projection="3d")
        ax.add_collection3d(Poly3DCollection(triangles, facecolors=np.clip(colours, 0, 1)))
        lo, hi = mesh.bounds
        centre, half = 0.5 * (lo + hi), 0.5 * float(max(hi - lo))
        for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setter(c - half, c + half)
        ax.set_box_aspect((1, 1, 1), zoom=1.7)
        ax.view_init(elev=35, azim=-60)
        ax.set_axis_off()
        fig.subplots_adjust(0, 0, 1, 1)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")
        plt.close(fig)
        pictures[name] = buffer.getvalue()
    return pictures


_CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:0 auto;max-width:1200px;
padding:0 24px 48px;color:#222;background:#fafafa}
header{border-bottom:1px solid #ccc;margin-bottom:8px}h1{margin:18px 0 4px}
nav{font-size:13px;padding-bottom:10px}nav a{color:#0b5cad;text-decoration:none}
section{background:white;border:1px solid #ddd;border-radius:6px;padding:4px 18px 14px;
margin:16px 0}
h2{font-size:19px;border-bottom:1px solid #eee;padding-bottom:4px}
table{border-collapse:collapse;margin:6px 18px 10px 0;font-size:13px;vertical-align:top}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left}th{background:#f2f2f2}
tr.total td{font-weight:bold}tr.failed td{background:#fde8e8}tr.passed td{background:#eaf7ea}
tr.not-reached td{color:#888}
.row{display:flex;flex-wrap:wrap;align-items:flex-start;gap:12px}
figure{margin:6px 0;max-width:100%}figure img{max-width:100%;border:1px solid #eee}
figure.svg svg{max-width:100%;height:auto;border:1px solid #eee;display:block}
figure.svg{flex:1 1 420px;max-width:560px}

figcaption{font-size:12px;color:#555}
img.part{width:110px;height:110px;display:block}
.row>figure{flex:1 1 46%}.row>figure img{display:block}
figure.svg.sheet{flex:3 1 600px;max-width:none}
.verdict{font-size:17px;padding:8px 12px;border-radius:4px}
.pass{background:#e3f4e3;color:#17611a}.fail{background:#fbe3e3;color:#9a1c1c}
.missing{color:#8a6d00;background:#fff8e0;padding:4px 8px}
.warn li{color:#8a6d00}.note{font-size:13px;color:#555}
.swatch{display:inline-block;width:10px;height:10px;margin-right:6px;border-radius:2px}
pre{background:#f4f4f4;padding:8px 10px;border-radius:4px;overflow-x:auto}
"""

# Sets the marker at the load event if every picture decoded; a broken one (or any error)
# keeps it out.
# It carries the animation's box on the page (x, y, width, height in CSS px) for screenshots.
_SCRIPT = f"""
window.addEventListener('load', function(){{
  var imgs=Array.prototype.slice.call(document.images);
  if(imgs.some(function(i){{return !(i.complete && i.naturalWidth);}}))return;
  var p=document.createElement('p');p.id='{LOADED_MARKER}';p.hidden=true;
  p.textContent=imgs.length+' images, '+document.querySelectorAll('section svg').length+' drawings';
  var a=document.querySelector('#animation svg');
  if(a){{var r=a.getBoundingClientRect();
    p.dataset.animationBox=[r.left+scrollX,r.top+scrollY,r.width,r.height].map(Math.round).join(',');}}
  document.body.appendChild(p);
}});
"""
