"""linkwright against the multi-pose paper's own tool on that tool's design files (issue 11).

Synthesizes each of the nine designs of ``../shared/original-designs/`` (read directly from
their XML, 1 unit = 10 mm) at the issue's two settings, 10,000 samples with 10 PFO
iterations and 100,000 with 20, both with 100 particles and every mechanism type tried,
on ``--jobs 1`` and ``--jobs 2``, and prints a markdown table beside the C++ tool's
figures (constants below, as measured in issue 11 on this machine kind, one core) and the
paper's Table 1 (8 threads on its machine).

The pose error of a winner is its worst over the bodies and key poses, of the body's frame
origin [mm] and its angle [deg], as the C++ figures measure it; it is re-measured here with
`synthesis.kinematics` (the reference solver, not the synthesis kernels) and checked
against what synthesis.json reports.

Times are of `synthesize` alone, in one process, after a warm-up run that loads the
compiled kernels (numba's cache: ~1 s when cached, ~45 s to compile on a fresh machine),
the best of ``--repeat`` runs (the same seed: the same linkage each time): on this virtual
machine one run of the same work can take up to 1.5 times another.

    .venv/bin/python benchmarks/original_designs.py [--settings 10k 100k] [--jobs 1 2]
        [--repeat 3] [--designs NAME ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.design_xml import load_xml_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.synth.run import synthesize

DESIGNS = Path(__file__).resolve().parents[2] / "shared" / "original-designs"
ORDER = (
    "garbage_truck",
    "table",
    "sofa-bed",
    "bulldozer",
    "bed",
    "chair",
    "excavator",
    "dump_truck",
    "bed2",
)
SETTINGS = {"10k": (10_000, 10), "100k": (100_000, 20)}
# Issue 11's table: the C++ tool (gnishida/KinematicDesign at 200e69d, one core) on this
# machine kind. Seconds at 10k samples / 10 iterations and 100k / 20 (None: not measured),
# and its winner's worst pose error (mm, deg). bed2: the C++ gives each body its own
# four-bar; linkwright synthesizes one Watt-I chain.
CPP = {
    "garbage_truck": (4.1, 10.9, 2.4, 0.6),
    "table": (0.98, 7.1, 6.8, 0.4),
    "sofa-bed": (2.4, 18.5, 0.8, 0.07),
    "bulldozer": (4.4, None, 7.1, 0.8),
    "bed": (2.5, None, 1.2, 0.03),
    "chair": (0.95, None, 6.1, 2.1),
    "excavator": (2.9, None, 3.6, 0.7),
    "dump_truck": (3.5, None, 7.1, 3.5),
    "bed2": (4.1, None, 4.1, 0.7),
}
# The paper's Table 1 totals (8 threads, its machine, 100k samples / 20 iterations) for the
# objects these designs are.
PAPER_TOTAL_S = {"garbage_truck": 1.47, "table": 0.46, "sofa-bed": 0.54, "bulldozer": 0.75}
# The goal: --jobs 1 within the C++ time, --jobs 2 within this fraction of it.
TWO_JOB_TARGET = 0.55


def independent_pose_errors(design: Design, linkage: Linkage) -> tuple[float, float]:
    """The winner's worst frame-origin error [mm] and angle error [deg] over the bodies and
    key poses, from `synthesis.kinematics` at the linkage's own pose angles."""
    plan = compile_plan(linkage)
    angles = np.radians(linkage.pose_angles_deg)
    conf = solve(plan, linkage.xy, angles, slider_direction(linkage))
    if not conf.valid.all():
        return float("inf"), float("inf")
    first = np.array([design.moving_body(b).poses[0].as_array() for b in plan.bodies])
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0]  # (N, K, 3)
    worst_mm = worst_deg = 0.0
    for k, name in enumerate(plan.bodies):
        wanted = design.moving_body(name).pose_array()
        worst_mm = max(worst_mm, float(np.hypot(*(poses[:, k, :2] - wanted[:, :2]).T).max()))
        turn = (poses[:, k, 2] - wanted[:, 2] + np.pi) % (2 * np.pi) - np.pi
        worst_deg = max(worst_deg, float(np.degrees(np.abs(turn)).max()))
    return worst_mm, worst_deg


def run(name: str, samples: int, iterations: int, jobs: int) -> dict[str, object]:
    design = load_xml_design(DESIGNS / f"{name}.xml")
    search = replace(design.search, samples=samples, iterations=iterations, particles=100)
    design = replace(design, mechanism="auto", search=search)
    start = time.perf_counter()
    try:
        result = synthesize(design, jobs=jobs)
    except NoSolutionError as exc:
        return {"seconds": time.perf_counter() - start, "error": str(exc)}
    seconds = time.perf_counter() - start
    record = result.record
    reported = record["pose_errors"]
    reported_mm = max(e["position_mm"] for body in reported.values() for e in body)
    reported_deg = max(e["angle_deg"] for body in reported.values() for e in body)
    mm, deg = independent_pose_errors(design, result.linkage)
    if abs(mm - reported_mm) > 0.05 or abs(deg - reported_deg) > 0.05:
        print(
            f"{name}: synthesis.json reports {reported_mm:.3f} mm / {reported_deg:.3f} deg, "
            f"the reference solver {mm:.3f} mm / {deg:.3f} deg",
            file=sys.stderr,
        )
    return {
        "seconds": seconds,
        "mechanism": record["mechanism"],
        "valid": record["counts"]["valid"],
        "mm": mm,
        "deg": deg,
        "link_mm": record["mean_link_mm"],
        "layerable": record["layerable"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--jobs", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--designs", nargs="+", choices=ORDER, default=list(ORDER))
    parser.add_argument("--repeat", type=int, default=3, help="runs per cell; the best counts")
    args = parser.parse_args()

    run("chair", 200, 1, 1)  # loads (or compiles) the kernels
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"Python {platform.python_version()}. C++: issue 11, one core.\n"
    )
    for setting in args.settings:
        samples, iterations = SETTINGS[setting]
        column = 0 if setting == "10k" else 1
        print(f"### {samples:,} samples, {iterations} iterations, 100 particles\n")
        print(
            "| design | C++ s | "
            + " | ".join(f"jobs {j} s (x C++)" for j in args.jobs)
            + " | mechanism | valid | pose error mm / deg | C++ mm / deg | mean link mm |"
            + (" paper 8 thr. s |" if setting == "100k" else "")
        )
        print("|" + "---|" * (7 + len(args.jobs) + (1 if setting == "100k" else 0)))
        for name in args.designs:
            cpp = CPP[name]
            cpp_s = cpp[column]
            results = {}
            for j in args.jobs:
                runs = [run(name, samples, iterations, j) for _ in range(args.repeat)]
                best = min(float(r["seconds"]) for r in runs)  # type: ignore[arg-type]
                results[j] = {**runs[-1], "seconds": best}
            cells = []
            for res in results.values():
                s = float(res["seconds"])  # type: ignore[arg-type]
                ratio = f" ({s / cpp_s:.2f})" if cpp_s else ""
                cells.append(f"{s:.2f}{ratio}")
            last = results[args.jobs[-1]]
            if "error" in last:
                detail = f"none | 0 | - | {cpp[2]} / {cpp[3]} | - |"
            else:
                detail = (
                    f"{last['mechanism']} | {last['valid']} | {last['mm']:.2f} / "
                    f"{last['deg']:.2f} | {cpp[2]} / {cpp[3]} | {last['link_mm']:.0f} |"
                )
            paper = f" {PAPER_TOTAL_S.get(name, '')} |" if setting == "100k" else ""
            cpp_cell = f"{cpp_s}" if cpp_s else "-"
            print(f"| {name} | {cpp_cell} | " + " | ".join(cells) + f" | {detail}{paper}")
            sys.stdout.flush()
        print()
    print(
        f"Goal: jobs 1 <= the C++ time, jobs 2 <= {TWO_JOB_TARGET} of it; pose errors <= the C++'s."
    )


if __name__ == "__main__":
    main()
