"""The path portfolio on threads of one process (`run_portfolio(..., threads=True)`), as it
runs inside a Dask worker: SCIP solves there without the GIL, a solve that must stop is
interrupted as a process would be killed, and a daemonic process, which may not fork, runs
its portfolio so by itself."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from linkwright.synthesis.path.curve import Curve, Frame, load_curve
from linkwright.synthesis.path.portfolio import (
    _GRACE_S,
    _KILL_AFTER_S,
    PathSettings,
    run_portfolio,
    synthesize,
)
from linkwright.synthesis.path.sampling import feature_samples
from linkwright.synthesis.path.scip_model import GlobalResult, solve_global

KIDNEY = Path(__file__).parents[3] / "examples" / "curves" / "kidney.json"

pytestmark = pytest.mark.slow


def _kidney_model() -> dict[str, Any]:
    """One of the portfolio's SCIP models of the kidney curve (5 sample points, left)."""
    curve = load_curve(KIDNEY)
    norm = Frame.for_curve(curve).to_normalised(curve.points).reshape(-1, 2)
    area = abs(Curve(norm).signed_area())
    return {"targets": feature_samples(norm, 5), "configuration": "left", "area": area}


def _long_solve(time_limit_s: float, **model: Any) -> GlobalResult:
    """A SCIP task that ignores its share of the time: 60 s, unless it is interrupted."""
    return solve_global(**model, time_limit_s=60.0)


def _quick(time_limit_s: float, wait_s: float) -> str:
    time.sleep(wait_s)
    return "quick"


def _portfolio_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("portfolio-")]


def _threads_end_within(seconds: float) -> float:
    t0 = time.monotonic()
    while _portfolio_threads() and time.monotonic() - t0 < seconds:
        time.sleep(0.01)
    assert not _portfolio_threads(), "a portfolio thread's SCIP solve was not interrupted"
    return time.monotonic() - t0


def test_a_solve_is_interrupted_when_another_task_stops_the_portfolio() -> None:
    """The quick task's answer stops the portfolio after 1 s: the SCIP solve beside it,
    60 s long, ends at SCIP's next check instead of running on behind the answer."""
    got: list[Any] = []
    tasks: list[tuple[Any, dict[str, Any]]] = [
        (_long_solve, _kidney_model()),
        (_quick, {"wait_s": 1.0}),
    ]
    t0 = time.monotonic()
    run_portfolio(tasks, 2, t0 + 120.0, lambda i, r: got.append((i, r)) or True, threads=True)
    assert got == [(1, "quick")]
    assert time.monotonic() - t0 < 30.0  # not the solve's 60 s
    # SCIP took 0.06 s to stop on 2 idle cores; anything under its 60 s shows the interrupt,
    # 20 s is a loaded machine's margin.
    _threads_end_within(20.0)


@pytest.mark.alone  # times run_portfolio's return against its deadline
def test_a_thread_past_the_deadline_is_interrupted_and_the_portfolio_returns_on_time() -> None:
    tasks: list[tuple[Any, dict[str, Any]]] = [(_long_solve, _kidney_model()) for _ in range(2)]
    results: list[int] = []
    t0 = time.monotonic()
    run_portfolio(tasks, 2, t0 + 1.0, lambda i, r: results.append(i) or False, threads=True)
    took = time.monotonic() - t0
    assert results == []
    # The deadline, the grace, the interrupt's tries; 0.5 s for a loaded machine.
    assert took <= 1.0 + _GRACE_S + _KILL_AFTER_S + 0.5, took
    _threads_end_within(20.0)


def test_on_threads_every_scip_model_runs_as_in_processes() -> None:
    """The portfolio's six models (3 sample numbers x left/right) all run and report on
    threads, as in processes, and no thread is left behind."""
    curve = load_curve(KIDNEY)
    for threads in (False, True):
        settings = PathSettings("global", 4.0, 0.01, 2, 0, threads=threads)
        fb = synthesize(curve, settings).fourbar
        assert fb.scip is not None, threads
        ran = sorted((m["n_points"], m["configuration"]) for m in fb.scip["models"])
        assert ran == [(n, c) for n in (4, 5, 6) for c in ("left", "right")], (threads, ran)
    assert _portfolio_threads() == []


def _synthesize_in_a_daemon(out: Any) -> None:
    fb = synthesize(load_curve(KIDNEY), PathSettings("global", 3.0, 100.0, 2, 0)).fourbar
    out.put(None if fb.scip is None else len(fb.scip["models"]))


def test_a_daemonic_process_runs_its_portfolio_on_threads() -> None:
    """A daemonic process may not have children (multiprocessing refuses): the portfolio
    runs on its threads there, SCIP's models included, without being asked to."""
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    proc = ctx.Process(target=_synthesize_in_a_daemon, args=(out,), daemon=True)
    proc.start()
    try:
        models = out.get(timeout=300)
    finally:
        proc.join(timeout=60)
    assert proc.exitcode == 0
    assert models is not None and models >= 1
