"""The one numba configuration of the compiled kernels: the decorators, and the disk cache
that makes every run after the first (or after an install that compiled them) a warm one.

The cache is this package's own (`KernelCacheLocator`), in a folder named after a hash of
every module of the package (`kernel_sources_hash`): numba compiles a cached kernel again
when the kernel's own file changes, but not when a kernel it calls, in another file, does,
so a cache shared across versions would run stale code. Inside it each module has a folder
named by its place in the package, not by where the package is installed, and numba stamps
each entry with its source's content hash: a cache made in one place (a wheel's build, a
checkout) is right in any other.

The kernels are compiled for a generic x86-64 (or the build's architecture) rather than
this machine's CPU model, so that the cache holds on any CPU of that architecture; on
these kernels (scalar loops with early exits) that costs nothing measurable
(benchmarks/RESULTS.md). A wheel carries its kernels compiled at build time
(``_compiled/``, written by `linkwright.kernels`); the first import copies them into the
user's cache, so a fresh install starts warm even with site-packages read-only.
Import this module before any kernel is defined.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numba
from numba.core import caching

from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fileio import write_bytes_atomic

_PACKAGE = Path(__file__).resolve().parent
# Where a wheel's build puts the compiled kernels (`linkwright.kernels.compile_kernels`).
PACKAGED = _PACKAGE / "_compiled"
# Written last, when every kernel is compiled: what the cache was made by.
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


def expected_manifest() -> dict[str, str]:
    """What a complete cache for this process must have been compiled with."""
    return {
        "sources": SOURCES,
        "numba": numba.__version__,
        "python": f"{sys.version_info[0]}.{sys.version_info[1]}{getattr(sys, 'abiflags', '')}",
        "cpu": str(numba.config.CPU_NAME),  # type: ignore[attr-defined]
    }


def read_manifest(root: Path) -> dict[str, Any] | None:
    try:
        manifest = json.loads((root / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) else None


def is_complete(root: Path) -> bool:
    """True if ``root`` holds every kernel, compiled for this process's numba, Python and
    sources."""
    manifest = read_manifest(root)
    if manifest is None:
        return False
    expected = expected_manifest()
    return all(manifest.get(key) == value for key, value in expected.items())


def write_manifest(root: Path, seconds: float) -> None:
    """Mark ``root`` complete: every kernel was compiled into it, in ``seconds``."""
    manifest = {**expected_manifest(), "compile_s": round(seconds, 1)}
    write_bytes_atomic(json.dumps(manifest, indent=1).encode(), root / MANIFEST)


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def default_root() -> Path:
    """The cache folder of these sources under NUMBA_CACHE_DIR, or the user's cache folder
    (XDG_CACHE_HOME, ~/.cache)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        base = Path(os.environ["NUMBA_CACHE_DIR"]) / "linkwright"
    else:
        home = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        base = Path(home) / "linkwright"
    return base / f"numba-{SOURCES}"


def _choose_root() -> Path:
    """The cache folder: LINKWRIGHT_KERNEL_CACHE as given; else `default_root`, and where
    that cannot be written, a temporary folder."""
    given = os.environ.get("LINKWRIGHT_KERNEL_CACHE")
    if given:
        return Path(given)
    root = default_root()
    if _writable(root):
        return root
    return Path(tempfile.gettempdir()) / f"linkwright-{os.getuid()}" / f"numba-{SOURCES}"


def adopt_packaged(root: Path, packaged: Path = PACKAGED) -> bool:
    """Copy the kernels a wheel's build compiled into ``root``, if they fit this process
    and ``root`` is not complete already. Each file lands whole (a process reading the
    cache meanwhile sees the old file or the new one), the manifest last. Returns whether
    it copied. Never raises: a copy that fails only means a compile."""
    if is_complete(root) or not is_complete(packaged):
        return False
    try:
        for source in sorted(packaged.rglob("*")):
            if source.is_dir() or source.name == MANIFEST:
                continue
            target = root / source.relative_to(packaged)
            write_bytes_atomic(source.read_bytes(), target)
        write_bytes_atomic((packaged / MANIFEST).read_bytes(), root / MANIFEST)
    except (OSError, InputError):  # InputError: a cache entry that is not a regular file
        return False
    return True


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


class KernelCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba's cache locator for this package's kernels: ``CACHE / <module>``, the module
    named by its place in the package (``sweep``, ``mechanisms.chain``)."""

    def __init__(self, py_func: Any, py_file: str) -> None:
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        module = Path(py_file).resolve().relative_to(_PACKAGE).with_suffix("")
        self._cache_path = str(CACHE / ".".join(module.parts))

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

CACHE = _choose_root()
adopt_packaged(CACHE)
prune_stale_caches(CACHE)
if KernelCacheLocator not in caching.CacheImpl._locator_classes:
    caching.CacheImpl._locator_classes.insert(0, KernelCacheLocator)

# nogil: the batches are split over threads (`synthesis.synth.threads`), one per core.
jit = numba.njit(cache=True, nogil=True)
# The functions of the inner loops (a field lookup, a polygon test, a kinematic step, the
# fit of one piece of E_rigid and its checks) allocate nothing and are compiled without
# numba's reference counting: with it, every call that passes arrays (or a tuple of them,
# like `Scene`) pays two atomic operations per array, ten times the cost of a field lookup.
# They take their scratch arrays from the caller.
leaf = numba.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
