"""The solving flow of the paper's Sec. 4.5 and Fig. 11, with the local stage of issue 8.

`synthesize` normalises the curve, then per ``method``: ``local`` (batched
multistart LM only), ``global`` (the SCIP portfolio: sample numbers x left/right
configurations in parallel processes), ``ga`` (the same portfolio with Cabrera
et al.'s GA as the solver) or ``auto`` (local first; if it misses the threshold,
the SCIP portfolio warm-started from it, its answers polished by the local
stage). Every answer is scored by Q on the dense curve; the first under the
threshold stops the rest. In ``auto`` and ``local``, on a curve, the last tenth of the
time goes to the minimax polish (`synthesis.path.minimax`) of the best few answers.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.constraints import Merit, Scorer, report
from linkwright.synthesis.path.curve import Curve, Frame, resample_closed
from linkwright.synthesis.path.fourbar import SECURITY, FourBar, transform_params
from linkwright.synthesis.path.ga import GASettings, run_ga
from linkwright.synthesis.path.local import LocalResult, LocalSettings, local_search
from linkwright.synthesis.path.metric import DENSE_POINTS
from linkwright.synthesis.path.minimax import minimax_polish
from linkwright.synthesis.path.options import COUPLERS, METHODS
from linkwright.synthesis.path.sampling import feature_samples
from linkwright.synthesis.path.scip_model import (
    CONFIGURATIONS,
    E_UPPER,
    Configuration,
    release_thread,
    solve_global,
    stop_thread,
)
from linkwright.synthesis.path.task import Task

# The paper's best sample numbers with the area constraint (Table 4) and for the GA (Sec. 5.2).
SCIP_SAMPLE_NUMBERS = (4, 5, 6)
GA_SAMPLE_NUMBERS = (6, 7, 8)
# In auto, the local stage may use this share of the time before the global stage starts;
# for the general coupler more, since the global stage is collinear: on the 24 drawn curves
# at 5 s (benchmarks/path.py --drawn) it gave none of the general runs' answers, and the
# general median Q was 3.73 % with 0.9 of the time for the local stage against 3.94 % with 0.5.
LOCAL_SHARE = 0.5
LOCAL_SHARE_GENERAL = 0.9
# In auto, for a task of targets alone, the local stage's time [s] before the global stage;
# the CPU time [s] each SCIP run should have, and at most how many seeds each model is run
# with, as many as fit in the time left. A run's work to its first answer is fixed by its
# seed: on the gripper, in SCIP's CPU clock, 0.44-1.52 s (median 0.77 s) for the 16 of 68
# runs that found one within 2 s (benchmarks/RESULTS.md); at 0.8 s a run, counted from the
# process's start, most of those were cut off just short of their answer.
TARGETS_LOCAL_S = 1.0
TARGETS_MODEL_S = 1.6
TARGETS_RESTARTS = 64
# Before those runs, each model once without LP relaxations (`solve_global`'s ``lp``), this
# CPU time [s] each: on the gripper, (left, +1) found an exact answer in 0.05-0.13 s so for
# all 18 seeds tried, where with LPs 8 of 17 found one within 2 s.
TARGETS_NO_LP_S = 0.5
# That time is the CPU a run needs: on a loaded machine a thread gets a share of a core, and
# the runs get that much more wall time each, and fewer of them. The share is this thread's
# CPU time over the wall time of the local stage, which runs on it alone, taken as 1 when
# that stage was shorter than CPU_SHARE_MIN_S, and never less than CPU_SHARE_FLOOR.
CPU_SHARE_MIN_S = 0.2
CPU_SHARE_FLOOR = 0.1
# In auto and local, on a curve, the end of the run is kept for the minimax polish
# (`synthesis.path.minimax`) of the best four-bars found: this share of the time, at most
# POLISH_MAX_S [s]; POOL of the best distinct four-bars offered are kept for it.
POLISH_SHARE = 0.1
POLISH_MAX_S = 2.0
POOL = 4
# A worker's time limit ends this long before its share of the time [s], to leave it time to
# report; one still running this long after the portfolio's deadline is stopped (SCIP
# overshoots its limit a little), by SIGTERM and, this long after, SIGKILL (a thread: by
# SCIP's interrupt, tried for that long).
_REPORT_S = 0.1
_GRACE_S = 0.2
_KILL_AFTER_S = 0.2


@dataclass(frozen=True, slots=True)
class PathSettings:
    """method: one of `METHODS`; time_limit_s: wall time of the run; threshold_q [%]: Q that
    stops the search; jobs: processes (or threads) for the portfolio; security: Grashof s
    (normalised); coupler: one of `COUPLERS`; threads: the portfolio on threads of this
    process instead of child processes (inside a Dask worker: `run_portfolio`). The local
    stage searches the general coupler (``auto``: both kinds, half its time each), and so
    does the GA (``auto``: general); the global
    model (SCIP) stays collinear, warm-started from the best collinear answer, and in
    ``auto`` the local stage's LM, general unless the coupler is collinear, polishes its
    answer."""

    method: str = "auto"
    time_limit_s: float = 30.0
    threshold_q: float = 5.0
    jobs: int = 1
    seed: int = 0
    security: float = SECURITY
    coupler: str = "collinear"
    threads: bool = False


@dataclass(frozen=True)
class Attempt:
    """One solver run of the portfolio: what it was and what its answer scored."""

    stage: str
    n_points: int
    configuration: str
    q: float
    time_s: float
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PathResult:
    """The best four-bar (mm, world frame; Q, time, method, stage filled in) and every attempt."""

    fourbar: FourBar
    attempts: tuple[Attempt, ...]
    met_threshold: bool
    samples: dict[int, FloatArray]  # sample points used, per sample number (mm)


@dataclass
class _Best:
    """The best four-bar so far by merit (violation of the task, then Q or, for targets
    only, the worst error relative to tolerance)."""

    params: FloatArray | None = None
    branch: int = 1
    merit: Merit = (math.inf, math.inf)
    stage: str = ""
    scip: dict[str, Any] | None = None
    bound: dict[str, Any] | None = None
    on_better: Callable[[float, str], None] | None = None
    # The best POOL distinct four-bars offered, best first: (merit, stage, params, branch).
    pool: list[tuple[Merit, str, FloatArray, int]] = field(default_factory=list)

    @property
    def q(self) -> float:
        return self.merit[1]

    def offer(self, params: FloatArray, branch: int, merit: Merit, stage: str) -> None:
        if not math.isinf(merit[0]) and not any(
            b == branch and p.shape == params.shape and np.allclose(p, params, rtol=0.0, atol=1e-9)
            for _, _, p, b in self.pool
        ):
            self.pool.append((merit, stage, params.copy(), branch))
            self.pool.sort(key=lambda entry: entry[0])
            del self.pool[POOL:]
        if merit < self.merit:
            self.params, self.branch, self.merit, self.stage = params.copy(), branch, merit, stage
            if self.on_better is not None:
                self.on_better(merit[1], stage)


def proven_bound(records: list[dict[str, Any]]) -> dict[str, Any] | None:
    """What SCIP proved about the sampled-points model, for the sample number where it
    proved most: the best error e it found and the lower bound on e it proved.

    The left and right configurations of one sample number together cover every
    four-bar of that model (constraints (1) and (2) of the paper), so the smaller of their
    two dual bounds bounds the model's optimum, and the smaller of their two errors is a
    four-bar that reaches it. The bound is on the model's e (squared distances at the
    sample points, with its area band, Grashof margin and parameter box), not on Q.
    None when no sample number has both configurations solved to a four-bar.
    """
    best: dict[str, Any] | None = None
    directions = {r.get("direction", 1) for r in records}
    every = {(c, d) for c in CONFIGURATIONS for d in directions}
    for n in sorted({r["n_points"] for r in records}):
        models = [r for r in records if r["n_points"] == n]
        if {(r["configuration"], r.get("direction", 1)) for r in models} != every:
            continue
        found = [r["e"] for r in models if r["e"] is not None]
        if not found:
            continue
        e_found = max(0.0, min(found))  # SCIP may report -1e-8 for an exact fit
        e_lower = max(0.0, min(float(r["bound_e"]) for r in models))
        gap = 0.0 if e_found <= 0.0 else max(0.0, (e_found - e_lower) / e_found)
        entry = {
            "n_points": n,
            "coupler": "collinear",  # the portfolio's global model (see `synthesize`)
            "e_found": e_found,
            "e_lower": e_lower,
            "gap_percent": 100.0 * gap,
            "optimal": all(r["status"] == "optimal" for r in models),
            "of": f"the collinear sampled-points model's error e (not Q): squared distances at "
            f"the {n} sample points in the normalised frame, its area band and Grashof margin "
            "included"
            if n
            else "the collinear model's error e for the task's targets: the worst squared "
            "error over squared tolerance, the task's constraints and Grashof margin included",
        }
        if best is None or entry["gap_percent"] < best["gap_percent"]:
            best = entry
    return best


def _run_task(
    out: Any, index: int, fn: Callable[..., Any], kwargs: dict[str, Any], until: float
) -> None:
    # The parent handles Ctrl-C and ends its workers with SIGTERM: a worker ignores a
    # Ctrl-C of its own (a terminal sends it to the whole process group) and dies at
    # once on SIGTERM, also inside SCIP, without a Python handler's traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _report(out, index, fn, kwargs, until)


def _report(
    out: Any, index: int, fn: Callable[..., Any], kwargs: dict[str, Any], until: float
) -> None:
    # The time limit counts from here: a loaded machine may take a while to start a process.
    time_limit_s = max(0.05, until - time.monotonic() - _REPORT_S)
    try:
        out.put((index, fn(**kwargs, time_limit_s=time_limit_s), None))
    except Exception as exc:  # reported to the parent, which carries on with the rest
        out.put((index, None, repr(exc)))


def _run_task_thread(
    out: Any, index: int, fn: Callable[..., Any], kwargs: dict[str, Any], until: float
) -> None:
    try:
        _report(out, index, fn, kwargs, until)
    finally:
        release_thread(threading.get_ident())


class _Processes:
    """The portfolio's tasks in child processes, ended by a signal when they must stop."""

    def __init__(self) -> None:
        fork = "fork" in mp.get_all_start_methods()
        self.ctx = mp.get_context("fork") if fork else mp.get_context()
        self.out = self.ctx.Queue()

    def start(
        self, index: int, fn: Callable[..., Any], kwargs: dict[str, Any], until: float
    ) -> Any:
        proc = self.ctx.Process(
            target=_run_task, args=(self.out, index, fn, kwargs, until), daemon=True
        )
        proc.start()
        return proc

    def lost(self, proc: Any) -> bool:
        """Died without reporting (killed, out of memory)."""
        return not proc.is_alive() and proc.exitcode not in (0, None)

    def stop(self, procs: list[Any]) -> None:
        stop_processes(procs)


class _Threads:
    """The portfolio's tasks on threads of this process: SCIP solves without the GIL
    (`solve_global`), so each thread has a core, and one that must stop is interrupted
    (`stop_thread`); a task that cannot be interrupted (the GA) runs to its own limit, its
    answer dropped."""

    def __init__(self) -> None:
        self.out: queue.Queue[Any] = queue.Queue()

    def start(
        self, index: int, fn: Callable[..., Any], kwargs: dict[str, Any], until: float
    ) -> threading.Thread:
        thread = threading.Thread(
            target=_run_task_thread,
            args=(self.out, index, fn, kwargs, until),
            name=f"portfolio-{index}",
            daemon=True,
        )
        thread.start()
        return thread

    def lost(self, thread: threading.Thread) -> bool:
        return False  # a thread always reports (`_report`)

    def stop(self, threads: list[threading.Thread]) -> None:
        left = [t for t in threads if t.is_alive()]
        until = time.monotonic() + _KILL_AFTER_S
        while left:
            left = [t for t in left if t.ident is not None and not stop_thread(t.ident)]
            if not left or time.monotonic() > until:
                break
            time.sleep(0.01)


def may_fork() -> bool:
    """Whether this process may start the portfolio's processes: a daemonic one (a worker
    of a Dask cluster started by `dask worker`, a multiprocessing pool's) may not."""
    return not mp.current_process().daemon


def on_threads(threads: bool) -> bool:
    """Whether `run_portfolio` runs its tasks on threads: when asked (``threads``), and
    where this process may not fork."""
    return threads or not may_fork()


def run_portfolio(
    tasks: list[tuple[Callable[..., Any], dict[str, Any]]],
    jobs: int,
    deadline: float,
    on_result: Callable[[int, Any], bool],
    threads: bool = False,
) -> None:
    """Run ``tasks``, ``jobs`` at a time, in processes (``threads``: on threads of this
    process, as also where this process may not fork), until all finish, ``on_result``
    says stop or ``deadline`` (time.monotonic) has passed.

    Each task's ``time_limit_s`` is its share of the time left at its launch (time left /
    waves still to run), counted from its start. ``on_result(index, result)`` returns True
    to stop. At the end every task still running is stopped, and so is any task still
    running `_GRACE_S` after ``deadline``, its answer lost.
    """
    runner: _Processes | _Threads = _Threads() if on_threads(threads) else _Processes()
    pending = list(range(len(tasks)))
    running: dict[int, Any] = {}
    reported: list[Any] = []  # processes that sent their answer, perhaps not yet ended
    stop = False
    try:
        while (pending or running) and not stop:
            while pending and len(running) < jobs:
                left = deadline - time.monotonic()
                if left <= 0.05:
                    pending.clear()
                    break
                i = pending.pop(0)
                waves = math.ceil((len(pending) + 1) / jobs)
                fn, kwargs = tasks[i]
                running[i] = runner.start(i, fn, kwargs, time.monotonic() + left / waves)
            wait = deadline + _GRACE_S - time.monotonic()
            if not running or wait <= 0.0:
                break
            try:
                index, result, error = runner.out.get(timeout=min(0.2, wait))
            except queue.Empty:
                for i, task in list(running.items()):
                    if runner.lost(task):
                        running.pop(i)
                continue
            if index in running:
                reported.append(running.pop(index))
            if error is None and on_result(index, result):
                stop = True
    finally:
        runner.stop([*running.values(), *reported])


def stop_processes(procs: list[Any]) -> None:
    """End ``procs`` (multiprocessing processes) now: SIGTERM, then SIGKILL for any still
    alive `_KILL_AFTER_S` later, and reap them."""
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    until = time.monotonic() + _KILL_AFTER_S
    for proc in procs:
        proc.join(timeout=max(0.0, until - time.monotonic()))
    for proc in procs:
        if proc.is_alive():
            proc.kill()
            proc.join(timeout=_KILL_AFTER_S)


def synthesize(
    curve: Curve,
    settings: PathSettings = PathSettings(),
    on_better: Callable[[float, str], None] | None = None,
    deadline: float | None = None,
) -> PathResult:
    """A four-bar whose coupler curve matches ``curve``, by ``settings.method``.

    With a task (``curve.task``) its constraints are the global model's constraints and
    the local stage's penalties; four-bars rank by (violation, Q), and the answer's
    ``task`` record gives each constraint's slack. When no four-bar found meets the task,
    SCIP is asked which constraints cannot be met together (`explain_infeasible`), in
    `EXPLAIN_SHARE` of the time kept for it.

    ``on_better(q, stage)`` is called each time the best Q [%] so far improves (for a task
    of targets only, the worst error relative to tolerance). ``deadline`` (time.monotonic):
    when the answer is due, the explanation included; by default ``settings.time_limit_s``
    from now. A command passes the time its own limit leaves, counted from its start.
    """
    if settings.method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {settings.method!r}")
    if settings.coupler not in COUPLERS:
        raise ValueError(f"coupler must be one of {', '.join(COUPLERS)}, got {settings.coupler!r}")
    if curve.task is not None and settings.method == "ga":
        raise ValueError("the GA takes no task constraints: use method auto, local or global")
    start = time.monotonic()
    end = start + settings.time_limit_s if deadline is None else deadline
    limit = max(0.0, end - start)
    polish_s = 0.0
    if curve.traced and settings.method in ("auto", "local"):
        polish_s = min(POLISH_MAX_S, POLISH_SHARE * limit)
    # With a task, the end of the time is kept for SCIP to say what cannot be met, unless
    # the local stage meets the task (the answer then meets it too).
    explain_s = 0.0 if curve.task is None else min(EXPLAIN_TOTAL_S, EXPLAIN_SHARE * limit)
    # The search stages' end; the polish has the time after it, then the explanation.
    search_end = end - polish_s - explain_s
    frame = Frame.for_curve(curve)
    norm = frame.to_normalised(curve.points).reshape(-1, 2)
    task = None if curve.task is None else curve.task.scaled(frame.offset, frame.scale)
    traced = curve.traced
    dense = resample_closed(norm, DENSE_POINTS) if traced else None
    area = abs(Curve(norm).signed_area()) if traced else None
    scorer = Scorer(dense, task)
    best = _Best(on_better=on_better)
    attempts: list[Attempt] = []
    threshold = settings.threshold_q
    if not traced:
        sample_numbers: tuple[int, ...] = (0,)
    elif settings.method == "ga":
        sample_numbers = GA_SAMPLE_NUMBERS
    else:
        sample_numbers = SCIP_SAMPLE_NUMBERS
    samples = {n: feature_samples(norm, n) if n else np.zeros((0, 2)) for n in sample_numbers}
    general = settings.coupler != "collinear"
    local_settings = LocalSettings(seed=settings.seed, security=settings.security, general=general)
    # The best collinear answer so far: the only kind the global model can start from.
    collinear: tuple[FloatArray, int] | None = None
    # The local stage's wall time and this thread's CPU time in it (`cpu_share`).
    local_wall = local_cpu = 0.0

    def done() -> bool:
        return scorer.met(best.merit, threshold)

    def explain() -> dict[str, Any]:
        """What SCIP proves of the task's constraints that cannot be met, by ``end``."""
        assert curve.task is not None
        sampled = samples[min(sample_numbers)]
        return explain_in_time(
            sampled, area, task, curve.task, settings.security, end, settings.threads
        )

    if settings.method in ("local", "auto"):
        part = LOCAL_SHARE_GENERAL if settings.coupler == "general" else LOCAL_SHARE
        budget = (search_end - start) * (1.0 if settings.method == "local" else part)
        if settings.method == "auto" and not traced:
            # Targets alone: the global model is small and exact (the paper's gripper took
            # 0.2 s), so the local stage only finds it a warm start.
            budget = min(budget, TARGETS_LOCAL_S)
        kinds = {"collinear": [False], "general": [True], "auto": [False, True]}[settings.coupler]
        for i, kind in enumerate(kinds):
            t0, c0 = time.monotonic(), time.thread_time()
            share = budget / len(kinds) if i < len(kinds) - 1 else start + budget - t0
            stage = "local (general)" if kind else "local"

            def round_better(found: LocalResult, stage: str = stage) -> None:
                best.offer(found.params, found.branch, found.merit, stage)

            try:
                res = local_search(
                    norm,
                    replace(local_settings, general=kind),
                    share,
                    threshold,
                    on_better=round_better,
                    task=task,
                )
            except NoSolutionError:
                if task is None:
                    raise
                continue  # a task's bounds left no crank-rocker: the global stage may tell
            finally:
                local_wall += time.monotonic() - t0
                local_cpu += time.thread_time() - c0
            best.offer(res.params, res.branch, res.merit, stage)
            if not kind:
                collinear = (res.params, res.branch)
            attempts.append(
                Attempt(
                    stage,
                    0,
                    "both",
                    res.q,
                    time.monotonic() - t0,
                    {
                        "rounds": res.rounds,
                        "starts_refined": res.evaluated,
                        "violation": res.violation,
                    },
                )
            )
            if done():
                break
        if explain_s and best.merit[0] == 0.0:
            search_end, explain_s = search_end + explain_s, 0.0

    if settings.method in ("global", "auto") and not done():
        # The global model stays collinear: the general one (scip_model, general=True) has
        # exact answers at these few sample points, since no area constraint holds for it,
        # and at 10 points SCIP found nothing better than Q 24 % in 5 s on a drawn bean.
        tasks: list[tuple[Callable[..., Any], dict[str, Any]]] = []
        keys: list[tuple[int, str, int, int, bool]] = []
        # Targets alone: few tiny models, whose time to a first answer is heavy-tailed,
        # so each is run again with other SCIP seeds, each run a short share of the time.
        variants = len(_variants(task))
        available = cpu_share(local_cpu, local_wall)
        left = search_end - time.monotonic()
        restarts = range(1 if traced else restart_count(left, settings.jobs, variants, available))

        def run_time(cpu_s: float) -> dict[str, Any]:
            """How long a run of a task of targets alone may take: ``cpu_s`` of CPU in a
            process of its own (measured by this thread's share of a core, before the
            workers ran, the runs got half of what was planned at load 5-11 on 2 cores), or,
            on threads, whose CPU SCIP cannot tell apart, that over the share."""
            if on_threads(settings.threads):
                return {"most_s": cpu_s / available}
            return {"most_s": cpu_s, "cpu_clock": True}

        if not traced:
            for configuration, direction in _variants(task):
                no_lp: dict[str, Any] = {
                    "targets": samples[0],
                    "configuration": configuration,
                    "area": None,
                    "security": settings.security,
                    "e_upper": 1.0,
                    "task": task,
                    "direction": direction,
                    "seed": settings.seed * TARGETS_RESTARTS,
                    "lp": False,
                    **run_time(TARGETS_NO_LP_S),
                }
                tasks.append((solve_global, no_lp))
                keys.append((0, configuration, direction, 0, False))
        for n, seed in ((n, seed) for seed in restarts for n in sample_numbers):
            for configuration, direction in _variants(task):
                kwargs: dict[str, Any] = {
                    "targets": samples[n],
                    "configuration": configuration,
                    "area": area,
                    "warm": collinear if seed == 0 else None,
                    "security": settings.security,
                    "task": task,
                    "direction": direction,
                    # --seed shifts SCIP's seeds too: another run, another luck.
                    "seed": seed + settings.seed * TARGETS_RESTARTS,
                }
                if seed % 2:  # restarts alternate the error bound: the task's own, 0.1
                    kwargs["e_upper"] = 1.0
                if not traced:
                    kwargs.update(run_time(TARGETS_MODEL_S))
                tasks.append((solve_global, kwargs))
                keys.append((n, configuration, direction, seed, True))
        scip_records: list[dict[str, Any]] = []

        def on_global(index: int, result: Any) -> bool:
            n, configuration, direction, seed, lp = keys[index]
            merit: Merit = (math.inf, math.inf)
            branch = 1
            if result.params is not None:
                merit, branch = scorer.best_branch(result.params)
            q = merit[1]
            record = {
                "n_points": n,
                "configuration": configuration,
                "status": result.status,
                "e": None if math.isinf(result.e) else result.e,
                "bound_e": result.bound,
                "warm_started": result.warm_started,
                "Q": None if math.isinf(q) or not traced else q,
                "time_s": result.time_s,
                # When the answer came, from the search's start [s] (as the four-bar's time_s).
                "at_s": time.monotonic() - start,
            }
            if task is not None:
                record["direction"] = direction
                record["seed"] = seed
                record["lp"] = lp
                record["violation"] = None if math.isinf(merit[0]) else merit[0]
            scip_records.append(record)
            attempts.append(Attempt("global", n, configuration, q, result.time_s, record))
            if result.params is not None:
                better = merit < best.merit
                best.offer(result.params, branch, merit, "global")
                if polish_on_arrival and better and merit[0] == 0.0 and not done():
                    # An answer that meets the task is polished now, while the other
                    # models run, rather than after every model's slice has run; only one
                    # better than the best so far, since the portfolio waits for the polish.
                    t0 = time.monotonic()
                    polish_global(result.params, branch, search_end - t0)
                    record["polish"] = {"met": done(), "time_s": time.monotonic() - t0}
            return done()

        def polish_global(params: FloatArray, branch: int, lm_s: float) -> None:
            """The local stage's LM (seeded, short: at most 2 s and ``lm_s``) from a global
            answer, the better four-bar offered as ``global+local``."""
            polished_from.append(params)
            polish = local_search(
                norm,
                replace(local_settings, starts=256, refine=16),
                min(lm_s, 2.0),
                threshold,
                params[None],
                [branch],
                task=task,
            )
            best.offer(polish.params, polish.branch, polish.merit, "global+local")

        # For a task of targets alone SCIP's answers that meet it are polished as they come
        # (the model's own bound on the worst error is the tolerance, the threshold's a
        # twentieth of it); on a curve the global answer is polished after the portfolio,
        # whose models all get their share of the time.
        polish_on_arrival = settings.method == "auto" and not traced
        polished_from: list[FloatArray] = []
        run_portfolio(tasks, max(1, settings.jobs), search_end, on_global, settings.threads)
        if scip_records:
            best.scip = {
                "models": scip_records,
                "models_planned": len(tasks),
                # The strongest claim SCIP made: the lowest e it proved optimal for a model.
                "best_bound_e": max(r["bound_e"] for r in scip_records),
                "e_units": "squared distance in the normalised frame (curve 4 units wide)"
                if traced
                else "squared error over squared tolerance, worst target",
                "scale_mm_per_unit": frame.scale,
                # The share of a core this thread had in the local stage (`cpu_share`).
                "cpu_share": round(available, 3),
            }
            # For targets alone the model's optimum is 0 when a four-bar meets every target
            # exactly, as one usually can (up to 9 points): a bound there says nothing.
            best.bound = proven_bound(scip_records) if traced else None
        # Polish the global answer with the local stage's LM (seeded, short): at least
        # 0.5 s, or, where the minimax polish follows, at least half its time, but never
        # into the time kept for the explanation.
        now = time.monotonic()
        shortest = 0.5 * polish_s if polish_s else 0.5
        lm_s = min(max(search_end - now, shortest), 2.0, end - explain_s - now)
        if (
            settings.method == "auto"
            and best.params is not None
            and best.stage == "global"
            and not any(np.array_equal(p, best.params) for p in polished_from)
            and lm_s > 0.05
        ):
            polish_global(best.params, best.branch, lm_s)

    if settings.method == "ga":
        assert dense is not None
        ga_tasks: list[tuple[Callable[..., Any], dict[str, Any]]] = []
        ga_keys: list[tuple[int, int]] = []
        for n in sample_numbers:
            for branch in (1, -1):
                ga_kwargs: dict[str, Any] = {
                    "targets": samples[n],
                    "branch": branch,
                    "dense": dense,
                    "threshold_q": threshold,
                    "settings": GASettings(
                        seed=settings.seed + 7 * n + (branch > 0), general=general
                    ),
                }
                ga_tasks.append((run_ga, ga_kwargs))
                ga_keys.append((n, branch))

        def on_ga(index: int, result: Any) -> bool:
            n, branch = ga_keys[index]
            attempts.append(
                Attempt(
                    "ga",
                    n,
                    "left" if branch < 0 else "right",
                    result.q,
                    0.0,
                    {"generations": result.generations},
                )
            )
            best.offer(result.params, result.branch, (0.0, result.q), "ga")
            return done()

        run_portfolio(ga_tasks, max(1, settings.jobs), search_end, on_ga, settings.threads)

    if best.params is None:
        # Nothing returned a four-bar at all (every model timed out empty): fall back
        # to a quick local answer so there is always a mechanism to show.
        # Past the end, still one round: there must be a mechanism to show.
        quick = max(0.0, min(1.0, end - explain_s - time.monotonic()))
        try:
            res = local_search(
                norm, replace(local_settings, starts=500, refine=32), quick, task=task
            )
        except NoSolutionError as exc:
            if task is None or curve.task is None:
                raise
            proof = explain()
            raise NoSolutionError(f"{exc}. {infeasibility_text(proof)}") from None
        best.offer(res.params, res.branch, res.merit, "local (fallback)")
    assert best.params is not None
    if polish_s and dense is not None and not done():
        t0 = time.monotonic()
        before = best.merit
        polish_end = end - (explain_s if best.merit[0] > 0.0 else 0.0)
        for merit, stage, params, branch in list(best.pool):
            if time.monotonic() >= polish_end:
                break
            polished = minimax_polish(
                params, branch, dense, scorer, polish_end,
                security=settings.security, task=task,
            )  # fmt: skip
            if polished.merit < merit:
                best.offer(polished.params, branch, polished.merit, f"{stage}+minimax")
        attempts.append(
            Attempt(
                "minimax", 0, "both", best.q, time.monotonic() - t0,
                {"Q_before": before[1], "pool": len(best.pool)},
            )
        )  # fmt: skip
    world = transform_params(best.params[None], frame.offset, frame.scale)[0]
    task_record = None
    if curve.task is not None:
        task_record = report(curve.task, world, best.branch)
        if not task_record["met"]:
            task_record["infeasible"] = explain()
    fourbar = FourBar.from_params(
        world,
        best.branch,
        Q=best.q if traced else math.nan,
        time_s=time.monotonic() - start,
        method=settings.method,
        stage=best.stage,
        scip=best.scip,
        bound=best.bound,
        task=task_record,
    )
    return PathResult(
        fourbar,
        tuple(attempts),
        (task_record is None or task_record["met"]) and (not traced or best.q < threshold),
        {n: frame.to_world(s) for n, s in samples.items()},
    )


def infeasibility_text(proof: dict[str, Any]) -> str:
    """What `explain_infeasible` found, in words."""
    if proof.get("skipped"):
        return (
            "no time was left to ask SCIP which of the constraints cannot be met together "
            "(a longer time limit leaves some)"
        )
    if proof.get("proven"):
        groups = proof["groups"]
        return (
            "SCIP proved that no crank-rocker of the model (its Grashof margin and parameter "
            f"box included) meets {' together with '.join(proof['what'])}; relax "
            + ("it" if len(groups) == 1 else "one of them")
        )
    return "SCIP proved no infeasibility in its time: a four-bar may exist that was missed"


def cpu_share(cpu_s: float, wall_s: float) -> float:
    """The share of a core a thread had: ``cpu_s`` of its CPU time in ``wall_s``, in
    [`CPU_SHARE_FLOOR`, 1]; 1 when ``wall_s`` is under `CPU_SHARE_MIN_S` (too short to tell)."""
    if wall_s < CPU_SHARE_MIN_S:
        return 1.0
    return min(1.0, max(CPU_SHARE_FLOOR, cpu_s / wall_s))


def restart_count(left_s: float, jobs: int, variants: int, share: float) -> int:
    """How many seeds each of ``variants`` SCIP models of a task of targets alone is run
    with in ``left_s`` on ``jobs`` threads, each run `TARGETS_MODEL_S` of CPU at ``share``
    of a core (`cpu_share`): at least 1, at most `TARGETS_RESTARTS`."""
    fit = left_s * max(1, jobs) * share / (variants * TARGETS_MODEL_S)
    return int(np.clip(fit, 1, TARGETS_RESTARTS))


def _directions(task: Task | None) -> tuple[int, ...]:
    """The crank's turning ways the global model tries: both when the order is kept."""
    return (1, -1) if task is not None and task.ordered else (1,)


def _variants(task: Task | None) -> list[tuple[Configuration, int]]:
    """The global model's (configuration, turning way) pairs in the order they are run:
    with both ways, the first two differ in both, and so do the last two, so that two
    jobs' first wave tries each configuration and each way. Which pairs have answers
    depends on the task: on the gripper only (left, +1) and (right, -1) found one in 2 s."""
    ways = _directions(task)
    if len(ways) == 1:
        return [(configuration, ways[0]) for configuration in CONFIGURATIONS]
    return [*zip(CONFIGURATIONS, ways, strict=True), *zip(CONFIGURATIONS, ways[::-1], strict=True)]


# Time each SCIP model of the infeasibility search may take [s]; the share of the time limit
# kept for the search, at most EXPLAIN_TOTAL_S [s]; and the least time [s] worth a try (the
# gripper's links 5-15 mm are proven out of reach in 0.35 s on 2 cores).
EXPLAIN_MODEL_S = 5.0
EXPLAIN_SHARE = 0.3
EXPLAIN_TOTAL_S = 20.0
EXPLAIN_MIN_S = 0.2


def explain_in_time(
    samples: FloatArray,
    area: float | None,
    task: Task | None,
    task_mm: Task,
    security: float,
    deadline: float,
    threads: bool = False,
) -> dict[str, Any]:
    """`explain_infeasible` in a process of its own (``threads``: on a thread), stopped by
    ``deadline`` (time.monotonic): a search cut short proved nothing, and with under
    `EXPLAIN_MIN_S` left it is not tried (``skipped``)."""
    started = time.monotonic()
    record: dict[str, Any] = {"proven": False, "groups": [], "model_s": 0.0}
    if deadline - started < EXPLAIN_MIN_S:
        return {**record, "skipped": True}
    kwargs = {"samples": samples, "area": area, "task": task, "task_mm": task_mm}
    found: list[dict[str, Any]] = []

    def keep(index: int, result: Any) -> bool:
        found.append(result)
        return True

    tasks = [(explain_infeasible, {**kwargs, "security": security})]
    run_portfolio(tasks, 1, deadline - _GRACE_S, keep, threads)
    return found[0] if found else {**record, "model_s": time.monotonic() - started}


def explain_infeasible(
    samples: FloatArray,
    area: float | None,
    task: Task | None,
    task_mm: Task,
    security: float = SECURITY,
    time_limit_s: float = EXPLAIN_TOTAL_S,
) -> dict[str, Any]:
    """Which of the task's constraint groups cannot be met together, as SCIP proves it.

    First the whole model (every configuration and turning way) must be proven
    infeasible; then a deletion filter drops each group whose removal leaves the rest
    still proven infeasible. What stays is a smallest set of groups that no four-bar of
    the model meets together (the curve, with a curve, is one of the groups: its sample
    points within the model's error bound). Unproven checks (time) keep their group, so
    the answer may name more than needed, never fewer. ``proven`` false: SCIP proved
    nothing (a four-bar may exist that the search missed). The search takes at most
    ``time_limit_s`` [s], SCIP's own overshoot aside (`explain_in_time` bounds it).
    """
    assert task is not None
    started = time.monotonic()
    total = time_limit_s
    groups = task.groups() + (["curve"] if len(samples) else [])

    def proven(relaxed: set[str]) -> bool | None:
        """True: SCIP proved the model without ``relaxed`` infeasible; False: it found a
        four-bar; None: neither in time."""
        kept = task.relax(relaxed - {"curve"})
        free_curve = "curve" in relaxed
        answer: bool | None = True
        for configuration in CONFIGURATIONS:
            for direction in _directions(kept):
                left = total - (time.monotonic() - started)
                if left <= 0.1:
                    return None
                result = solve_global(
                    samples,
                    configuration,
                    None if free_curve else area,
                    min(EXPLAIN_MODEL_S, left),
                    security=security,
                    e_upper=1e3 if free_curve else E_UPPER,
                    task=kept,
                    direction=direction,
                )
                if result.params is not None:
                    return False
                if result.status != "infeasible":
                    answer = None
        return answer

    whole = proven(set())
    record: dict[str, Any] = {"proven": whole is True, "groups": [], "model_s": 0.0}
    if whole is True:
        core = list(groups)
        for g in list(core):
            if proven(set(groups) - set(core) | {g}) is True:
                core.remove(g)
        record["groups"] = core
        record["what"] = [task_mm.describe(g) for g in core]
    record["model_s"] = time.monotonic() - started
    return record
