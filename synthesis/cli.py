"""``linkwright synth`` and ``linkwright import``: argument parsing and printing over
`synthesis.synth.run` and `synthesis.design_xml`."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from linkwright.synthesis.errors import MAX_JOBS, InputError, check_option
from linkwright.synthesis.fileio import check_output_folder, folder_lock, wrote_line
from linkwright.synthesis.limits import (
    DEFAULT_MM_PER_UNIT,
    MAX_SAMPLES,
    MAX_SEED,
    MAX_STEP_DEG,
    MIN_STEP_DEG,
)

if TYPE_CHECKING:
    from linkwright.synthesis.linkage import Linkage

# The handlers import the library (numpy, shapely, numba) when they run: building the
# parser, and ``--help``, stays light.


def register(subparsers: Any) -> None:
    """Add ``simulate``, ``synth`` and ``import`` to the ``linkwright`` command line."""
    sim = subparsers.add_parser(
        "simulate",
        help="sweep a linkage's crank and write motion.json and an animation",
        description="Sweep the crank from the first to the last pose angle; write "
        "OUT/motion.json and OUT/animation.svg (open it in a browser).",
    )
    sim.add_argument("design", type=Path, help="design.json, or the original tool's .xml")
    sim.add_argument("linkage", type=Path, help="linkage.json")
    sim.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    sim.add_argument("--step-deg", type=float, default=1.0, help="crank step [deg] (default 1)")
    sim.add_argument("--json", action="store_true", help="print the result record on stdout")
    sim.set_defaults(handler=_simulate)

    p = subparsers.add_parser(
        "synth",
        help="synthesize a linkage for DESIGN.json (or the original tool's .xml) into OUT",
        description="Sample candidate linkages, reject defects and collisions, refine with a "
        "particle filter; write OUT/design.json, linkage.json, stack.json (the depth stack "
        "that verify simulates and fabricate prints), synthesis.json, preview.svg, "
        "motion.json and animation.svg. Exit 1 when no candidate survives.",
    )
    p.add_argument("design", type=Path, help="design.json, or the original tool's .xml")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--samples", type=int, help="initial samples (default: the design's search)")
    p.add_argument("--seed", type=int, help="random seed (default: the design's search.seed)")
    p.add_argument(
        "--jobs", type=int, help="threads (default: all cores; the result does not depend on it)"
    )
    p.add_argument("--json", action="store_true", help="print the synthesis record on stdout")
    p.set_defaults(handler=_synth)

    i = subparsers.add_parser(
        "import",
        help="convert the original tool's DESIGN.xml (KinematicDesign) into a design.json",
        description="Read a design file of the multi-pose paper's own tool (gnishida/"
        "KinematicDesign) and write it as a design.json, whole or not at all: fixed bodies "
        "fixed1, fixed2, ..., moving bodies body1, body2, ..., each body's linkage_avoidance "
        "polygons in its own avoid_regions. Exit 2 when the file is not such a design.",
    )
    i.add_argument(
        "design", type=Path, metavar="DESIGN.xml", help="the original tool's design file"
    )
    i.add_argument("-o", "--out", required=True, metavar="DESIGN.json", help="the file to write")
    i.add_argument(
        "--mm-per-unit",
        type=float,
        metavar="MM",
        default=DEFAULT_MM_PER_UNIT,
        help=f"millimetres per scene unit (default {DEFAULT_MM_PER_UNIT:g}: desk-prototype size)",
    )
    i.set_defaults(handler=_import)


def check_synth_options(samples: int | None, seed: int | None, jobs: int | None) -> None:
    """``--samples``, ``--seed`` and ``--jobs`` (None: not given) within their limits."""
    check_option("--samples", samples, 1, MAX_SAMPLES)
    check_option("--seed", seed, 0, MAX_SEED)
    check_option("--jobs", jobs, 1, MAX_JOBS)


def _simulate(args: argparse.Namespace) -> int:
    from linkwright.synthesis.design import read_design
    from linkwright.synthesis.linkage import load_linkage
    from linkwright.synthesis.motion import simulate_motion
    from linkwright.synthesis.stage import write_motion

    check_option("--step-deg", args.step_deg, MIN_STEP_DEG, MAX_STEP_DEG)
    check_output_folder(args.out)
    design = read_design(args.design)
    linkage = load_linkage(args.linkage)
    motion = simulate_motion(design, linkage, args.step_deg)
    out: Path = args.out
    written = write_motion(design, linkage, motion, out)
    first, last = float(motion.crank_deg[0]), float(motion.crank_deg[-1])
    worst = float(motion.transmission_deg.min())
    summary = {
        "motion": str(out / "motion.json"),
        "animation": str(out / "animation.svg"),
        "files": written,
        "steps": int(motion.crank_deg.size),
        "crank_deg": [first, last],
        "min_transmission_deg": worst,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{design.name}: {motion.crank_deg.size} steps from {first:.1f} to {last:.1f} deg, "
            f"worst transmission angle {worst:.1f} deg\n" + wrote_line(out, written)
        )
    return 0


# A crank that turns less than this from the first pose to the last carries the bodies
# with little leverage, and a servo plays it in few steps.
SHORT_CRANK_DEG = 10.0
# An X-series Dynamixel's position step: 4096 a turn (`rig.control_table.PULSES_PER_REV`,
# which synthesis, below the rig, does not import).
_SERVO_STEP_DEG = 360.0 / 4096


def describe_short_crank(linkage: Linkage) -> str | None:
    """A note when the winner's crank turns less than `SHORT_CRANK_DEG` between the first
    and the last pose (what it costs on the bench), else None."""
    angles = linkage.pose_angles_deg
    if angles.size < 2:
        return None
    travel = abs(float(angles[-1] - angles[0]))
    if travel >= SHORT_CRANK_DEG:
        return None
    return (
        f"the crank turns only {travel:.1f} deg from the first pose to the last "
        f"({travel / _SERVO_STEP_DEG:.0f} of a Dynamixel's {_SERVO_STEP_DEG:.3f} deg steps): "
        "it carries the bodies with little leverage (verify says whether the servo holds them)"
    )


def _synth(args: argparse.Namespace) -> int:
    from linkwright.progress import Progress
    from linkwright.synthesis.design import read_design
    from linkwright.synthesis.stage import write_synth
    from linkwright.synthesis.synth.holding import describe_hold
    from linkwright.synthesis.synth.regions import describe_enlargement, describe_outside
    from linkwright.synthesis.synth.run import synthesize

    check_synth_options(args.samples, args.seed, args.jobs)
    check_output_folder(args.out)
    design = read_design(args.design)
    with folder_lock(args.out):  # an existing folder: nothing else writes it meanwhile
        with Progress() as bar:
            result = synthesize(design, args.samples, args.seed, args.jobs, bar.synth)
        written = write_synth(design, result, args.out, design.search.step_deg)
    record = result.record
    if args.json:
        print(json.dumps(record))
    else:
        cost, counts, times = record["cost"], record["counts"], record["times_s"]
        print(
            f"{design.name}: {record['mechanism']}, cost {cost['total']:.4f} "
            f"(accuracy {cost['accuracy']:.2e}, smoothness {cost['smoothness']:.3f}, "
            f"location {cost['location']:.3f}, size {cost['size']:.3f}); "
            f"{counts['valid']} of {counts['samples']} samples valid; {times['total']:.1f} s"
        )
        notes = [
            *describe_enlargement(record),
            describe_outside(record),
            describe_hold(record),
            describe_short_crank(result.linkage),
        ]
        for line in filter(None, notes):
            print(f"{design.name}: {line}")
        print(wrote_line(args.out, written))
    return 0


def _import(args: argparse.Namespace) -> int:
    from linkwright.synthesis.design import save_design
    from linkwright.synthesis.design_xml import load_xml_design

    scale: float = args.mm_per_unit
    if not (math.isfinite(scale) and scale > 0.0):
        raise InputError("--mm-per-unit", None, f"must be a finite number > 0, got {scale:g}")
    out = Path(args.out)  # read as text: Path drops the trailing "/" that names a folder
    if out.is_dir() or args.out.endswith(("/", os.sep)):
        raise InputError("-o", None, f"{args.out} is a folder; give the design.json file to write")
    if out.exists() and args.design.exists() and out.samefile(args.design):
        raise InputError("-o", None, f"{out} is the input file; give another file to write")
    above = next((p for p in out.absolute().parents if p.exists()), None)
    if above is not None and not above.is_dir():
        raise InputError("-o", None, f"{str(above)!r} is a file, not a folder")
    design = load_xml_design(args.design, scale)
    try:
        save_design(design, out)
    except OSError as exc:  # a folder that cannot be written, a parent that is a file
        raise InputError(str(out), None, f"cannot write it ({exc.strerror or exc})") from exc
    print(f"wrote {out}: {design.summary()} (1 unit = {scale:g} mm)")
    return 0
