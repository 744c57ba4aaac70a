"""The one numba configuration of the compiled kernels: the decorators and their disk cache.

numba compiles a cached kernel again when the kernel's own file changes, but not when a
kernel it calls, in another file, does: a cache kept across versions would run stale code
(and read arrays with the layout of another version). So the cache lives in a folder named
after a hash of every module of this package, unless NUMBA_CACHE_DIR says otherwise; the
folders of other versions unused for 30 days are removed (`prune_stale_caches`).
Import this module before any kernel is defined.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path

import numba

_PACKAGE = Path(__file__).resolve().parent


def kernel_sources_hash() -> str:
    """A short hash of the source of every module of `synthesis.synth` (the kernels')."""
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(_PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


# Another version's cache unused this long is removed when this one starts: every
# version compiles into its own folder (about 11 MB), and upgrades would pile them up.
STALE_CACHE_S = 30 * 24 * 3600.0
_USED = ".last-used"


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "linkwright" / f"numba-{kernel_sources_hash()}"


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


if "NUMBA_CACHE_DIR" not in os.environ:
    _CACHE = _cache_dir()  # hashes every source file: once
    numba.config.CACHE_DIR = str(_CACHE)  # type: ignore[attr-defined]
    prune_stale_caches(_CACHE)

# nogil: the batches are split over threads (`synthesis.synth.threads`), one per core.
jit = numba.njit(cache=True, nogil=True)
# The functions of the inner loops (a field lookup, a polygon test, a kinematic step, the
# fit of one piece of E_rigid and its checks) allocate nothing and are compiled without
# numba's reference counting: with it, every call that passes arrays (or a tuple of them,
# like `Scene`) pays two atomic operations per array, ten times the cost of a field lookup.
# They take their scratch arrays from the caller.
leaf = numba.njit(cache=True, nogil=True, _nrt=False)  # type: ignore[call-overload]
