"""The compiled synthesis kernels, two ways: ahead of time, or by numba at run time.

**Ahead of time (what an install runs).** `linkwright.kernels` builds the kernels that
Python calls (`ENTRY_POINTS`) into one extension module, ``_kernels``, with numba's AOT
compiler (`numba.pycc`): the same sources, compiled with every kernel they call into
machine code for a generic x86-64 (or the build's architecture). Its manifest,
``_kernels.json``, names the sources it was built from (`kernel_sources_hash`); when they
are these very sources, importing the kernels imports no numba at all and loads nothing: a
command's first synthesis is as quick as its tenth, and `--help` or a 1-second synthesis
pays no compiler's start-up. The decorators then hand back the extension's function for
each entry point, and for every other kernel (compiled code calls it, Python never does) a
guard that says so if called.

**By numba at run time (a checkout whose kernels changed since their last build, or
``LINKWRIGHT_KERNELS=jit``).** The decorators are numba's, with a disk cache of this
package's own (`KernelCacheLocator`), in a folder named after the sources' hash: numba
compiles a cached kernel again when the kernel's own file changes, but not when a kernel
it calls, in another file, does, so a cache shared across versions would run stale code.
Inside it each module has a folder named by its place in the package, and numba stamps
each entry with its source's content hash: a cache made in one place is right in any
other. The kernels are compiled for a generic CPU here too, so the cache holds on any CPU
of the architecture; on these kernels (scalar loops with early exits) that costs nothing
measurable (benchmarks/RESULTS.md). This is also how the test suite runs its in-process
tests, which call inner kernels directly; the commands it runs as processes use the
extension, and a test holds the two to the same candidates bit for bit.

Import this module before any kernel is defined.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from linkwright.synthesis.fileio import write_bytes_atomic

_PACKAGE = Path(__file__).resolve().parent
# The kernels Python calls, as "module.function" under this package: the extension exports
# these (every kernel they call is compiled into them). A kernel called from Python that is
# missing here raises `NotExportedError` in a command, which the suite's commands would meet.
ENTRY_POINTS = (
    "accuracy.fit_to_poses_batch",
    "fit.fit_batch",
    "geom._fill_field",
    "geom.footprint_gaps",
    "polygons.points_in_polygon",
    "sampling._perturb_batch",
    "sweep.collision_batch",
    "sweep.kinematic_batch",
)
# The extension module, and its manifest (written last by its build: what it was built from).
EXTENSION = "_kernels"
EXTENSION_MANIFEST = _PACKAGE / "_kernels.json"
# LINKWRIGHT_KERNELS=jit: numba compiles at run time even where the extension fits.
MODE_VARIABLE = "LINKWRIGHT_KERNELS"
# The numba cache: written last, when every kernel is compiled: what it was made by.
MANIFEST = "manifest.json"
_USED = ".last-used"
# Another version's cache unused this long is removed when this one starts: every
# version compiles into its own folder (about 11 MB), and upgrades would pile them up.
STALE_CACHE_S = 30 * 24 * 3600.0


def kernel_sources_hash() -> str:
    """A short hash of the source of every module of `synthesis.synth` (the kernels')."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(_PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


SOURCES = kernel_sources_hash()  # hashes every source file: once


def read_manifest(path: Path) -> dict[str, Any] | None:
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


class NotExportedError(RuntimeError):
    """A kernel that only compiled code calls was called from Python, with the kernels
    compiled ahead of time."""


def _load_extension() -> tuple[ModuleType, dict[str, Any]] | None:
    """The ahead-of-time kernels and their manifest, if they were built from these sources
    and import here; else None (numba compiles them)."""
    if os.environ.get(MODE_VARIABLE, "").strip().lower() == "jit":
        return None
    manifest = read_manifest(EXTENSION_MANIFEST)
    if manifest is None or manifest.get("sources") != SOURCES:
        return None
    try:
        module = importlib.import_module(f"{__package__}.{EXTENSION}")
    except ImportError:
        return None
    exports = manifest.get("exports")
    symbols = [s for v in exports.values() for s in v] if isinstance(exports, dict) else [None]
    if not all(isinstance(s, str) and hasattr(module, s) for s in symbols):
        return None
    return module, manifest


def kernel_name(func: Callable[..., Any]) -> str:
    """``func``'s name as `ENTRY_POINTS` gives it: "module.function" under this package."""
    module = func.__module__.removeprefix(f"{__package__}.")
    return f"{module}.{func.__name__}"


def _first_that_takes(name: str, compiled: list[Callable[..., Any]]) -> Callable[..., Any]:
    """One callable over an entry point's several exported signatures: the first whose
    argument types fit (an export raises TypeError on arguments it cannot unbox)."""

    def call(*args: Any) -> Any:
        for function in compiled[:-1]:
            try:
                return function(*args)
            except TypeError:
                continue
        return compiled[-1](*args)

    call.__name__ = name
    return call


def _ahead_of_time(module: ModuleType, exports: dict[str, list[str]]) -> Callable[..., Any]:
    def decorate(func: Callable[..., Any]) -> Callable[..., Any]:
        name = kernel_name(func)
        symbols = exports.get(name)
        if symbols:
            compiled = [getattr(module, symbol) for symbol in symbols]
            return compiled[0] if len(compiled) == 1 else _first_that_takes(name, compiled)

        def guard(*args: Any, **kwargs: Any) -> Any:
            raise NotExportedError(
                f"the kernel {name} runs only inside the compiled kernels; to call it from "
                f"Python, add it to ENTRY_POINTS in {__name__} and rebuild them "
                "(python -m linkwright.kernels), or set LINKWRIGHT_KERNELS=jit"
            )

        guard.__name__ = func.__name__
        guard.__wrapped__ = func  # type: ignore[attr-defined]
        return guard

    return decorate


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def default_root() -> Path:
    """The numba cache folder of these sources under NUMBA_CACHE_DIR, or the user's cache
    folder (XDG_CACHE_HOME, ~/.cache)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        base = Path(os.environ["NUMBA_CACHE_DIR"]) / "linkwright"
    else:
        home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(home) / "linkwright"
    return base / f"numba-{SOURCES}"


def _choose_root() -> Path:
    """The numba cache folder: LINKWRIGHT_KERNEL_CACHE as given; else `default_root`, and
    where that cannot be written, a temporary folder."""
    given = os.environ.get("LINKWRIGHT_KERNEL_CACHE")
    if given:
        return Path(given)
    root = default_root()
    if _writable(root):
        return root
    return Path(tempfile.gettempdir()) / f"linkwright-{os.getuid()}" / f"numba-{SOURCES}"


def prune_stale_caches(current: Path, max_age_s: float = STALE_CACHE_S) -> list[Path]:
    """Mark ``current`` as used now, and remove its sibling ``numba-*`` caches unused for
    longer than ``max_age_s`` (by their mark, or their own time without one). Returns what
    it removed. Never raises: a cache that cannot be pruned costs only disk."""
    removed = []
    try:
        current.mkdir(parents=True, exist_ok=True)
        (current / _USED).touch()
        now = time.time()
        for other in current.parent.glob("numba-*"):
            if other == current or not other.is_dir():
                continue
            mark = other / _USED
            used = (mark if mark.exists() else other).stat().st_mtime
            if now - used > max_age_s:
                shutil.rmtree(other, ignore_errors=True)
                removed.append(other)
    except OSError:
        pass
    return removed


def expected_manifest() -> dict[str, str]:
    """What a complete numba cache for this process must have been compiled with."""
    import numba

    return {
        "sources": SOURCES,
        "numba": numba.__version__,
        "python": f"{sys.version_info[0]}.{sys.version_info[1]}{getattr(sys, 'abiflags', '')}",
        "cpu": str(numba.config.CPU_NAME),  # type: ignore[attr-defined]
    }


def is_complete(root: Path) -> bool:
    """True if the numba cache ``root`` holds every kernel, compiled for this process's
    numba, Python and sources."""
    manifest = read_manifest(root / MANIFEST)
    if manifest is None:
        return False
    expected = expected_manifest()
    return all(manifest.get(key) == value for key, value in expected.items())


def write_manifest(root: Path, seconds: float) -> None:
    """Mark the numba cache ``root`` complete: every kernel was compiled into it, in
    ``seconds``."""
    manifest = {**expected_manifest(), "compile_s": round(seconds, 1)}
    write_bytes_atomic(json.dumps(manifest, indent=1).encode(), root / MANIFEST)


def ready() -> bool:
    """True if no kernel needs compiling in this process: the extension fits, or the numba
    cache is complete."""
    return AHEAD_OF_TIME or is_complete(CACHE)


def numba_version() -> str:
    """The numba that compiled (or compiles) the kernels this process runs."""
    if EXTENSION_BUILD is not None:
        return str(EXTENSION_BUILD.get("numba", "?"))
    import numba

    return str(numba.__version__)


def _numba_decorators(root: Path) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """numba's decorators, caching into ``root`` (this package's locator first)."""
    import numba
    from numba.core import caching

    class KernelCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        """numba's cache locator for this package's kernels: ``root / <module>``, the module
        named by its place in the package (``sweep``, ``mechanisms.chain``)."""

        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            module = Path(py_file).resolve().relative_to(_PACKAGE).with_suffix("")
            self._cache_path = str(root / ".".join(module.parts))

        def get_cache_path(self) -> str:
            return self._cache_path

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> KernelCacheLocator | None:
            if not Path(py_file).resolve().is_relative_to(_PACKAGE):
                return None
            locator: KernelCacheLocator | None = super().from_function(py_func, py_file)
            return locator

    # Portable code, unless the user chose a CPU: numba reads these when it first compiles.
    if "NUMBA_CPU_NAME" not in os.environ:
        numba.config.CPU_NAME = "generic"  # type: ignore[attr-defined]
        numba.config.CPU_FEATURES = ""  # type: ignore[attr-defined]
    caching.CacheImpl._locator_classes.insert(0, KernelCacheLocator)
    # nogil: the batches are split over threads (`synthesis.synth.threads`), one per core.
    jit = numba.njit(cache=True, nogil=True)
    # The functions of the inner loops (a field lookup, a polygon test, a kinematic step,
    # the fit of one piece of E_rigid and its checks) allocate nothing and are compiled
    # without numba's reference counting: with it, every call that passes arrays (or a
    # tuple of them, like `Scene`) pays two atomic operations per array, ten times the cost
    # of a field lookup. They take their scratch arrays from the caller.
    leaf = numba.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
    return jit, leaf


jit: Callable[..., Any]
leaf: Callable[..., Any]
_extension = _load_extension()
AHEAD_OF_TIME = _extension is not None
# The extension's manifest (what built it), when it runs the kernels.
EXTENSION_BUILD: dict[str, Any] | None = None
if _extension is not None:
    EXTENSION_BUILD = _extension[1]
    CACHE = default_root()  # unused: named for messages only, and not created
    jit = leaf = _ahead_of_time(_extension[0], EXTENSION_BUILD["exports"])
else:
    CACHE = _choose_root()
    prune_stale_caches(CACHE)
    jit, leaf = _numba_decorators(CACHE)
