"""The multi-pose paper's Table 1 on the bundled examples (issue 3): synthesis times and counts.

Runs `synthesize` with the paper's settings (the designs' defaults: 100,000 samples, 100
particles, 20 iterations) on each example in its own process, so each peak memory
(ru_maxrss) is its own, and prints a markdown table beside the paper's row (8 threads
there; this machine's cores here).

    PYTHONPATH=. .venv/bin/python benchmarks/motion.py [--jobs 2] [--samples N] [NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# Table 1: sampling s, collision check s, solutions before / after the collision check, PFO s.
PAPER = {
    "car-roof-2": (0.33, 2.50, 1781, 35, 0.30),
    "wall-bed": (0.09, 2.01, 3630, 32, 0.37),
    "wall-chair": (0.17, 2.03, 2112, 186, 0.31),
    "car-roof-3": (0.33, 4.12, 451, 5, 0.24),
    "power-shovel": (0.37, 4.68, 77, 10, 0.33),
    "sofa-bed": (0.03, 0.44, 213, 49, 0.07),
    "bulldozer": (0.06, 0.61, 133, 119, 0.08),
    "garbage-truck": (0.21, 0.46, 4267, 606, 0.80),
    "folding-table": (0.05, 0.20, 909, 225, 0.21),
}


def run_one(name: str, jobs: int, samples: int | None) -> dict[str, object]:
    """Synthesize one example in this process and return its record and peak memory."""
    from linkwright.synthesis.design import load_design
    from linkwright.synthesis.errors import NoSolutionError
    from linkwright.synthesis.synth.run import synthesize

    design = load_design(EXAMPLES / name / "design.json")
    try:
        record = synthesize(design, samples=samples, jobs=jobs).record
    except NoSolutionError as exc:
        record = {"error": str(exc)}
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    record["peak_mb"] = max(own, children) / 1024.0
    return record


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", default=list(PAPER))
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--samples", type=int, default=None)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(run_one(args.names[0], args.jobs, args.samples)))
        return
    rows = []
    for name in args.names:
        cmd = [sys.executable, __file__, "--child", "--jobs", str(args.jobs), name]
        if args.samples:
            cmd += ["--samples", str(args.samples)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rec = json.loads(out.strip().splitlines()[-1])
        rows.append((name, rec))
        print(f"{name}: done", file=sys.stderr)
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"--jobs {args.jobs}; paper: i7, 8 threads.\n"
    )
    print(
        "| object | sampling s | defects s | collision s | before col. | after | PFO s | "
        "total s | paper total s | best cost | peak MB | paper (sampl. / col. / before / after "
        "/ PFO) |"
    )
    print("|" + "---|" * 12)
    for name, rec in rows:
        p = PAPER.get(name, (0, 0, 0, 0, 0))
        paper = f"{p[0]} / {p[1]} / {p[2]} / {p[3]} / {p[4]}"
        paper_total = round(p[0] + p[1] + p[4], 2)
        if "error" in rec:
            print(
                f"| {name} | no solution | | | | | | | {paper_total} | | "
                f"{rec['peak_mb']:.0f} | {paper} |"
            )
            continue
        t, c = rec["times_s"], rec["counts"]
        print(
            f"| {name} ({rec['mechanism']}) | {t['sampling']:.2f} | {t['defects']:.2f} | "
            f"{t['collision']:.2f} | {c['valid_before_collision']} | {c['valid']} | "
            f"{t['pfo']:.2f} | {t['total']:.2f} | {paper_total} | "
            f"{rec['cost']['total']:.3f} | {rec['peak_mb']:.0f} | {paper} |"
        )


if __name__ == "__main__":
    main()
