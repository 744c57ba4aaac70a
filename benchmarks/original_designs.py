"""linkwright against the original tools on their own design files (issues 11 and 28).

Three groups of the tools' XML files (read directly, as ``linkwright import`` reads them: 1
unit = 10 mm, a body without ``<linkage_region>`` gets the tools' default), each beside the
C++ figures measured on this machine kind (constants below, cited from the issue that
measured them):

- ``single``: the nine single-body designs of ``../shared/original-designs/`` at the issue
  11 settings, 10,000 samples with 10 PFO iterations and 100,000 with 20, both with 100
  particles and every mechanism type tried, on ``--jobs 1`` and ``--jobs 2``, beside the
  single-body tool's C++ (one core) and the paper's Table 1 (8 threads on its machine);
- ``multi``: the multi-body tools' files of ``../shared/original-designs/multi-body/`` at
  those tools' defaults, 10,000 samples, 20 iterations and 100 particles, on ``--jobs 2``,
  beside the two-body tool (8 work chunks on 2 threads), medians over ``--seeds``;
- ``many``: the single-body tool's designs with more than three key poses (example4 to
  example6 in the issue on the paper's own multi-body designs) at 10,000 samples and 10
  iterations on ``--jobs 1``, beside that tool's worst pose errors, medians over
  ``--seeds``. Those files are not in this repository: give them with ``--files``.

``--files PATH ...`` adds any other file of the original tools, or a design.json (named by
its folder: ``examples/power-shovel/design.json`` is the K = 3 power shovel with three
poses). Each goes to the group its bodies and poses say (more than one moving body:
``multi``; one with more than three key poses: ``many``; else ``single`` at the 10k
setting), with C++ figures where its name is one of the constants'.

``--pipeline`` also takes each multi-body file's winner at each of ``--seeds`` through
``linkwright verify`` and ``linkwright fabricate``, as a user would, and says whether each
passed (or why not). Where verify's torque failure names a stronger servo, verify runs
again with it, as its advice says, and fabricate then leaves out the X430 horn's hub
(``--no-servo-hub``).

Every cell is timed two ways: `synthesize` in this process, after a warm-up run that loads
the kernels, and ``linkwright synth`` as a user runs it, the whole command's wall time, on a
design.json written with the same search: the console script beside this Python, from a
folder outside the checkout, ``--jobs 1`` held to one core as the C++ was (`one_core`),
after a warm-up process (so that none meets a cold page cache). The pose error of a winner
is its worst over the bodies and key poses, of the body's frame origin [mm] and its angle
[deg], as the C++ figures measure it; it is re-measured here with `synthesis.kinematics`
(the reference solver, not the synthesis kernels) and checked against what synthesis.json
reports. The
single group's times are the best of ``--repeat`` runs of one seed (on this virtual machine
one run of the same work can take up to 1.5 times another), the process's worst beside it.

    .venv/bin/python benchmarks/original_designs.py [--groups single multi many]
        [--settings 10k 100k] [--jobs 1 2] [--repeat 3] [--seeds 0 1 2]
        [--designs NAME ...] [--files PATH ...] [--pipeline]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from linkwright.synthesis.design import Design, read_design, save_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.synth.run import synthesize

DESIGNS = Path(__file__).resolve().parents[2] / "shared" / "original-designs"
MULTI_BODY = DESIGNS / "multi-body"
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
PARTICLES = 100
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

# The multi-body tools at their defaults (10k samples, 20 iterations, 100 particles).
MULTI_SAMPLES, MULTI_ITERATIONS, MULTI_JOBS = 10_000, 20, 2
# The issue on the paper's own multi-body designs: the two-body tool
# (gnishida/KinematicDesign2D_TwoBodies_MultiThread, 8 work chunks on 2 threads, built
# headless on this machine kind), medians of 3 seeds: seconds in its synthesis, seconds as a
# process, and its winner's worst pose error (mm, deg). The three-body tool (power_shovel)
# was not timed. The files of wall_bed_3poses, wall_chair and folding_roof2 are not in
# ../shared; give them with --files.
MULTI_CPP: dict[str, tuple[float, float, float, float]] = {
    "wall_bed": (0.76, 0.78, 275.0, 90.0),  # its one candidate misses the last pose
    "wall_bed_3poses": (3.41, 3.43, 4.7, 1.8),
    "wall_chair": (0.80, 0.83, 0.07, 0.04),
    "wall_chair_3poses": (2.37, 2.39, 5.9, 1.0),
    "folding_roof": (1.29, 1.33, 0.02, 0.01),
    "folding_roof2": (1.67, 1.71, 0.11, 0.03),
}
# The paper's Table 1 total for the wall bed (8 threads).
MULTI_PAPER_S = {"wall_bed": 2.47}

# More than three key poses (one body): the single-body tool's C++ at 10k samples and 10
# iterations, its winner's worst pose error (mm, deg) at the pose it reaches that minimises
# distance + 10 x angle, median of seeds 0-2, from the same issue; it gives no times.
MANY_SAMPLES, MANY_ITERATIONS, MANY_JOBS = 10_000, 10, 1
MANY_CPP: dict[str, tuple[float, float]] = {
    "example4": (3.7, 0.06),
    "example5": (19.9, 1.7),
    "example6": (21.9, 0.65),
}
# Each group's goal, as the issues give it.
GOALS = {
    "single": f"jobs 1 <= the C++ time, jobs 2 <= {TWO_JOB_TARGET} of it; pose errors <= the C++'s",
    "multi": "at most the C++'s time, in-process and as a process; every pose within 0.5 mm "
    "/ 0.5 deg, or at most the C++'s error where it meets none exactly",
    "many": "position and angle errors each at most the C++'s",
}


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


def design_name(path: Path) -> str:
    """A design file's name in the tables: its stem, or its folder's for a design.json."""
    return path.parent.name if path.name == "design.json" else path.stem


def with_search(path: Path, samples: int, iterations: int, seed: int = 0) -> Design:
    """The original file (or a design.json) at a setting: every mechanism type tried, 100
    particles."""
    design = read_design(path)
    search = replace(
        design.search, samples=samples, iterations=iterations, particles=PARTICLES, seed=seed
    )
    return replace(design, mechanism="auto", search=search)


def in_process(design: Design, jobs: int) -> dict[str, object]:
    """`synthesize` in this process: seconds, and the winner's mechanism, valid count, worst
    pose errors (re-measured), mean link length and whether it layers."""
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
            f"{design.name}: synthesis.json reports {reported_mm:.3f} mm / "
            f"{reported_deg:.3f} deg, the reference solver {mm:.3f} mm / {deg:.3f} deg",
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


# The ``linkwright`` command of this Python's install: the console script a user runs.
LINKWRIGHT = Path(sys.executable).with_name("linkwright")


def one_core(jobs: int) -> list[str]:
    """The command's prefix that holds a ``--jobs 1`` run to one core, as the C++ figures
    were measured (taskset -c: the first core this process may use); none for more jobs."""
    if jobs != 1 or not hasattr(os, "sched_getaffinity"):
        return []
    return ["taskset", "-c", str(min(os.sched_getaffinity(0)))]


def as_process(design: Design, jobs: int) -> float:
    """``linkwright synth`` of ``design`` (written as a design.json) as a user runs it: the
    installed console script, from a folder of its own (not this checkout, whose folders
    ``python -m`` would put first on the import path), ``--jobs 1`` on one core (`one_core`);
    the whole command's wall time. Exit 1 (no linkage found) is timed as well."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "design.json"
        save_design(design, path)
        argv = [*one_core(jobs), str(LINKWRIGHT), "synth", str(path), "-o", f"{tmp}/out"]
        start = time.perf_counter()
        done = subprocess.run([*argv, "--jobs", str(jobs)], capture_output=True, text=True, cwd=tmp)
        seconds = time.perf_counter() - start
    if done.returncode not in (0, 1):
        raise SystemExit(f"{design.name}: {done.stderr.strip()}")
    return seconds


def _ratio(seconds: float, cpp_s: float | None) -> str:
    return f"{seconds:.2f} ({seconds / cpp_s:.2f})" if cpp_s else f"{seconds:.2f}"


def single(
    paths: Sequence[Path], settings: Sequence[str], jobs: Sequence[int], repeat: int
) -> None:
    """The single-body group: best of ``repeat`` runs per cell, in-process and as a process."""
    for setting in settings:
        samples, iterations = SETTINGS[setting]
        column = 0 if setting == "10k" else 1
        print(f"### Single body: {samples:,} samples, {iterations} iterations, 100 particles\n")
        print(
            "| design | C++ s | "
            + " | ".join(f"jobs {j}: in-process s (x C++) | as a process s (x C++)" for j in jobs)
            + " | mechanism | valid | pose error mm / deg | C++ mm / deg | mean link mm |"
            + (" paper 8 thr. s |" if setting == "100k" else "")
        )
        print("|" + "---|" * (7 + 2 * len(jobs) + (1 if setting == "100k" else 0)))
        for path in paths:
            name = path.stem
            cpp = CPP.get(name)
            cpp_s = cpp[column] if cpp else None
            design = with_search(path, samples, iterations)
            cells, last = [], {}
            for j in jobs:
                runs = [in_process(design, j) for _ in range(repeat)]
                procs = [as_process(design, j) for _ in range(repeat)]
                best = min(float(r["seconds"]) for r in runs)  # type: ignore[arg-type]
                worst = f", worst {max(procs):.2f}" if len(procs) > 1 else ""
                cells += [_ratio(best, cpp_s), _ratio(min(procs), cpp_s) + worst]
                last = runs[-1]
            cpp_error = f"{cpp[2]} / {cpp[3]}" if cpp else "-"
            if "error" in last:
                detail = f"none | 0 | - | {cpp_error} | - |"
            else:
                detail = (
                    f"{last['mechanism']} | {last['valid']} | {last['mm']:.2f} / "
                    f"{last['deg']:.2f} | {cpp_error} | {last['link_mm']:.0f} |"
                )
            paper = f" {PAPER_TOTAL_S.get(name, '')} |" if setting == "100k" else ""
            cpp_cell = f"{cpp_s}" if cpp_s else "-"
            print(f"| {name} | {cpp_cell} | " + " | ".join(cells) + f" | {detail}{paper}")
            sys.stdout.flush()
        print(f"\nGoal: {GOALS['single']}.\n")


def _per_seed(
    path: Path, samples: int, iterations: int, jobs: int, seeds: Sequence[int]
) -> tuple[float, float, str]:
    """Medians over the seeds of the in-process and the process time, and each seed's worst
    pose error."""
    runs, procs = [], []
    for seed in seeds:
        design = with_search(path, samples, iterations, seed)
        runs.append(in_process(design, jobs))
        procs.append(as_process(design, jobs))
    errors = " / ".join(
        "none" if "error" in r else f"{float(r['mm']):.2g} mm {float(r['deg']):.2g} deg"  # type: ignore[arg-type]
        for r in runs
    )
    inner = statistics.median(float(r["seconds"]) for r in runs)  # type: ignore[arg-type]
    return inner, statistics.median(procs), errors


def multi(paths: Sequence[Path], seeds: Sequence[int]) -> None:
    """The multi-body group, beside the two-body tool."""
    print(
        f"### Multi-body: {MULTI_SAMPLES:,} samples, {MULTI_ITERATIONS} iterations, "
        f"{PARTICLES} particles, --jobs {MULTI_JOBS}; medians of seeds "
        f"{', '.join(map(str, seeds))}\n"
    )
    print(
        "| design | C++ s (process) | linkwright in-process s (x C++) | as a process s (x C++) "
        "| worst pose error mm / deg, per seed | C++ mm / deg | paper 8 thr. s |"
    )
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        name = design_name(path)
        inner, outer, errors = _per_seed(path, MULTI_SAMPLES, MULTI_ITERATIONS, MULTI_JOBS, seeds)
        cpp = MULTI_CPP.get(name)
        cpp_cells = f"{cpp[0]} ({cpp[1]})" if cpp else "-"
        cpp_error = f"{cpp[2]:g} / {cpp[3]:g}" if cpp else "-"
        print(
            f"| {name} | {cpp_cells} | {_ratio(inner, cpp[0] if cpp else None)} "
            f"| {_ratio(outer, cpp[1] if cpp else None)} | {errors} | {cpp_error} "
            f"| {MULTI_PAPER_S.get(name, '')} |"
        )
        sys.stdout.flush()
    print(f"\nGoal: {GOALS['multi']}.\n")


def _last_line(done: subprocess.CompletedProcess[str]) -> str:
    lines = (done.stderr.strip() or done.stdout.strip()).splitlines()
    return lines[-1].replace("|", "/") if lines else ""


def _command(argv: Sequence[str]) -> tuple[subprocess.CompletedProcess[str], str]:
    """``linkwright ARGV`` as a command, and its table cell: pass, or its exit status and
    last line."""
    done = subprocess.run(
        [sys.executable, "-m", "linkwright", *argv], capture_output=True, text=True
    )
    return done, "pass" if done.returncode == 0 else f"exit {done.returncode}: {_last_line(done)}"


def pipeline(paths: Sequence[Path], seeds: Sequence[int]) -> None:
    """Each file's winner at each seed through verify and fabricate, as commands. Where
    verify fails on torque and names a servo that would carry it, it is run again with that
    servo, as its advice says, and the parts are made without the X430 horn's hub.
    fabricate runs whatever verify said: whether the parts can be made is its own answer."""
    print(
        "### The winners through verify and fabricate\n\n"
        "| design | seed | synth | verify | fabricate |\n|---|---|---|---|---|"
    )
    for path, seed in ((path, seed) for path in paths for seed in seeds):
        design = with_search(path, MULTI_SAMPLES, MULTI_ITERATIONS, seed)
        cells = []
        with tempfile.TemporaryDirectory() as tmp:
            save_design(design, Path(tmp) / "design.json")
            out = f"{tmp}/out"
            steps = [
                ["synth", f"{tmp}/design.json", "-o", out, "--jobs", str(MULTI_JOBS)],
                ["verify", out, "--no-render"],
                ["fabricate", out, "--no-render"],
            ]
            hubless = False  # True once verify needed a servo whose horn the hub does not fit
            for argv in steps:
                if argv[0] == "fabricate" and hubless:
                    argv = [*argv, "--no-servo-hub"]
                done, cell = _command(argv)
                advised = re.search(r"try --servo (\S+)", done.stderr)
                if argv[0] == "verify" and done.returncode == 1 and advised:
                    servo = advised.group(1)
                    done, again = _command([*argv, "--servo", servo])
                    cell += f"; with `--servo {servo}`: {again}"
                    hubless = True
                elif argv[0] == "fabricate" and hubless:
                    cell += " (`--no-servo-hub`)"
                cells.append(cell)
                if argv[0] == "synth" and done.returncode != 0:
                    break
        cells += ["-"] * (3 - len(cells))
        print(f"| {design_name(path)} | {seed} | " + " | ".join(cells) + " |")
        sys.stdout.flush()
    print()


def many(paths: Sequence[Path], seeds: Sequence[int]) -> None:
    """The group of one body with more than three key poses, beside the single-body tool's
    pose errors."""
    print(
        f"### More than three key poses: {MANY_SAMPLES:,} samples, {MANY_ITERATIONS} "
        f"iterations, {PARTICLES} particles, --jobs {MANY_JOBS}; medians of seeds "
        f"{', '.join(map(str, seeds))}\n"
    )
    print(
        "| design | poses | linkwright in-process s | as a process s "
        "| worst pose error mm / deg, per seed | C++ mm / deg |"
    )
    print("|---|---|---|---|---|---|")
    for path in paths:
        name = design_name(path)
        poses = len(read_design(path).moving_bodies[0].poses)
        inner, outer, errors = _per_seed(path, MANY_SAMPLES, MANY_ITERATIONS, MANY_JOBS, seeds)
        cpp = MANY_CPP.get(name)
        cpp_error = f"{cpp[0]:g} / {cpp[1]:g}" if cpp else "-"
        print(f"| {name} | {poses} | {inner:.2f} | {outer:.2f} | {errors} | {cpp_error} |")
        sys.stdout.flush()
    print(f"\nGoal: {GOALS['many']}.\n")


def group_of(path: Path) -> str:
    """The group a design file belongs to, by its bodies and poses."""
    design = read_design(path)
    if len(design.moving_bodies) > 1:
        return "multi"
    return "many" if len(design.moving_bodies[0].poses) > 3 else "single"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--groups", nargs="+", choices=list(GOALS), default=list(GOALS), help="what to run"
    )
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--jobs", nargs="+", type=int, default=[1, 2], help="single group")
    parser.add_argument("--repeat", type=int, default=3, help="runs per single cell; the best")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="multi, many")
    parser.add_argument(
        "--designs", nargs="+", help="only these names (of the bundled files and --files)"
    )
    parser.add_argument("--files", nargs="+", type=Path, default=[], help="more XML files")
    parser.add_argument(
        "--pipeline", action="store_true", help="multi: the winners through verify, fabricate"
    )
    args = parser.parse_args(argv)

    found: dict[str, list[Path]] = {"single": [], "multi": [], "many": []}
    found["single"] = [
        DESIGNS / f"{name}.xml" for name in ORDER if (DESIGNS / f"{name}.xml").is_file()
    ]
    if MULTI_BODY.is_dir():
        found["multi"] = sorted(MULTI_BODY.glob("*.xml"))
    for path in args.files:
        if not path.is_file():
            raise SystemExit(f"{path}: no such file")
        found[group_of(path)].append(path)
    if args.designs:
        found = {
            g: [p for p in paths if design_name(p) in args.designs] for g, paths in found.items()
        }

    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.1f}; Python {platform.python_version()}.\n"
    )
    warm = next((p for g in args.groups for p in found[g]), None)
    if warm is None:
        raise SystemExit(f"no design files for {', '.join(args.groups)} (looked in {DESIGNS})")
    in_process(with_search(warm, 200, 1), 1)  # loads (or compiles) the kernels
    # The first process after other work may meet a cold page cache (the libraries read
    # from disk: benchmarks/synth_outside.py --cold); every timed one meets a warm one.
    as_process(with_search(warm, 200, 1), 1)
    if "single" in args.groups and found["single"]:
        single(found["single"], args.settings, args.jobs, args.repeat)
    if "multi" in args.groups and found["multi"]:
        multi(found["multi"], args.seeds)
        if args.pipeline:
            pipeline(found["multi"], args.seeds)
    if "many" in args.groups:
        missing = sorted(set(MANY_CPP) - {design_name(p) for p in found["many"]})
        if found["many"]:
            many(found["many"], args.seeds)
        if missing:
            print(f"Not on this machine (give them with --files): {', '.join(missing)}.\n")
    print(f"Load after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
