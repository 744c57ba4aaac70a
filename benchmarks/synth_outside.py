"""Where a ``linkwright synth`` process spends its time outside `synthesize`: the wall time
of each phase of one whole process, from its start to its exit.

Each run starts a fresh process of the Python given (a checkout's or an install's ``.venv``)
that runs the ``linkwright`` command as its console script does (`linkwright.entry.run`)
on ``synth DESIGN -o OUT --jobs 1``, with the command's own functions wrapped to note the
clock (CLOCK_MONOTONIC, which this process and the child share) when each phase ends:

- start: the process's start (/proc/self/stat) to the first line of the child's script:
  the interpreter's start and ``site``;
- cli: importing ``linkwright.cli`` (and whatever it imports);
- parser: building the argument parser; parse: reading the arguments;
- imports: the command's own imports before its work begins (`linkwright.cli._begin`);
- read: reading and checking the design (`read_design`);
- synthesize: `synthesize` itself (its record's ``times_s.total`` is printed beside it);
- write: writing the output folder (`write_synth`);
- exit: the rest, up to the process's end as this script sees it (printing the summary,
  the garbage collector's freeze, the interpreter's exit).

The child's phases come back as one JSON line on a separate pipe; the command's own output
goes to /dev/null. Run from a checkout, it times that checkout's ``.venv``; ``--python``
times another (the base of a comparison), the runs of each alternated.

    .venv/bin/python benchmarks/synth_outside.py DESIGN.json [DESIGN.json ...] [--runs 3]
        [--python OTHER/.venv/bin/python] [--cpu 0]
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

PHASES = ("start", "cli", "parser", "parse", "imports", "read", "synthesize", "write", "exit")

# The child: it notes the clock at each phase's end and writes the notes to the file
# descriptor it is given. It wraps the command's functions where they are looked up when
# called, so the command runs its own code, unchanged.
CHILD = r"""
import os, sys, time
noted = {"main": time.monotonic()}
stat = open("/proc/self/stat").read()
ticks = int(stat.rsplit(")", 1)[1].split()[19])
noted["born"] = noted["main"] - (
    time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
)
fd = int(sys.argv.pop(1))

import linkwright.cli as cli
noted["cli"] = time.monotonic()

def note(name, func):
    def wrapped(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        finally:
            noted[name] = time.monotonic()
    return wrapped

build_parser = cli.build_parser
def timed_parser(*args):
    parser = note("parser", build_parser)(*args)
    parser.parse_args = note("parse", parser.parse_args)
    return parser
cli.build_parser = timed_parser
begin = cli._begin
def timed_begin(command):
    begin(command)
    noted["imports"] = time.monotonic()
    import linkwright.synthesis.design as design
    import linkwright.synthesis.stage as stage
    import linkwright.synthesis.synth.run as run
    design.read_design = note("read", design.read_design)
    run.synthesize = note("synthesize", run.synthesize)
    stage.write_synth = note("write", stage.write_synth)
cli._begin = timed_begin

import atexit
atexit.register(lambda: os.write(fd, (__import__("json").dumps(noted) + "\n").encode()))
from linkwright.entry import run
run()
"""


def one_run(python: str, design: Path, out: Path, cpu: int | None) -> dict[str, float]:
    """The phases of one ``synth`` process, in seconds, and its ``times_s.total``."""
    read, write = os.pipe()
    argv = [python, "-c", CHILD, str(write), "synth", str(design), "-o", str(out), "--jobs", "1"]
    if cpu is not None:
        argv = ["taskset", "-c", str(cpu), *argv]
    child = subprocess.Popen(
        argv,
        pass_fds=(write,),
        cwd=out.parent,  # not a checkout, whose folders would shadow an installed linkwright
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as pipe:
        line = pipe.read()
    status = child.wait()
    ended = time.monotonic()
    if status != 0:
        raise SystemExit(f"{python} synth {design}: exit {status}")
    noted = json.loads(line)
    marks = [noted["born"], noted["main"], *(noted[p] for p in PHASES[1:-1]), ended]
    phases = {p: b - a for p, a, b in zip(PHASES, marks[:-1], marks[1:], strict=True)}
    phases["process"] = ended - noted["born"]
    record = json.loads((out / "synthesis.json").read_text())
    phases["times_s.total"] = float(record["times_s"]["total"])
    phases["outside"] = phases["process"] - phases["synthesize"]
    return phases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("designs", type=Path, nargs="+", help="design.json files")
    parser.add_argument("--runs", type=int, default=3, help="runs of each (default 3)")
    parser.add_argument(
        "--python",
        action="append",
        default=[],
        help="another Python to time, alternated with this one (repeatable)",
    )
    parser.add_argument("--cpu", type=int, help="the one core to run on (taskset -c)")
    args = parser.parse_args()
    pythons = [sys.executable, *args.python]
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    print(f"load average before: {os.getloadavg()[0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="synth-outside-") as tmp:
        for k in range(args.runs):
            for design in args.designs:
                for python in pythons:
                    out = Path(tmp) / f"{design.stem}-{pythons.index(python)}-{k}"
                    phases = one_run(python, design.resolve(), out, args.cpu)
                    rows.setdefault((design.stem, python), []).append(phases)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    columns = [*PHASES, "outside", "process", "times_s.total"]
    for name, statistic in (("medians", statistics.median), ("least", min)):
        print(f"\n{name} of the runs, seconds:\n")
        print("| design | python | " + " | ".join(columns) + " |")
        print("|---|---|" + "---|" * len(columns))
        for (design_name, python), runs in rows.items():
            cells = [f"{statistic(r[c] for r in runs):.3f}" for c in columns]
            print(f"| {design_name} | {python} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
