"""The compiled synthesis kernels: compiled once, at install or on first use, and said so.

`compile_kernels` runs small syntheses of bundled designs that between them call every
kernel with the argument types a synthesis uses (a K = 1 multi-bar and slider-crank, the
K = 2 and K = 3 chains), then marks the cache complete. A wheel's build calls it into the
package (`linkwright/synthesis/synth/_compiled`, see setup.py); the Makefile's set-up into
the user's cache. `ensure_kernels` is what the commands call before synthesis: nothing when
the cache is complete, else one line saying what is compiled, how long it takes and that it
happens once, then the compile.

    python -m linkwright.kernels            # compile into the cache this process uses
    python -m linkwright.kernels --into DIR # into DIR (a wheel's build)
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

# About how long the compile takes on two cores (measured: 75-95 s on an idle machine of
# the project's kind, more on a loaded one).
COMPILE_ESTIMATE = "about 1.5 minutes on 2 cores"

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
    """True if every kernel is compiled in this process's cache (a run starts warm)."""
    from linkwright.synthesis.synth import jit

    return jit.is_complete(jit.CACHE)


def compile_notice() -> str:
    return (
        f"compiling the synthesis kernels ({COMPILE_ESTIMATE}); this happens once per "
        f"install, into {cache_folder()}"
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m linkwright.kernels", description=__doc__)
    parser.add_argument("--into", type=Path, help="the cache folder (default: the user's)")
    args = parser.parse_args(argv)
    if args.into is not None:
        # Read by synthesis.synth.jit when it is first imported, below.
        os.environ["LINKWRIGHT_KERNEL_CACHE"] = str(args.into.resolve())
    from linkwright.synthesis.synth import jit

    # A wheel built where these very sources were compiled already (a checkout's `make`)
    # takes that cache: the same sources, numba and Python compile to the same code.
    if jit.adopt_packaged(jit.CACHE, packaged=jit.default_root()):
        print(f"the kernels were compiled in {jit.default_root()}: copied")
    if kernels_ready():
        print(f"the kernels are compiled in {cache_folder()}")
        return 0
    print(compile_notice(), flush=True)
    seconds = compile_kernels(say=lambda line: print(line, flush=True))
    print(f"compiled in {seconds:.0f} s into {cache_folder()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
