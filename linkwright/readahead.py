"""Reading ahead the compiled libraries that a command is about to load, when the page
cache does not hold them, so that the disk reads them while the interpreter imports.

A synth's process loads about 100 MB of shared libraries (NumPy's OpenBLAS and core, SCIP,
GEOS, the kernels' extension: benchmarks/RESULTS.md). Where the page cache holds none of
them (after a reboot, or once other work pushed them out), each is read on its page faults,
a small read at a time, while the process waits. Asking the kernel for all of them at once
(``posix_fadvise(POSIX_FADV_WILLNEED)``) from a thread queues the reads together while the
process goes on; SCIP's, needed only after the search (`linkwright.synthesis.layering`
imports it then), are read during the search.

On a warm page cache (the common case) the look-ups and the advice would cost more than
they save, so one page of the kernels' extension (linkwright's own, which only its commands
keep in the page cache) is read first without waiting for the disk (``RWF_NOWAIT``): where
it is in the page cache, nothing more is done. Nothing is imported here: the packages are
found on the import path as their import will find them.
"""

from __future__ import annotations

import os
import threading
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
    """Ask the kernel to read ``paths`` into the page cache. A file that cannot be opened
    is passed over: reading ahead is only a hint."""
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


def cached(path: Path) -> bool:
    """Whether the first page of ``path`` is in the page cache (read without waiting for the
    disk); True where that cannot be told, so that nothing is read ahead."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return True
    try:
        return os.preadv(fd, [bytearray(4096)], 0, os.RWF_NOWAIT) > 0
    except BlockingIOError:
        return False
    except OSError:  # a file system that cannot read without waiting
        return True
    finally:
        os.close(fd)


def read_ahead_for(command: str | None) -> None:
    """Where the page cache does not hold the kernels' extension, start reading every
    library that ``command`` loads (see `PACKAGES`), from a daemon thread (which the
    process's end does not wait for): the kernel reads part of a large file before its
    advice returns, and the process imports meanwhile."""
    packages = PACKAGES.get(command or "", ())
    if not packages or not hasattr(os, "RWF_NOWAIT"):
        return
    probe = next(libraries("kernels"), None)
    if probe is None or cached(probe):
        return
    paths = (path for package in packages for path in libraries(package))
    threading.Thread(target=read_ahead, args=(paths,), name="readahead", daemon=True).start()
