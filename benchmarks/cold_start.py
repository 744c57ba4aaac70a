"""First contact (issue 25): a fresh install with an empty kernel cache against a warm one.

Builds linkwright's wheel from this checkout with an empty cache of its own (so the build
compiles the kernels and builds their extension, as it does on a new machine), installs it
into a fresh venv (the dependencies come from this checkout's venv, linkwright itself from
the wheel), and times, as a user meets them, whole commands:

- the first `linkwright demo` there, with an empty user cache, then a second one (warm);
- `linkwright --help` (median of ``--repeat``);
- a warm `linkwright synth` on one core (``taskset``) of each of the original tool's designs
  (``../shared/original-designs/``, 10,000 samples, 10 iterations, 100 particles, every
  mechanism type) as a process (wall time of the command) and in-process (synthesis.json's
  ``times_s.total``), beside the C++ tool's one-core figure
  (`benchmarks/original_designs.py`'s CPP, which was measured in-process; its process adds
  a few milliseconds).

Prints markdown tables, with the machine and its load before and after.

    .venv/bin/python benchmarks/cold_start.py [--repeat 5] [--designs chair table ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.original_designs import CPP, DESIGNS, ORDER, one_core

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _timed(
    argv: list[str], env: dict[str, str], cwd: Path, allowed: tuple[int, ...] = (0,)
) -> tuple[float, str]:
    start = time.perf_counter()
    done = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode not in allowed:
        raise SystemExit(f"{' '.join(argv)}: exit {done.returncode}\n{done.stderr}")
    return seconds, done.stderr


# Not part of a fresh clone: the checkout's own venv, caches and build folder (whose
# compiled kernels a build would reuse).
_NOT_IN_A_CLONE = shutil.ignore_patterns(
    ".git", ".venv", "build", "*.egg-info", "__pycache__", ".mypy_cache", ".ruff_cache",
    ".pytest_cache", ".hypothesis", "linkwright-demo", "linkwright-studio", "_compiled",
    "_kernels*", ".build-*",
)  # fmt: skip


def _install(tmp: Path) -> tuple[Path, float]:
    """A fresh venv holding the wheel built now, from a copy of the checkout as a clone
    has it; the seconds the build took."""
    source = tmp / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=_NOT_IN_A_CLONE)
    dist = tmp / "dist"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp / "build-cache")}
    for name in ("NUMBA_CACHE_DIR", "LINKWRIGHT_KERNEL_CACHE", "LINKWRIGHT_KERNELS"):
        env.pop(name, None)
    pip = [sys.executable, "-m", "pip"]
    build = ["wheel", "--quiet", "--no-deps", "--no-build-isolation", "--wheel-dir", str(dist)]
    build_s, _ = _timed([*pip, *build, str(source)], env, tmp)
    (wheel,) = dist.glob("linkwright-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    install = ["--python", str(python), "install", "--quiet", "--no-deps", "--no-index"]
    subprocess.run([*pip, *install, str(wheel)], check=True)
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv, build_s


def _design_file(name: str, folder: Path, env: dict[str, str], linkwright: Path) -> Path:
    """The original design as a design.json at original_designs.py's 10k setting."""
    imported = folder / f"{name}.json"
    _timed(
        [str(linkwright), "import", str(DESIGNS / f"{name}.xml"), "-o", str(imported)], env, folder
    )
    design = json.loads(imported.read_text())
    design["mechanism"] = "auto"
    design["search"] = {
        **design.get("search", {}),
        "samples": 10_000,
        "iterations": 10,
        "particles": 100,
    }
    imported.write_text(json.dumps(design))
    return imported


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per figure; the median")
    parser.add_argument("--designs", nargs="+", choices=ORDER, default=list(ORDER))
    args = parser.parse_args()
    print(
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"Python {platform.python_version()}; load before: {_load()}\n"
    )
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        venv, build_s = _install(tmp)
        linkwright = venv / "bin" / "linkwright"
        work = tmp / "work"
        work.mkdir()
        env = {**os.environ, "XDG_CACHE_HOME": str(tmp / "user-cache"), "MUJOCO_GL": "egl"}
        for var in ("NUMBA_CACHE_DIR", "LINKWRIGHT_KERNEL_CACHE", "LINKWRIGHT_KERNELS"):
            env.pop(var, None)
        cold_s, cold_err = _timed([str(linkwright), "demo", "-o", "cold"], env, work)
        warm_s, _ = _timed([str(linkwright), "demo", "-o", "warm"], env, work)
        helps = [_timed([str(linkwright), "--help"], env, work)[0] for _ in range(args.repeat)]
        print("| what | seconds |\n|---|---|")
        print(f"| wheel build (compiles the kernels into it) | {build_s:.1f} |")
        print(f"| first `linkwright demo` after the install, empty cache | {cold_s:.1f} |")
        print(f"| second `linkwright demo` (warm) | {warm_s:.1f} |")
        print(f"| cold / warm | {cold_s / warm_s:.2f} |")
        print(f"| `linkwright --help`, median of {args.repeat} | {statistics.median(helps):.2f} |")
        compiled = "compiling" in cold_err
        print(f"\nThe cold demo compiled kernels: {'yes' if compiled else 'no'}.\n")

        print(
            "| design | C++ s (one core) | linkwright in-process s | linkwright process s "
            "| process / C++ |"
        )
        print("|---|---|---|---|---|")
        for name in args.designs:
            design = _design_file(name, work, env, linkwright)
            out = work / f"out-{name}"
            argv = [
                *one_core(1),
                str(linkwright),
                "synth",
                str(design),
                "-o",
                str(out),
                "--jobs",
                "1",
            ]
            # Exit 1 (no linkage meets the poses: bed2 as one chain) is timed as well.
            _timed(argv, env, work, (0, 1))  # the first run of a design writes its folder
            walls, inside = [], []
            record = out / "synthesis.json"
            for _ in range(args.repeat):
                record.unlink(missing_ok=True)
                wall, _ = _timed(argv, env, work, (0, 1))
                walls.append(wall)
                if record.is_file():  # written only when a linkage was found
                    inside.append(json.loads(record.read_text())["times_s"]["total"])
            cpp = CPP[name][0]
            wall = statistics.median(walls)
            within = f"{statistics.median(inside):.2f}" if inside else "no linkage (exit 1)"
            print(f"| {name} | {cpp:.2f} | {within} | {wall:.2f} | {wall / cpp:.2f} |")
    print(f"\nLoad after: {_load()}")


if __name__ == "__main__":
    main()
