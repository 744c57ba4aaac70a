"""How long the command line takes to start: every ``--help``, and a warm ``synth``'s time
outside `synthesize`.

Each round runs, one after the other, ``linkwright --help``, ``linkwright SUB --help`` for
every subcommand (``batch path`` and ``batch synth`` too) and ``linkwright synth
examples/EXAMPLE/design.json -o DIR --jobs 1``; the table gives the median over the rounds.
For synth, "in synthesize" is the ``times_s.total`` of the synthesis.json it wrote, and
"outside" the process's wall time minus it (start-up, imports, writing the files, exit).
One synth before the rounds warms the kernels' cache. Writes nothing outside a temporary
folder. Targets (issue 25): every ``--help`` within 0.5 s, a warm synth within 0.5 s
outside `synthesize`.

    .venv/bin/python benchmarks/light_start.py [--runs 5] [--example folding-table]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]


def subcommands() -> list[list[str]]:
    """Every (sub)command of the parser, as the words that name it."""
    from linkwright.cli import build_parser

    def walk(parser: argparse.ArgumentParser) -> list[list[str]]:
        found: list[list[str]] = []
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    found += [[name], *([name, *more] for more in walk(sub))]
        return found

    return walk(build_parser())


def wall_s(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def synth_s(linkwright: str, design: Path, out: Path) -> tuple[float, float]:
    """(wall, in synthesize) seconds of one ``synth`` into ``out``."""
    wall = wall_s([linkwright, "synth", str(design), "-o", str(out), "--jobs", "1"])
    record = json.loads((out / "synthesis.json").read_text())
    return wall, float(record["times_s"]["total"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="rounds (default 5)")
    parser.add_argument("--example", default="folding-table", help="the design synth runs on")
    parser.add_argument(
        "--linkwright",
        default=str(Path(sys.executable).parent / "linkwright"),
        help="the command to time (default: the one beside this Python)",
    )
    args = parser.parse_args()
    exe: str = args.linkwright
    design = ROOT / "examples" / args.example / "design.json"
    helps = [[], *subcommands()]
    times: dict[str, list[float]] = {" ".join(["linkwright", *w, "--help"]): [] for w in helps}
    synth_wall: list[float] = []
    synth_in: list[float] = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="light-start-") as tmp:
        synth_s(exe, design, Path(tmp) / "warm")  # the kernels' cache, warm
        for k in range(args.runs):
            for words in helps:
                times[" ".join(["linkwright", *words, "--help"])].append(
                    wall_s([exe, *words, "--help"])
                )
            wall, inside = synth_s(exe, design, Path(tmp) / f"run{k}")
            synth_wall.append(wall)
            synth_in.append(inside)
    load_after = os.getloadavg()

    print(
        f"{args.runs} rounds; load average {load_before[0]:.2f} before, {load_after[0]:.2f} after"
    )
    print()
    print("| command | median (s) | min (s) | max (s) |")
    print("|---|---|---|---|")
    for command, values in times.items():
        print(
            f"| `{command}` | {statistics.median(values):.3f} | {min(values):.3f} | "
            f"{max(values):.3f} |"
        )
    outside = [w - i for w, i in zip(synth_wall, synth_in, strict=True)]
    synth = f"`linkwright synth examples/{args.example}/design.json -o DIR --jobs 1`"
    for what, values in (
        ("wall", synth_wall),
        ("in synthesize (times_s.total)", synth_in),
        ("outside synthesize (wall - total)", outside),
    ):
        print(
            f"| {synth}: {what} | {statistics.median(values):.3f} | {min(values):.3f} | "
            f"{max(values):.3f} |"
        )


if __name__ == "__main__":
    main()
