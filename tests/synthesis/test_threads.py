"""`synthesis.synth.threads.run_chunks`: every candidate of a batch is worked on exactly
once, whatever the number of threads, and a chunk's failure reaches the caller."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from linkwright.synthesis.synth.threads import run_chunks


@pytest.mark.parametrize("jobs", [1, 2, 3])
@pytest.mark.parametrize(("n", "chunk"), [(0, 64), (1, 64), (100, 64), (2048, 64), (61, 8)])
def test_every_index_is_worked_on_exactly_once(jobs: int, n: int, chunk: int) -> None:
    """The chunks that the calling thread and its helpers take from one list tile
    ``[0, n)`` without a gap or an overlap; each chunk has at most ``chunk`` indices."""
    visits = np.zeros(n, dtype=np.int64)
    spans: list[tuple[int, int]] = []
    lock = threading.Lock()

    def work(lo: int, hi: int) -> None:
        with lock:
            spans.append((lo, hi))
        visits[lo:hi] += 1

    run_chunks(work, n, jobs, chunk)
    assert np.all(visits == 1)
    assert all(0 < hi - lo <= chunk for lo, hi in spans)


def test_a_failed_chunk_reaches_the_caller_and_the_pool_serves_the_next_batch() -> None:
    """A chunk that raises, on the calling thread or on a helper, raises out of
    `run_chunks`; the next batch on the same pool is worked on whole."""

    def work(lo: int, hi: int) -> None:
        if lo == 40:
            raise ValueError(f"chunk at {lo}")

    visits = np.zeros(400, dtype=np.int64)

    def count(lo: int, hi: int) -> None:
        visits[lo:hi] += 1

    for rounds in range(1, 6):
        with pytest.raises(ValueError, match="chunk at 40"):
            run_chunks(work, 400, 2, 8)
        run_chunks(count, 400, 2, 8)
        assert np.all(visits == rounds)
