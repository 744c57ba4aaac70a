"""linkwright against the authors' multi-body tools on those tools' own design files.

Synthesizes each file of ``../shared/original-designs/multi-body/`` (read from its XML as
``linkwright import`` reads it: a body without ``<linkage_region>`` gets the tools' default)
at the tools' defaults, 10,000 samples, 20 iterations and 100 particles, on ``--jobs 2``,
for each of ``--seeds``, two ways: `synthesize` in this process (after a warm-up that
loads the compiled kernels), and ``linkwright synth FILE -o DIR --jobs 2`` as a user runs
it, the whole process timed. It prints a markdown table beside the figures of the
two-body tool (gnishida/KinematicDesign2D_TwoBodies_MultiThread, 8 work chunks on 2
threads, built headless on this machine kind), cited from the issue on the paper's own
multi-body designs; ratios are linkwright's median over the C++ time.

    .venv/bin/python benchmarks/multibody_designs.py [--seeds 0 1 2] [--designs NAME ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.original_designs import independent_pose_errors
from linkwright.synthesis.design_xml import load_xml_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.synth.run import synthesize

DESIGNS = Path(__file__).resolve().parents[2] / "shared" / "original-designs" / "multi-body"
SAMPLES, ITERATIONS, PARTICLES, JOBS = 10_000, 20, 100, 2
# The two-body tool at its defaults, median of 3 seeds, on this machine kind: seconds in
# its synthesis (as a process), and its winner's worst pose error (mm, deg), from the
# issue. power_shovel (K = 3) has no figure there: the three-body tool was not timed.
CPP: dict[str, tuple[float, float, float, float] | None] = {
    "wall_bed": (0.76, 0.78, 275.0, 90.0),  # its one candidate misses the last pose
    "wall_chair_3poses": (2.37, 2.39, 5.9, 1.0),
    "folding_roof": (1.29, 1.33, 0.02, 0.01),
    "power_shovel": None,
}


def in_process(path: Path, seed: int) -> dict[str, float | str]:
    design = load_xml_design(path)
    search = replace(
        design.search, samples=SAMPLES, iterations=ITERATIONS, particles=PARTICLES, seed=seed
    )
    design = replace(design, search=search)
    start = time.perf_counter()
    try:
        result = synthesize(design, jobs=JOBS)
    except NoSolutionError as exc:
        return {"seconds": time.perf_counter() - start, "error": str(exc)}
    seconds = time.perf_counter() - start
    mm, deg = independent_pose_errors(design, result.linkage)
    return {"seconds": seconds, "mm": mm, "deg": deg, "mechanism": result.record["mechanism"]}


def as_process(path: Path, seed: int) -> float:
    """``linkwright synth`` of ``path`` as a user runs it: the whole command's wall time."""
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "linkwright", "synth", str(path), "-o", out]
        argv += ["--jobs", str(JOBS), "--samples", str(SAMPLES), "--seed", str(seed)]
        start = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True)
        seconds = time.perf_counter() - start
    if done.returncode not in (0, 1):
        raise SystemExit(f"{path.name}: {done.stderr.strip()}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--designs", nargs="+", default=sorted(CPP))
    args = parser.parse_args()
    if not DESIGNS.is_dir():
        raise SystemExit(f"no {DESIGNS}: the multi-body tools' files are not on this machine")

    in_process(DESIGNS / "wall_bed.xml", 0)  # loads (or compiles) the kernels
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.1f}; Python {platform.python_version()}. {SAMPLES:,} samples, "
        f"{ITERATIONS} iterations, {PARTICLES} particles, --jobs {JOBS}; medians of seeds "
        f"{', '.join(map(str, args.seeds))} (the process: --samples and --seed, the XML's "
        "own search being linkwright's defaults, 20 iterations and 100 particles).\n"
    )
    print(
        "| design | C++ s (process) | linkwright s, in-process (x C++) | as a process (x C++) "
        "| worst pose error mm / deg, per seed | C++ mm / deg |"
    )
    print("|---|---|---|---|---|---|")
    for name in args.designs:
        path = DESIGNS / f"{name}.xml"
        runs = [in_process(path, seed) for seed in args.seeds]
        procs = [as_process(path, seed) for seed in args.seeds]
        inner = statistics.median(float(r["seconds"]) for r in runs)
        outer = statistics.median(procs)
        cpp = CPP.get(name)
        ratio_in = f" ({inner / cpp[0]:.1f})" if cpp else ""
        ratio_out = f" ({outer / cpp[1]:.1f})" if cpp else ""
        errors = " / ".join(
            "none" if "error" in r else f"{float(r['mm']):.2g} mm {float(r['deg']):.2g} deg"
            for r in runs
        )
        cpp_cells = f"{cpp[0]} ({cpp[1]})" if cpp else "-"
        cpp_error = f"{cpp[2]:g} / {cpp[3]:g}" if cpp else "-"
        print(
            f"| {name} | {cpp_cells} | {inner:.2f}{ratio_in} | {outer:.2f}{ratio_out} "
            f"| {errors} | {cpp_error} |"
        )
        sys.stdout.flush()


if __name__ == "__main__":
    main()
