"""The compiled synthesis kernels: built once, at install, and said so where they are not.

`build_extension` compiles the kernels ahead of time into the package's extension module
(`synthesis.synth.jit`): a wheel's build does (setup.py), and so does a checkout's set-up
(`make kernels`). It first runs small syntheses of bundled designs under numba's
just-in-time compiler (`compile_kernels`), which between them call every kernel with the
argument types a synthesis uses (a K = 1 multi-bar and slider-crank, the K = 2 and K = 3
chains): that both fills numba's cache, for the runs that compile at run time, and tells
the extension's build each entry point's signatures. A process whose extension fits its
sources compiles nothing. Where it does not (a checkout whose kernels changed since their
build), `ensure_kernels` is what the commands call before synthesis: nothing when numba's
cache is complete, else one line saying what is compiled, how long it takes and that it
happens once, then the compile.

    python -m linkwright.kernels            # build the extension into the package, and
                                            # complete numba's cache
    python -m linkwright.kernels --into DIR # into DIR (a wheel's build)
    python -m linkwright.kernels --into DIR --from SRC # copied from SRC where it fits
    python -m linkwright.kernels --jit-only # only numba's cache (no C compiler needed)
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import shutil
import sys
import sysconfig
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

# About how long numba's compile takes on two cores (measured: 75-130 s on an idle machine
# of the project's kind, more on a loaded one: benchmarks/RESULTS.md, a fresh clone's CI);
# the extension's build adds about 40 s.
COMPILE_ESTIMATE = "about 2 minutes on 2 cores"
# Where the extension and its manifest go by default: the package's own folder.
PACKAGE_KERNELS = Path(__file__).resolve().parent / "synthesis" / "synth"

# Bundled designs, with samples enough that each meets the particle filter, the polish and
# the depth check (a few valid candidates), and few enough that the compile dominates.
WORKLOAD = (("garbage-truck", 3000), ("sofa-bed", 3000), ("wall-bed", 1500), ("power-shovel", 1500))

# The bundled examples (package data; `linkwright.pipeline.EXAMPLES`, whose imports a
# wheel's build need not pay for).
EXAMPLES = Path(__file__).resolve().parent / "examples"

Say = Callable[[str], None]
_compiling = False  # compile_kernels is running: its own syntheses must not start another


def _say_on_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def cache_folder() -> Path:
    from linkwright.synthesis.synth import jit

    return jit.CACHE


def kernels_ready() -> bool:
    """True if no kernel compiles in this process: the extension fits its sources, or
    numba's cache is complete (a run starts warm)."""
    from linkwright.synthesis.synth import jit

    return jit.ready()


def compile_notice() -> str:
    return (
        f"compiling the synthesis kernels ({COMPILE_ESTIMATE}); this happens once for "
        f"these sources, into {cache_folder()} (`make kernels` builds them ahead of time)"
    )


def compile_kernels(say: Say | None = None) -> float:
    """Compile every kernel into this process's cache and mark it complete; the seconds it
    took. Already compiled kernels load from the cache, so this is quick when warm."""
    from linkwright.synthesis.synth import jit

    global _compiling
    start = time.perf_counter()
    _compiling = True
    try:
        _compile_workload(say, start)
    finally:
        _compiling = False
    seconds = time.perf_counter() - start
    jit.write_manifest(jit.CACHE, seconds)
    return seconds


def _compile_workload(say: Say | None, start: float) -> None:
    from linkwright.synthesis.design import load_design
    from linkwright.synthesis.errors import NoSolutionError
    from linkwright.synthesis.synth.run import synthesize

    for name, samples in WORKLOAD:
        design = load_design(EXAMPLES / name / "design.json")
        # A "no answer" still ran every kernel up to the verdict: all the compile needs.
        with contextlib.suppress(NoSolutionError):
            synthesize(design, samples=samples, seed=0, jobs=1)
        if say is not None:
            say(f"  kernels for {name}: {time.perf_counter() - start:.0f} s")


def install_cold_start_hook(say: Say | None = _say_on_stderr) -> None:
    """Have every synthesis of this process compile the kernels first if they are not
    (`synthesis.synth.run.cold_start_hook`), after its input is read: a bad design is
    told at once, not after a compile."""
    from linkwright.synthesis.synth import run

    run.cold_start_hook = lambda: ensure_kernels(say)


def ensure_kernels(say: Say | None = _say_on_stderr) -> bool:
    """Compile the kernels if the cache is not complete, first saying so (``say``); True
    if it compiled. The commands call this before their first synthesis
    (`install_cold_start_hook`)."""
    if _compiling or kernels_ready():
        return False
    if say is not None:
        say(f"linkwright: {compile_notice()}")
    seconds = compile_kernels()
    if say is not None:
        say(f"linkwright: kernels compiled in {seconds:.0f} s; later runs start warm")
    return True


def extension_file(folder: Path) -> Path:
    """The extension module's file in ``folder``, for this Python."""
    from linkwright.synthesis.synth.jit import EXTENSION

    return folder / f"{EXTENSION}{sysconfig.get_config_var('EXT_SUFFIX')}"


def extension_fits(folder: Path) -> bool:
    """True if ``folder`` holds the extension built from these sources, by this numba, for
    this Python."""
    from importlib.metadata import version

    from linkwright.synthesis.synth import jit

    manifest = jit.read_manifest(folder / jit.EXTENSION_MANIFEST.name)
    return (
        manifest is not None
        and manifest.get("sources") == jit.SOURCES
        and manifest.get("numba") == version("numba")
        and manifest.get("python") == sysconfig.get_config_var("EXT_SUFFIX")
        and extension_file(folder).is_file()
    )


def copy_extension(source: Path, into: Path) -> bool:
    """Copy the extension in ``source`` into ``into`` if it fits (the same sources, numba
    and Python build the same code: a wheel built in a checkout whose set-up built them),
    the manifest last. Returns whether it copied."""
    from linkwright.synthesis.fileio import write_bytes_atomic
    from linkwright.synthesis.synth import jit

    if source.resolve() == into.resolve() or not extension_fits(source):
        return False
    into.mkdir(parents=True, exist_ok=True)
    manifest = jit.EXTENSION_MANIFEST.name
    (into / manifest).unlink(missing_ok=True)
    write_bytes_atomic(extension_file(source).read_bytes(), extension_file(into))
    extension_file(into).chmod(0o755)
    write_bytes_atomic((source / manifest).read_bytes(), into / manifest)
    return True


def _signatures() -> dict[str, tuple[Callable[..., Any], list[Any]]]:
    """Each entry point's Python function and its numba signatures, as this process's
    syntheses compiled them."""
    from linkwright.synthesis.synth import jit

    found = {}
    for name in jit.ENTRY_POINTS:
        module, function = name.rsplit(".", 1)
        dispatcher = getattr(importlib.import_module(f"{jit.__package__}.{module}"), function)
        signatures = list(dispatcher.nopython_signatures)
        if not signatures:
            raise SystemExit(
                f"python -m linkwright.kernels: no synthesis of the build's workload called "
                f"{name}: extend WORKLOAD in {__name__} so one does"
            )
        found[name] = (dispatcher.py_func, signatures)
    return found


def _export(
    signatures: dict[str, tuple[Callable[..., Any], list[Any]]], build: Path
) -> dict[str, list[str]]:
    """Compile every entry point, and every kernel it calls, into the extension in
    ``build``; the exported symbols of each entry point."""
    from linkwright.synthesis.synth import jit

    with warnings.catch_warnings():
        # numba.pycc is "pending deprecation" in favour of a successor not yet released;
        # until then it is numba's one ahead-of-time compiler (pyproject holds numba's
        # minor release).
        warnings.simplefilter("ignore")
        from numba.pycc import CC
        from numba.pycc import compiler as pycc_compiler

    class ReleasingTheGil(pycc_compiler.Flags):
        """pycc's flags, and the GIL released around each call as the kernels' nogil=True
        does: `synthesis.synth.threads` splits a batch over threads, one per core."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.release_gil = True  # type: ignore[assignment]

    cc = CC(jit.EXTENSION)
    cc.output_dir = str(build)
    cc.target_cpu = ""  # numba's generic CPU of the architecture: the wheel runs on any
    exports: dict[str, list[str]] = {}
    for name, (py_func, sigs) in signatures.items():
        for k, signature in enumerate(sigs):
            symbol = f"{name.replace('.', '__')}__{k}"
            cc.export(symbol, signature)(py_func)
            exports.setdefault(name, []).append(symbol)
    plain = pycc_compiler.Flags
    setattr(pycc_compiler, "Flags", ReleasingTheGil)  # noqa: B010  (read by pycc's compile)
    try:
        cc.compile()
    finally:
        setattr(pycc_compiler, "Flags", plain)  # noqa: B010
    return exports


def build_extension(into: Path, say: Say | None = None) -> float:
    """Build the kernels ahead of time into ``into``: numba's compile of the workload (from
    its cache when complete), then the extension; the manifest last, so that a build cut
    short leaves nothing that fits. The seconds it took. Runs with numba's decorators
    (LINKWRIGHT_KERNELS=jit, set before `synthesis.synth.jit` is first imported)."""
    import numba

    from linkwright.synthesis.fileio import write_bytes_atomic
    from linkwright.synthesis.synth import jit

    if jit.AHEAD_OF_TIME:
        raise RuntimeError("build_extension needs numba's decorators: set LINKWRIGHT_KERNELS=jit")
    start = time.perf_counter()
    if not jit.is_complete(jit.CACHE):
        compile_kernels(say)
    else:
        _compile_workload(None, start)  # loads from the cache: gives the signatures
    if say is not None:
        say(f"  numba's kernels ready: {time.perf_counter() - start:.0f} s; building the extension")
    signatures = _signatures()
    into.mkdir(parents=True, exist_ok=True)
    (into / jit.EXTENSION_MANIFEST.name).unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(dir=into, prefix=".build-") as name:
        build = Path(name)
        exports = _export(signatures, build)
        extension_file(build).replace(extension_file(into))
    seconds = time.perf_counter() - start
    manifest = {
        "sources": jit.SOURCES,
        "numba": numba.__version__,
        "python": sysconfig.get_config_var("EXT_SUFFIX"),
        "build_s": round(seconds, 1),
        "exports": exports,
    }
    write_bytes_atomic(json.dumps(manifest, indent=1).encode(), into / jit.EXTENSION_MANIFEST.name)
    return seconds


def _missing_toolchain() -> str | None:
    """What the extension's build lacks here (a C compiler, Python's headers), or None."""
    compiler = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(compiler) is None:
        return f"no C compiler ({compiler}) to build the kernels' extension: install gcc"
    headers = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not headers.is_file():
        return f"no {headers}: install this Python's development headers (Debian: python3-dev)"
    return None


def _complete_cache() -> None:
    """Compile numba's cache where it is not complete, saying what and for how long."""
    if kernels_ready():
        print(f"numba's kernels are compiled in {cache_folder()}")
        return
    print(compile_notice(), flush=True)
    seconds = compile_kernels(say=lambda line: print(line, flush=True))
    print(f"compiled in {seconds:.0f} s into {cache_folder()}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m linkwright.kernels", description=__doc__)
    parser.add_argument(
        "--into", type=Path, help="the extension's folder (default: the package's own)"
    )
    parser.add_argument(
        "--from",
        dest="source",
        type=Path,
        help="a folder whose extension, if it fits these sources, is copied instead of built",
    )
    parser.add_argument(
        "--jit-only", action="store_true", help="compile numba's cache only, no extension"
    )
    args = parser.parse_args(argv)
    into = (args.into or PACKAGE_KERNELS).resolve()
    # Read by synthesis.synth.jit when it is first imported, below: the build runs the
    # workload through numba's decorators.
    os.environ["LINKWRIGHT_KERNELS"] = "jit"
    if args.jit_only:
        _complete_cache()
        return 0
    # The checkout's own build (`make kernels`) also leaves numba's cache complete, which
    # the in-process tests run: a build fills it on the way; where there is no build
    # (the extension fits already, or no C compiler), it is completed here.
    checkout = into == PACKAGE_KERNELS.resolve()
    if extension_fits(into):
        print(f"the kernels are built: {extension_file(into)}")
        if checkout:
            _complete_cache()
        return 0
    if args.source is not None and copy_extension(args.source, into):
        print(f"the kernels were built in {args.source}: copied")
        return 0
    missing = _missing_toolchain()
    if missing is not None:
        # Not fatal: without the extension the first synthesis compiles with numba, once.
        print(
            f"python -m linkwright.kernels: {missing}; the kernels are left to numba, which "
            f"compiles them on the first synthesis ({COMPILE_ESTIMATE}, once)",
            file=sys.stderr,
        )
        if checkout:
            _complete_cache()
        return 0
    print(
        f"building the synthesis kernels ahead of time ({COMPILE_ESTIMATE} and 40 s more); "
        f"into {into}",
        flush=True,
    )
    seconds = build_extension(into, say=lambda line: print(line, flush=True))
    print(f"built in {seconds:.0f} s: {extension_file(into)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
