"""A light start: building the command line, printing every ``--help`` and parsing a
command of every kind loads none of the heavy packages (MuJoCo, trimesh, numba, SciPy,
...); each stage's handler imports them when it runs.

Deterministic on purpose: a module list, not a timing (the times are measured by
benchmarks/light_start.py).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# What a stage may import when it runs, never when its parser is built. numpy too: no
# parser needs it.
HEAVY = (
    "numpy",
    "numba",
    "llvmlite",
    "mujoco",
    "trimesh",
    "manifold3d",
    "matplotlib",
    "scipy",
    "pyscipopt",
    "shapely",
    "starlette",
    "uvicorn",
    "distributed",
    "dask",
    "dynamixel_sdk",
    "serial",
    "PIL",
    "svgpathtools",
    "lxml",
    "networkx",
)

# One command line of every (sub)command with every option that has a type= or choices=,
# so that the type callables run too; parsed only, no handler is called.
COMMANDS = (
    ["simulate", "d.json", "l.json", "-o", "o", "--step-deg", "2"],
    ["synth", "d.json", "-o", "o", "--samples", "10", "--seed", "1", "--jobs", "1"],
    ["import", "d.xml", "-o", "d.json", "--mm-per-unit", "5"],
    ["verify", "o", "--servo", "xl430-w250", "--speed-rpm", "5", "--gravity", "down",
     "--payload", "bed=10", "--safety-factor", "3"],
    ["fabricate", "o", "--link-height", "3", "--segments", "48", "--check-angles", "3"],
    ["drive", "o", "--dry-run", "--id", "2", "--baud", "57600", "--servo", "xm430-w350",
     "--cycles", "2", "--speed-rpm", "5", "--bus-watchdog-ms", "100"],
    ["virtual-servo", "--servo", "xl430-w250", "--id", "3", "--baud", "57600"],
    ["design", "d.json", "-o", "o", "--samples", "10", "--servo", "xm430-w350"],
    ["demo", "-o", "o", "--seed", "2"],
    ["report", "o"],
    ["examples", "--copy", "kidney", "k"],
    ["path", "c.json", "-o", "o", "--time-limit", "1", "--method", "local", "--coupler",
     "general", "--anchor-box", "0,0,10,10", "--link-mm", "1,20", "--frame-mm", "1,20",
     "--jobs", "1", "--seed", "1"],
    ["studio", "d.json", "--port", "0", "-o", "w"],
    ["batch", "path", "f", "-o", "o", "--workers", "1", "--time-limit", "1", "--seed", "1"],
    ["batch", "synth", "f", "-o", "o", "--samples", "10", "--seeds", "0-3",
     "--weight", "size=0,1"],
)  # fmt: skip

SCRIPT = textwrap.dedent(
    """
    import argparse, contextlib, io, json, sys

    from linkwright import cli

    def subcommands(parser):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield [name], sub
                    for more, subsub in subcommands(sub):
                        yield [name, *more], subsub

    parser = cli.build_parser()
    helped = []
    for words in [[]] + [words for words, _ in subcommands(parser)]:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            try:
                cli.build_parser().parse_args([*words, "--help"])
            except SystemExit as exc:
                assert exc.code == 0, (words, exc.code)
        assert out.getvalue().startswith("usage: linkwright"), (words, out.getvalue())
        helped.append(" ".join(words))
    for argv in json.loads(sys.argv[1]):
        cli.build_parser().parse_args(argv)
    heavy = json.loads(sys.argv[2])
    print(json.dumps({"helped": helped, "loaded": [m for m in heavy if m in sys.modules]}))
    """
)


def test_help_and_parsing_load_no_heavy_package() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(COMMANDS), json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    # Every command's help was printed (the list is the parser's own, so a new command is
    # covered without editing this test)...
    helped = set(result["helped"])
    assert {"", "synth", "verify", "fabricate", "drive", "path", "studio", "batch synth"} <= helped
    parsed = [" ".join(argv) + " " for argv in COMMANDS]
    missing = [h for h in helped if h and not any(c.startswith(h + " ") for c in parsed)]
    assert missing == [], f"COMMANDS has no command line of {missing}"
    # ...and nothing heavy came with it.
    assert result["loaded"] == [], f"loaded by --help or parsing: {result['loaded']}"


def test_the_stage_table_names_what_each_stage_registers() -> None:
    # `cli.STAGES` says which module adds which commands, so that a command line naming its
    # command imports only that module: it must be what each `register` really adds.
    from linkwright import cli

    for module, commands in cli.STAGES.items():
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(module).register(sub)
        assert tuple(sub.choices) == commands, module
    everything = cli.build_parser()
    (listing,) = (a for a in everything._actions if isinstance(a, argparse._SubParsersAction))
    assert tuple(listing.choices) == tuple(c for cs in cli.STAGES.values() for c in cs)


# What one stage's command line may not import: the other stages' command lines, and what
# their help strings and checks would need; ``numpy.ma`` (np.unique's first call) and
# ``importlib.metadata`` (the version) are a synth's only for want of care.
NOT_FOR_SYNTH = (
    "linkwright.batch",
    "linkwright.pipeline",
    "linkwright.report",
    "linkwright.rig.cli",
    "linkwright.sim.cli",
    "linkwright.fabrication.cli",
    "linkwright.studio.cli",
    "linkwright.synthesis.path.cli",
    "mujoco",
    "trimesh",
    "manifold3d",
    "matplotlib",
    "scipy",
    "PIL",
    "distributed",
    "dynamixel_sdk",
    "numpy.ma",
    "importlib.metadata",
)

# The ``linkwright`` command as its console script runs it, on the words given; at exit it
# prints the modules of ``NOT_FOR_SYNTH`` that it loaded, and whether the kernels came
# compiled ahead of time (else numba compiled them, and is loaded by right).
PROCESS = textwrap.dedent(
    """
    import atexit, json, sys

    watched = json.loads(sys.argv.pop(1))

    def loaded():
        jit = sys.modules.get("linkwright.synthesis.synth.jit")
        print(json.dumps({
            "loaded": [m for m in watched if m in sys.modules],
            "numba": "numba" in sys.modules,
            "ahead_of_time": bool(jit and jit.AHEAD_OF_TIME),
        }), file=sys.stderr)

    atexit.register(loaded)
    sys.argv[0] = "linkwright"
    from linkwright.entry import run
    run()
    """
)


def _command_loads(argv: list[str], cwd: str, script: list[str] | None = None) -> dict[str, object]:
    """What ``script`` (default: `PROCESS` watching `NOT_FOR_SYNTH`) prints on its last
    line of stderr at exit, after the command of ``argv`` ran."""
    script = script or [PROCESS, json.dumps(NOT_FOR_SYNTH)]
    done = subprocess.run(
        [sys.executable, "-c", *script, *argv],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stderr.strip().splitlines()[-1])
    return result


def test_synth_help_loads_no_other_stage(tmp_path: Path) -> None:
    result = _command_loads(["synth", "--help"], str(tmp_path))
    assert result["loaded"] == [], f"loaded by synth --help: {result['loaded']}"
    assert not result["numba"]


def test_a_synth_process_loads_only_what_synthesis_and_its_files_need(tmp_path: Path) -> None:
    design = EXAMPLES / "garbage-truck" / "design.json"
    argv = ["synth", str(design), "-o", str(tmp_path / "out"), "--samples", "1000", "--jobs", "1"]
    result = _command_loads(argv, str(tmp_path))
    # It wrote its whole folder (the pictures and motion.json included) ...
    assert (tmp_path / "out" / "animation.svg").is_file()
    # ... with nothing of another stage, nor of what it does not use.
    assert result["loaded"] == [], f"loaded by synth: {result['loaded']}"
    if result["ahead_of_time"]:
        assert not result["numba"], "the kernels came compiled, yet numba was imported"


# A synth whose depth ordering it solves, as its console script runs it: at exit it prints
# the shared libraries its process mapped (/proc/self/maps), those that the read-ahead of
# its command names, and whether SCIP was imported before its work began.
MAPPED = textwrap.dedent(
    """
    import atexit, json, sys

    from linkwright import cli

    before_work = {}
    begin = cli._begin

    def noted_begin(command):
        begin(command)
        before_work["pyscipopt"] = "pyscipopt" in sys.modules

    cli._begin = noted_begin

    def mapped():
        from linkwright import readahead

        with open("/proc/self/maps") as maps:
            fields = [line.split(None, 5) for line in maps]
        paths = {f[5].strip() for f in fields if len(f) == 6}
        read = {str(p.resolve()) for n in readahead.PACKAGES["synth"]
                for p in readahead.libraries(n)}
        print(json.dumps({
            "mapped": sorted(p for p in paths if ".so" in p),
            "read_ahead": sorted(read),
            "before_work": before_work,
        }), file=sys.stderr)

    atexit.register(mapped)
    sys.argv[0] = "linkwright"
    from linkwright.entry import run
    run()
    """
)


def test_a_synth_loads_scip_after_its_work_begins_and_reads_ahead_all_it_maps(
    tmp_path: Path,
) -> None:
    design = EXAMPLES / "garbage-truck" / "design.json"
    out = tmp_path / "out"
    argv = ["synth", str(design), "-o", str(out), "--samples", "1000", "--jobs", "1"]
    result: dict[str, Any] = _command_loads(argv, str(tmp_path), [MAPPED])
    # The run solved a depth ordering (stack.json is SCIP's optimum), yet SCIP was not
    # loaded before the work began: it comes with the ordering's model, not with the
    # modules that a stage reading a solved stack imports too.
    assert json.loads((out / "stack.json").read_text())["layers"] >= 1
    assert result["before_work"] == {"pyscipopt": False}
    # Every library mapped from numpy's, shapely's and pyscipopt's installs, and the
    # kernels' extension, is one the read-ahead names (a new vendored library, or one moved
    # to another folder, would be read from disk the slow way on a cold page cache).
    import numpy
    import pyscipopt
    import shapely

    homes = [Path(m.__file__).resolve().parent for m in (numpy, shapely, pyscipopt)]
    homes += [h.with_name(f"{h.name}.libs") for h in homes]
    mapped = [p for p in result["mapped"] if any(Path(p).is_relative_to(h) for h in homes)]
    assert any("_multiarray_umath" in p for p in mapped), result["mapped"]
    assert any("libscip" in p for p in mapped), result["mapped"]
    assert sorted(set(mapped) - set(result["read_ahead"])) == []
    from linkwright.synthesis.synth import jit

    if jit.AHEAD_OF_TIME:
        kernels = [p for p in result["mapped"] if "/_kernels" in p]
        assert kernels and set(kernels) <= set(result["read_ahead"])


def test_the_page_cache_probe_tells_a_dropped_file_from_a_read_one(tmp_path: Path) -> None:
    from linkwright.readahead import cached

    path = tmp_path / "library.so"
    with path.open("wb") as file:
        file.write(b"\x7fELF" + bytes(64 * 1024))
        file.flush()
        os.fsync(file.fileno())  # dirty pages stay in the page cache whatever is asked
    fd = os.open(path, os.O_RDONLY)
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)
    if not hasattr(os, "RWF_NOWAIT"):
        pytest.skip("no reads without waiting here")
    assert not cached(path)
    path.read_bytes()
    assert cached(path)


# Reading ahead on a warm page cache, and on a cold one: the probe is a stand-in for the
# kernels' extension in a folder of the test's own (the real one may be mapped by another
# process beside the test, whose pages no advice drops), dropped from the page cache first
# or read; what it imported and whether it started its thread.
READ_AHEAD = textwrap.dedent(
    """
    import json, os, sys, threading
    from pathlib import Path
    from linkwright import readahead

    folder = Path(sys.argv[3])
    probe = folder / "_kernels.test.so"
    with probe.open("wb") as file:
        file.write(bytes(64 * 1024))
        file.flush()
        os.fsync(file.fileno())  # dirty pages stay in the page cache whatever is asked
    if sys.argv[2] == "cold":
        fd = os.open(probe, os.O_RDONLY)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        os.close(fd)
    else:
        probe.read_bytes()
    readahead.KERNELS = folder
    readahead.read_ahead_for("synth")
    started = [t for t in threading.enumerate() if t.name == "readahead"]
    for thread in started:
        thread.join()
    print(json.dumps({
        "started": bool(started),
        "loaded": [m for m in json.loads(sys.argv[1]) if m in sys.modules],
    }))
    """
)


@pytest.mark.parametrize("cache", ["warm", "cold"])
def test_reading_ahead_imports_nothing_and_runs_only_on_a_cold_page_cache(
    cache: str, tmp_path: Path
) -> None:
    if not hasattr(os, "RWF_NOWAIT"):
        pytest.skip("no reads without waiting here: nothing is read ahead")
    done = subprocess.run(
        [sys.executable, "-c", READ_AHEAD, json.dumps(HEAVY), cache, str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    result = json.loads(done.stdout)
    assert result["loaded"] == []
    assert result["started"] == (cache == "cold")
