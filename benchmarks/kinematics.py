"""Throughput and peak memory of the batched kinematics (issue: foundation).

Solves 100,000 random four-bars and 10,000 random K = 3 chains at 360 crank
angles each, reducing every chunk to what synthesis needs of it (which
configurations close, and the worst transmission angle per candidate). Each
case runs in its own process so its peak memory (ru_maxrss) is its own.

    .venv/bin/python benchmarks/kinematics.py [--jobs 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from linkwright.synthesis.kinematics import Configuration, compile_plan, map_chunks
from linkwright.synthesis.linkage import chain_joint_names, chain_linkage

CASES = {"four-bar": (1, 100_000), "K=3 chain": (3, 10_000)}
N_ANGLES = 360


def run_case(name: str, jobs: int, repeat: int) -> dict[str, float]:
    n_bodies, n_cand = CASES[name]
    n_joints = len(chain_joint_names(n_bodies))
    rng = np.random.default_rng(0)
    xy = rng.uniform(0.0, 200.0, size=(n_cand, n_joints, 2))
    plan = compile_plan(chain_linkage(xy[0], [f"b{k}" for k in range(n_bodies)]))
    crank = np.linspace(0.0, 2.0 * np.pi, N_ANGLES, endpoint=False)

    def reduce(_: slice, conf: Configuration) -> tuple[int, np.ndarray]:
        worst = np.where(conf.valid, conf.worst_transmission_rad(), np.inf).min(axis=1)
        return int(conf.valid.sum()), worst

    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        parts = map_chunks(reduce, plan, xy, crank, jobs=jobs)
        best = min(best, time.perf_counter() - start)
    n_valid = sum(p[0] for p in parts)
    configs = n_cand * N_ANGLES
    return {
        "candidates": n_cand,
        "angles": N_ANGLES,
        "seconds": best,
        "configs_per_s": configs / best,
        "valid_fraction": n_valid / configs,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _cpu_model() -> str:
    try:
        with Path("/proc/cpuinfo").open(encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    parser.add_argument("--case", choices=list(CASES), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:  # the child process of one case
        print(json.dumps(run_case(args.case, args.jobs, args.repeat)))
        return
    print(
        f"machine: {_cpu_model()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, numpy {np.__version__}, jobs={args.jobs}"
    )
    print(
        "| case | candidates x angles | best time (s) | configurations/s | closes | peak RSS (MB) |"
    )
    print("|---|---|---|---|---|---|")
    for name in CASES:
        out = subprocess.run(
            [sys.executable, __file__, "--case", name, "--jobs", str(args.jobs),
             "--repeat", str(args.repeat)],
            check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        r = json.loads(out)
        print(
            f"| {name} | {r['candidates']:,} x {r['angles']} | {r['seconds']:.2f} | "
            f"{r['configs_per_s'] / 1e6:.1f} M | {100 * r['valid_fraction']:.0f}% | "
            f"{r['peak_rss_mb']:.0f} |"
        )


if __name__ == "__main__":
    main()
