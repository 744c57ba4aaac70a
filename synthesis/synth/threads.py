"""Batches of candidates split over threads: the kernels are compiled without the GIL
(``nogil``), so each thread runs its chunk on its own core, and every candidate's result is
its own whatever the number of threads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

# Candidates per chunk: small enough that cores stay busy to the end of a batch (candidates
# differ a lot in cost: most fail early, survivors are swept), large enough that the call
# overhead of a chunk (about 15 microseconds) is nothing.
CHUNK = 64

# One pool per thread count, kept for the process: starting threads for every batch cost
# more than some batches (a particle filter round is a few milliseconds).
_POOLS: dict[int, ThreadPoolExecutor] = {}
_LOCK = threading.Lock()
# The code of every ``work`` run so far: a call site's first batch compiles its kernels.
_RUN: set[object] = set()


def _pool(jobs: int) -> ThreadPoolExecutor:
    with _LOCK:
        if jobs not in _POOLS:
            _POOLS[jobs] = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="synth")
        return _POOLS[jobs]


def run_chunks(work: Callable[[int, int], object], n: int, jobs: int, chunk: int = CHUNK) -> None:
    """Call ``work(lo, hi)`` over ``[0, n)`` in chunks, on ``jobs`` threads."""
    if jobs > 1:
        # At least four chunks a thread: a particle filter's round of 100 in chunks of 64
        # would leave one thread 64 and the other 36.
        chunk = max(1, min(chunk, -(-n // (4 * jobs))))
    bounds = [(lo, min(lo + chunk, n)) for lo in range(0, n, chunk)]
    if jobs <= 1 or len(bounds) <= 1:
        for lo, hi in bounds:
            work(lo, hi)
        return
    code = getattr(work, "__code__", None)
    with _LOCK:
        first = code not in _RUN
        _RUN.add(code)
    if first:
        # The first batch through a call site runs its first chunk here, alone: on a
        # machine's first run that compiles the kernels in this thread, where a Ctrl-C
        # stops the compiler, instead of in a worker that the process must wait for.
        work(*bounds[0])
        bounds = bounds[1:]
    futures = [_pool(jobs).submit(work, lo, hi) for lo, hi in bounds]
    try:
        for future in futures:
            future.result()
    except BaseException:
        # Ctrl-C (or a failed chunk): the chunks not yet started are dropped, so that the
        # workers are idle within a chunk's time and the process can exit.
        for future in futures:
            future.cancel()
        raise
