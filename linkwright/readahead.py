"""Reading ahead the compiled libraries that a command is about to load, so that on a cold
page cache the disk reads them while the interpreter imports and works.

A synth's process loads about 90 MB of shared libraries (NumPy's OpenBLAS and core, SCIP,
GEOS, the kernels' extension: benchmarks/RESULTS.md). Where the page cache holds none of
them (after a reboot, or once other work pushed them out), each is read on its first page
faults, one small read at a time, while the process waits. Asking the kernel for all of
them at once (``posix_fadvise(POSIX_FADV_WILLNEED)``, which starts the reads and returns)
queues the reads together, and SCIP's, needed only after the search
(`linkwright.synthesis.layering` imports it then), is read during the search. On a warm
page cache it costs under a millisecond. Nothing is imported here: the packages are found
on the import path as the import will find them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from importlib.machinery import PathFinder
from pathlib import Path

# The kernels' extension, beside the synthesis search's modules (`synthesis.synth.jit`).
KERNELS = Path(__file__).resolve().parent / "synthesis" / "synth"
# The packages with compiled libraries that a command loads, by command, in the order it
# loads them (the reads are queued in this order); "kernels" stands for `KERNELS`. A
# command not listed reads nothing ahead.
SYNTHESIS_PACKAGES = ("numpy", "shapely", "kernels", "pyscipopt")
PACKAGES: dict[str, tuple[str, ...]] = {
    "synth": SYNTHESIS_PACKAGES,
    "design": SYNTHESIS_PACKAGES,
    "demo": SYNTHESIS_PACKAGES,
}


def libraries(package: str) -> Iterator[Path]:
    """The shared libraries of an installed ``package``: its extension modules (in its
    folder and the folders one below), and those a wheel vendors beside it
    (``<package>.libs``, auditwheel's folder). Nothing if it is not installed. It is
    looked for on ``sys.path`` as its import will look (whose directory listings the
    import then reuses)."""
    if package == "kernels":
        yield from KERNELS.glob("_kernels*.so")
        return
    spec = PathFinder.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return
    for location in spec.submodule_search_locations:
        folder = Path(location)
        yield from folder.glob("*.so")
        yield from folder.glob("*/*.so")
        yield from folder.with_name(f"{folder.name}.libs").glob("*.so*")


def read_ahead(paths: Iterable[Path]) -> None:
    """Start reading ``paths`` into the page cache; the reads go on after this returns. A
    file that cannot be opened is passed over: reading ahead is only a hint."""
    for path in paths:
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            continue
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_WILLNEED)
        except OSError:  # a file system that takes no advice
            pass
        finally:
            os.close(fd)


def read_ahead_for(command: str | None) -> None:
    """Start reading the libraries that ``command`` loads (see `PACKAGES`)."""
    if not hasattr(os, "posix_fadvise"):
        return
    for package in PACKAGES.get(command or "", ()):
        read_ahead(libraries(package))
