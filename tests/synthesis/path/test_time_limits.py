"""``--time-limit`` holds for the whole command: ``linkwright path`` run as a user runs it
ends within T + 1 s of its start at any ``--jobs``, the start-up, the explanation of an
unmet task and the writing included; a worker past the portfolio's deadline is stopped."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from linkwright.synthesis.path.portfolio import _GRACE_S, _KILL_AFTER_S, run_portfolio

EXAMPLES = Path(__file__).parents[3] / "examples"
GRIPPER = EXAMPLES / "gripper" / "curve.json"
DROP = EXAMPLES / "curves" / "drop.svg"

# Alone: each test times whole commands against each other, and the suite's own load
# between two of them is noise the bound need not carry.
pytestmark = [pytest.mark.slow, pytest.mark.alone]


def _run(argv: list[str], prelude: str = "") -> tuple[float, subprocess.CompletedProcess[str]]:
    """``python -m linkwright ARGV`` (after ``prelude``, Python run first in the same
    process) and its wall time from before the process starts to its exit."""
    run = ["-m", "linkwright"]
    if prelude:
        run = ["-c", f"{prelude}; import sys; from linkwright.cli import main; sys.exit(main())"]
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, *run, *argv], capture_output=True, text=True, timeout=300
    )
    return time.monotonic() - t0, done


def _bound_s(argv: list[str], limit: float, prelude: str = "") -> tuple[float, float]:
    """The wall time the command ``argv`` with ``--time-limit limit`` may take, and the
    time of its work that no limit can cut.

    That work (the interpreter's start, imports, one quick round, writing the folder) is
    the same command run now with the least limit, 0.1 s: 2.5-3 s on 2 idle cores, 14 s at
    load 9, where it alone is longer than the limit. The bound is T + 1 s, or that work +
    1 s where it is longer, and three tenths more for a load that changes between the
    two runs (a fifth was exceeded once, by 0.2 s, with two CPU-bound processes beside).
    Before the limit bounded the whole command, a 3 s limit ended 2.5-6 s past it on 2
    idle cores, over this bound there (at most 4.9 s past it)."""
    elsewhere = list(argv)
    elsewhere[argv.index("-o") + 1] += "-fixed"
    fixed, done = _run([*elsewhere, "--time-limit", "0.1"], prelude)
    assert done.returncode in (0, 1), done.stderr
    return 1.3 * max(limit, fixed) + 1.0, fixed


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize(
    ("curve", "options"),
    [(GRIPPER, []), (DROP, ["--threshold", "0.01"])],
    ids=["gripper", "drawn"],
)
def test_the_path_command_ends_within_its_time_limit(
    tmp_path: Path, curve: Path, options: list[str], jobs: int
) -> None:
    """The gripper (a task of targets alone: when it is not met in time, the explanation
    too) and a drawn curve whose threshold cannot be met, so each runs to its limit."""
    limit = 3.0
    out = tmp_path / "out"
    argv = ["path", str(curve), "-o", str(out), "--jobs", str(jobs), *options]
    bound, fixed = _bound_s(argv, limit)
    took, done = _run([*argv, "--time-limit", f"{limit:g}"])
    assert done.returncode in (0, 1), done.stderr
    assert (out / "fourbar.json").is_file() and (out / "fourbar.png").is_file()
    assert took <= bound, (took, fixed, done.stdout, done.stderr)


def test_the_time_limit_counts_from_the_start_of_the_process(tmp_path: Path) -> None:
    """Two seconds spent before the command line is read (as a slow start-up would) come
    out of the limit, not on top of it."""
    limit = 5.0
    argv = ["path", str(DROP), "-o", str(tmp_path / "out"), "--threshold", "0.01", "--jobs", "1"]
    prelude = "import time; time.sleep(2)"
    bound, fixed = _bound_s(argv, limit, prelude)
    took, done = _run([*argv, "--time-limit", f"{limit:g}"], prelude)
    assert done.returncode == 1, done.stderr
    assert took <= bound, (took, fixed, done.stderr)


def test_an_infeasible_task_is_explained_within_the_time_limit(tmp_path: Path) -> None:
    """The gripper with 5-15 mm links: SCIP's proof of what cannot be met is made inside
    the limit (it had as long again as the limit after it before)."""
    limit = 3.0
    argv = ["path", str(GRIPPER), "-o", str(tmp_path / "out"), "--link-mm", "5,15", "--jobs", "2"]
    bound, fixed = _bound_s(argv, limit)
    took, done = _run([*argv, "--time-limit", f"{limit:g}"])
    assert done.returncode == 1, done.stderr
    # What the search found in its time (on a loaded machine, it may find no crank-rocker
    # in the bounds at all): the best four-bar's misses, or that none turns its crank.
    assert (
        "the task is not met" in done.stderr or "no four-bar that turns its crank" in done.stderr
    ), done.stderr
    # Either SCIP's word on it, or that there was no time left to ask (a loaded machine).
    assert "SCIP proved" in done.stderr or "no time was left" in done.stderr, done.stderr
    assert took <= bound, (took, fixed, done.stderr)


def _overrun(time_limit_s: float, ignore_sigterm: bool) -> None:
    """A portfolio task that keeps running long past its time limit."""
    if ignore_sigterm:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    time.sleep(60.0)


@pytest.mark.parametrize("ignore_sigterm", [False, True], ids=["sigterm", "sigkill"])
def test_a_worker_past_the_deadline_is_stopped(ignore_sigterm: bool) -> None:
    """A task that ignores its time limit (and SIGTERM) is killed at the deadline plus the
    grace: run_portfolio returns by then and leaves no process behind."""
    import multiprocessing as mp

    tasks: list[tuple[Any, dict[str, Any]]] = [
        (_overrun, {"ignore_sigterm": ignore_sigterm}) for _ in range(2)
    ]
    results: list[int] = []

    def on_result(index: int, result: Any) -> bool:
        results.append(index)
        return False

    t0 = time.monotonic()
    run_portfolio(tasks, 2, t0 + 0.5, on_result)
    took = time.monotonic() - t0
    assert results == []
    # The deadline, the grace, SIGTERM's wait and SIGKILL's reaping; 0.5 s for a loaded
    # machine's scheduling.
    assert took <= 0.5 + _GRACE_S + 2 * _KILL_AFTER_S + 0.5, took
    assert mp.active_children() == []
