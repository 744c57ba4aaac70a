"""The multi-pose paper's Fig. 13 and Fig. 14 on the bundled examples (issue 3).

Fig. 13: the best cost against the pose noise sigma (in units of d), for a four-bar and
for chains of K = 1, 2, 3 bodies. Fig. 14: the best cost with and without the particle
filter at the same budget, over seeds: "without" gets, as extra initial samples, the
evaluations the filter spends (particles x iterations). Writes two PNGs and prints the
figures as markdown tables.

    .venv/bin/python benchmarks/motion_figures.py [--samples 20000] [--seeds 20] [-o DIR]
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from linkwright.synthesis.design import Design, load_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.synth.run import synthesize

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SIGMAS = (0.0, 0.25, 0.5, 0.75, 1.0)
# Fig. 13b's K = 1, 2, 3 and Fig. 14's example.
BY_K = {1: "garbage-truck", 2: "wall-bed", 3: "power-shovel"}


def best_cost(design: Design, jobs: int, **search: Any) -> float | None:
    """The winner's Eq. 14 cost with ``design.search`` changed by ``search``; None if none."""
    design = replace(design, search=replace(design.search, **search))
    try:
        return float(synthesize(design, jobs=jobs).record["cost"]["total"])
    except NoSolutionError:
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000, help="initial samples per run")
    parser.add_argument("--seeds", type=int, default=20, help="seeds for Fig. 14")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("-o", "--out", type=Path, default=Path("benchmarks"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    print(f"Fig. 13: best cost against sigma ({args.samples} samples, seed 0)\n")
    print("| example | K | " + " | ".join(f"sigma {s:g}" for s in SIGMAS) + " |")
    print("|---|---|" + "---|" * len(SIGMAS))
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, name in BY_K.items():
        design = load_design(EXAMPLES / name / "design.json")
        costs = [best_cost(design, args.jobs, sigma=s, samples=args.samples) for s in SIGMAS]
        cells = " | ".join("none" if c is None else f"{c:.3f}" for c in costs)
        print(f"| {name} | {k} | {cells} |")
        shown = [(s, c) for s, c in zip(SIGMAS, costs, strict=True) if c is not None]
        ax.plot([s for s, _ in shown], [c for _, c in shown], "o-", label=f"{name} (K = {k})")
    ax.set_xlabel("sigma [d]")
    ax.set_ylabel("best cost (Eq. 14)")
    ax.set_title("Best cost against the pose noise (cf. the paper's Fig. 13)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig13_sigma.png", dpi=120)

    name = BY_K[1]
    design = load_design(EXAMPLES / name / "design.json")
    extra = design.search.particles * design.search.iterations
    with_pfo: list[float] = []
    without: list[float] = []
    for seed in range(args.seeds):
        a = best_cost(design, args.jobs, seed=seed, samples=args.samples)
        b = best_cost(design, args.jobs, seed=seed, samples=args.samples + extra, iterations=0)
        if a is not None and b is not None:
            with_pfo.append(a)
            without.append(b)
    print(
        f"\nFig. 14: {name}, {len(with_pfo)} seeds, {args.samples} samples + PFO "
        f"({design.search.particles} particles x {design.search.iterations} iterations) "
        f"against {args.samples + extra} samples without\n"
    )
    print("| | median best cost | mean | min | max |")
    print("|---|---|---|---|---|")
    for label, values in (("with PFO", with_pfo), ("without PFO", without)):
        if values:
            print(
                f"| {label} | {statistics.median(values):.3f} | {statistics.mean(values):.3f} "
                f"| {min(values):.3f} | {max(values):.3f} |"
            )
    better = sum(a < b for a, b in zip(with_pfo, without, strict=True))
    print(f"\nThe filter found the lower cost for {better} of {len(with_pfo)} seeds.")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.boxplot([with_pfo, without], tick_labels=["with PFO", "without PFO"])
    ax.set_ylabel("best cost (Eq. 14)")
    ax.set_title(f"{name}: same budget, {len(with_pfo)} seeds (cf. the paper's Fig. 14)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "fig14_pfo.png", dpi=120)


if __name__ == "__main__":
    main()
