"""Batches of candidates split over threads: the kernels are compiled without the GIL
(``nogil``), so each thread runs its chunk on its own core, and every candidate's result is
its own whatever the number of threads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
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


def _pool(workers: int) -> ThreadPoolExecutor:
    with _LOCK:
        if workers not in _POOLS:
            _POOLS[workers] = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="synth")
        return _POOLS[workers]


def _drain(work: Callable[[int, int], object], chunks: Iterator[tuple[int, int]]) -> None:
    """Run ``work`` on chunks taken from ``chunks`` until none is left. Threads draining the
    same iterator share it out: taking the next item holds the GIL, so each chunk is run
    by exactly one of them."""
    try:
        for lo, hi in chunks:
            work(lo, hi)
    except BaseException:
        # A failed chunk (or Ctrl-C on the calling thread) ends the batch: the chunks not yet
        # started are dropped, so that the other threads are idle within a chunk's time.
        for _ in chunks:
            pass
        raise


def run_chunks(work: Callable[[int, int], object], n: int, jobs: int, chunk: int = CHUNK) -> None:
    """Call ``work(lo, hi)`` over ``[0, n)`` in chunks, on ``jobs`` threads: the calling
    thread and ``jobs - 1`` of the pool's, each taking the next chunk as it finishes one."""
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
    # One task a helper thread for the whole batch, not a future a chunk: a batch of a
    # particle filter's round is a few milliseconds, and a future's set-up, hand-over and
    # wake-up, on the calling thread that holds the GIL, were a tenth of a multi-body run.
    chunks = iter(bounds)
    helpers = [_pool(jobs - 1).submit(_drain, work, chunks) for _ in range(jobs - 1)]
    try:
        _drain(work, chunks)
        for helper in helpers:
            helper.result()
    except BaseException:
        # Ctrl-C while waiting for a helper: as in `_drain`, nothing more is started.
        for _ in chunks:
            pass
        raise
