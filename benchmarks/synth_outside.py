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

Beside each phase's wall time the child notes its CPU time (``cpu``: the process's, all its
threads), which a loaded machine stretches less than the wall time, and ``read_mb``: what the
process fetched from storage (Linux's /proc/self/io ``read_bytes``, page faults of mapped
libraries included); on a warm page cache it is about 0.

``--cold`` starts each run against a page cache that holds none of the files a synth reads:
before each run, every file of the Python's install (its venv, or the installed wheel), of
the checkout's packages it imports from and of the standard library is dropped from the page
cache (``posix_fadvise(POSIX_FADV_DONTNEED)``, which any user may ask of a file they can
read; pages that a running process has mapped stay). That is a page-cache drop limited to
what a synth reads, the nearest a user can come to a reboot.

The child's phases come back as one JSON line on a separate pipe; the command's own output
goes to /dev/null. Run from a checkout, it times that checkout's ``.venv``; ``--python``
times another (the base of a comparison), the runs of each alternated.

    .venv/bin/python benchmarks/synth_outside.py DESIGN.json [DESIGN.json ...] [--runs 3]
        [--python OTHER/.venv/bin/python] [--cpu 0] [--cold]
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
cpu = {"main": time.process_time()}
stat = open("/proc/self/stat").read()
ticks = int(stat.rsplit(")", 1)[1].split()[19])
noted["born"] = noted["main"] - (
    time.clock_gettime(time.CLOCK_BOOTTIME) - ticks / os.sysconf("SC_CLK_TCK")
)
fd = int(sys.argv.pop(1))

import linkwright.cli as cli
noted["cli"] = time.monotonic()
cpu["cli"] = time.process_time()

def note(name, func):
    def wrapped(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        finally:
            noted[name] = time.monotonic()
            cpu[name] = time.process_time()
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
    cpu["imports"] = time.process_time()
    import linkwright.synthesis.design as design
    import linkwright.synthesis.stage as stage
    import linkwright.synthesis.synth.run as run
    design.read_design = note("read", design.read_design)
    run.synthesize = note("synthesize", run.synthesize)
    stage.write_synth = note("write", stage.write_synth)
cli._begin = timed_begin

def report():
    cpu["exit"] = time.process_time()
    io = dict(line.split(": ") for line in open("/proc/self/io").read().splitlines())
    record = {"noted": noted, "cpu": cpu, "read_bytes": int(io["read_bytes"])}
    os.write(fd, (__import__("json").dumps(record) + "\n").encode())

import atexit
atexit.register(report)
from linkwright.entry import run
run()
"""


def one_run(python: str, design: Path, out: Path, cpu: int | None) -> dict[str, float]:
    """The phases of one ``synth`` process, in seconds (wall, and ``cpu:PHASE`` CPU), its
    ``times_s.total`` and what it read from storage (``read_mb``)."""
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
    child_record = json.loads(line)
    noted, used = child_record["noted"], child_record["cpu"]
    marks = [noted["born"], noted["main"], *(noted[p] for p in PHASES[1:-1]), ended]
    phases = {p: b - a for p, a, b in zip(PHASES, marks[:-1], marks[1:], strict=True)}
    phases["process"] = ended - noted["born"]
    record = json.loads((out / "synthesis.json").read_text())
    phases["times_s.total"] = float(record["times_s"]["total"])
    phases["outside"] = phases["process"] - phases["synthesize"]
    # CPU: the start's is what the interpreter had used when the script began; the exit's
    # ends at the atexit function (what the interpreter's end takes after it is not seen).
    cpu_marks = [0.0, used["main"], *(used[p] for p in PHASES[1:-1]), used["exit"]]
    for p, a, b in zip(PHASES, cpu_marks[:-1], cpu_marks[1:], strict=True):
        phases[f"cpu:{p}"] = b - a
    phases["cpu:outside"] = used["exit"] - phases["cpu:synthesize"]
    phases["read_mb"] = child_record["read_bytes"] / 1e6
    return phases


# What a synth of the Python given reads: where its packages and the standard library are.
WHERE = """
import json, os, sys, sysconfig
import linkwright, numpy
libpython = os.path.join(sysconfig.get_config_var("LIBDIR") or "",
                         sysconfig.get_config_var("INSTSONAME") or "")
print(json.dumps([sys.prefix, sysconfig.get_paths()["stdlib"], linkwright.__path__[0],
                  numpy.__path__[0], os.path.realpath(sys.executable), libpython]))
"""


def read_files(python: str) -> list[Path]:
    """Every file under the install of ``python`` (its venv, the folders its packages come
    from), its standard library, the interpreter and libpython."""
    where = subprocess.run([python, "-c", WHERE], capture_output=True, text=True, check=True)
    files: list[Path] = []
    for root in {Path(p).resolve() for p in json.loads(where.stdout)}:
        if root.is_file():
            files.append(root)
        for folder, _, names in os.walk(root):
            files.extend(Path(folder) / n for n in names)
    return files


def drop_from_page_cache(files: list[Path]) -> None:
    """Ask the kernel to drop ``files``' pages from its page cache (those no process has
    mapped go)."""
    for path in files:
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:  # a dangling link, a socket
            continue
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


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
    parser.add_argument(
        "--cold", action="store_true", help="drop what a synth reads from the page cache first"
    )
    args = parser.parse_args()
    pythons = [sys.executable, *args.python]
    files = {python: read_files(python) for python in pythons} if args.cold else {}
    rows: dict[tuple[str, str], list[dict[str, float]]] = {}
    print(f"load average before: {os.getloadavg()[0]:.2f}", flush=True)
    with tempfile.TemporaryDirectory(prefix="synth-outside-") as tmp:
        for k in range(args.runs):
            for design in args.designs:
                for python in pythons:
                    out = Path(tmp) / f"{design.stem}-{pythons.index(python)}-{k}"
                    if args.cold:
                        drop_from_page_cache(files[python])
                    phases = one_run(python, design.resolve(), out, args.cpu)
                    rows.setdefault((design.stem, python), []).append(phases)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    columns = [
        *PHASES,
        "outside",
        "process",
        "times_s.total",
        "cpu:start",
        "cpu:cli",
        "cpu:imports",
        "cpu:write",
        "cpu:outside",
        "read_mb",
    ]
    for name, statistic in (("medians", statistics.median), ("least", min), ("most", max)):
        print(f"\n{name} of the runs, seconds:\n")
        print("| design | python | " + " | ".join(columns) + " |")
        print("|---|---|" + "---|" * len(columns))
        for (design_name, python), runs in rows.items():
            cells = [f"{statistic(r[c] for r in runs):.3f}" for c in columns]
            print(f"| {design_name} | {python} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
