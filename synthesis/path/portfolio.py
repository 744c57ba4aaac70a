"""The solving flow of the paper's Sec. 4.5 and Fig. 11, with the local stage of issue 8.

`synthesize` normalises the curve, then per ``method``: ``local`` (batched
multistart LM only), ``global`` (the SCIP portfolio: sample numbers x left/right
configurations in parallel processes), ``ga`` (the same portfolio with Cabrera
et al.'s GA as the solver) or ``auto`` (local first; if it misses the threshold,
the SCIP portfolio warm-started from it, its answers polished by the local
stage). Every answer is scored by Q on the dense curve; the first under the
threshold stops the rest.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import queue
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from synthesis.geometry import FloatArray
from synthesis.path.curve import Curve, Frame, resample_closed
from synthesis.path.fourbar import SECURITY, FourBar, coupler_points, transform_params
from synthesis.path.ga import GASettings, run_ga
from synthesis.path.local import LocalSettings, local_search
from synthesis.path.metric import DENSE_POINTS, q_percent
from synthesis.path.sampling import feature_samples
from synthesis.path.scip_model import CONFIGURATIONS, solve_global

METHODS = ("auto", "global", "local", "ga")
# Where the coupler point may be: on the line C-D (the paper's model), anywhere on the
# coupler, or both tried and the better kept.
COUPLERS = ("collinear", "general", "auto")
# The paper's best sample numbers with the area constraint (Table 4) and for the GA (Sec. 5.2).
SCIP_SAMPLE_NUMBERS = (4, 5, 6)
GA_SAMPLE_NUMBERS = (6, 7, 8)
# In auto, the local stage may use this share of the time before the global stage starts.
LOCAL_SHARE = 0.5
# A worker past its deadline by this much is stopped (SCIP overshoots its limit a little).
_GRACE_S = 2.0


@dataclass(frozen=True, slots=True)
class PathSettings:
    """method: one of `METHODS`; time_limit_s: wall time of the run; threshold_q [%]: Q that
    stops the search; jobs: processes for the portfolio; security: Grashof s (normalised);
    coupler: one of `COUPLERS`. The local stage searches the general coupler (``auto``:
    both kinds, half its time each), and so does the GA (``auto``: general); the global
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
    params: FloatArray | None = None
    branch: int = 1
    q: float = math.inf
    stage: str = ""
    scip: dict[str, Any] | None = None
    bound: dict[str, Any] | None = None
    on_better: Callable[[float, str], None] | None = None

    def offer(self, params: FloatArray, branch: int, q: float, stage: str) -> None:
        if q < self.q:
            self.params, self.branch, self.q, self.stage = params.copy(), branch, q, stage
            if self.on_better is not None:
                self.on_better(q, stage)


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
    for n in sorted({r["n_points"] for r in records}):
        models = [r for r in records if r["n_points"] == n]
        if {r["configuration"] for r in models} != set(CONFIGURATIONS):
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
            "of": "the collinear sampled-points model's error e (not Q): squared distances at "
            f"the {n} sample points in the normalised frame, its area band and Grashof margin "
            "included",
        }
        if best is None or entry["gap_percent"] < best["gap_percent"]:
            best = entry
    return best


def score(params: FloatArray, dense: FloatArray) -> tuple[float, int]:
    """(Q [%], branch) of the better assembly branch of ``params`` ``(8,)`` on curve ``dense``.

    The configuration constraints of the model test the target, not D, so a
    solution may not say which branch it is on: both are tried, and a branch
    that does not assemble over the whole turn scores inf.
    """
    angles = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
    conf = coupler_points(np.stack([params, params]), [1, -1], angles)
    out = []
    for k, branch in enumerate((1, -1)):
        q = q_percent(dense, conf.E[k]) if conf.valid[k].all() else math.inf
        out.append((q, branch))
    return min(out)


def _run_task(out: Any, index: int, fn: Callable[..., Any], kwargs: dict[str, Any]) -> None:
    # The parent handles Ctrl-C and ends its workers with SIGTERM: a worker ignores a
    # Ctrl-C of its own (a terminal sends it to the whole process group) and dies at
    # once on SIGTERM, also inside SCIP, without a Python handler's traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        out.put((index, fn(**kwargs), None))
    except Exception as exc:  # reported to the parent, which carries on with the rest
        out.put((index, None, repr(exc)))


def run_portfolio(
    tasks: list[tuple[Callable[..., Any], dict[str, Any]]],
    jobs: int,
    deadline: float,
    on_result: Callable[[int, Any], bool],
) -> None:
    """Run ``tasks`` in processes, ``jobs`` at a time, until all finish or ``on_result`` says stop.

    Each task's ``time_limit_s`` is set at its launch to its share of the time left
    (time left / waves still to run). ``on_result(index, result)`` returns True to stop;
    the running processes are then terminated.
    """
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    out = ctx.Queue()
    pending = list(range(len(tasks)))
    running: dict[int, Any] = {}
    stop = False
    try:
        while (pending or running) and not stop:
            while pending and len(running) < jobs:
                i = pending.pop(0)
                waves = math.ceil((len(pending) + 1) / jobs)
                left = deadline - time.monotonic()
                if left <= 0.05:
                    pending.clear()
                    break
                fn, kwargs = tasks[i]
                proc = ctx.Process(
                    target=_run_task,
                    args=(out, i, fn, {**kwargs, "time_limit_s": left / waves}),
                    daemon=True,
                )
                proc.start()
                running[i] = proc
            if not running:
                break
            try:
                index, result, error = out.get(timeout=0.2)
            except queue.Empty:
                if time.monotonic() > deadline + _GRACE_S:
                    break
                for i, proc in list(running.items()):
                    if not proc.is_alive() and proc.exitcode not in (0, None):
                        running.pop(i)  # died without reporting (killed, out of memory)
                continue
            proc = running.pop(index)
            proc.join(timeout=1.0)
            if error is None and on_result(index, result):
                stop = True
    finally:
        for proc in running.values():
            proc.terminate()
        for proc in running.values():
            proc.join(timeout=1.0)


def synthesize(
    curve: Curve,
    settings: PathSettings = PathSettings(),
    on_better: Callable[[float, str], None] | None = None,
) -> PathResult:
    """A four-bar whose coupler curve matches ``curve``, by ``settings.method``.

    ``on_better(q, stage)`` is called each time the best Q [%] so far improves.
    """
    if settings.method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {settings.method!r}")
    if settings.coupler not in COUPLERS:
        raise ValueError(f"coupler must be one of {', '.join(COUPLERS)}, got {settings.coupler!r}")
    start = time.monotonic()
    deadline = start + settings.time_limit_s
    frame = Frame.for_curve(curve)
    norm = frame.to_normalised(curve.points)
    dense = resample_closed(norm, DENSE_POINTS)
    area = abs(Curve(norm).signed_area())
    best = _Best(on_better=on_better)
    attempts: list[Attempt] = []
    threshold = settings.threshold_q
    sample_numbers = GA_SAMPLE_NUMBERS if settings.method == "ga" else SCIP_SAMPLE_NUMBERS
    samples = {n: feature_samples(norm, n) for n in sample_numbers}
    general = settings.coupler != "collinear"
    local_settings = LocalSettings(seed=settings.seed, security=settings.security, general=general)
    # The best collinear answer so far: the only kind the global model can start from.
    collinear: tuple[FloatArray, int] | None = None

    if settings.method in ("local", "auto"):
        budget = settings.time_limit_s * (1.0 if settings.method == "local" else LOCAL_SHARE)
        kinds = {"collinear": [False], "general": [True], "auto": [False, True]}[settings.coupler]
        for i, kind in enumerate(kinds):
            t0 = time.monotonic()
            share = budget / len(kinds) if i < len(kinds) - 1 else start + budget - t0
            stage = "local (general)" if kind else "local"

            def round_better(params: FloatArray, branch: int, q: float, stage: str = stage) -> None:
                best.offer(params, branch, q, stage)

            res = local_search(
                norm,
                replace(local_settings, general=kind),
                share,
                threshold,
                on_better=round_better,
            )
            best.offer(res.params, res.branch, res.q, stage)
            if not kind:
                collinear = (res.params, res.branch)
            attempts.append(
                Attempt(
                    stage,
                    0,
                    "both",
                    res.q,
                    time.monotonic() - t0,
                    {"rounds": res.rounds, "starts_refined": res.evaluated},
                )
            )
            if best.q < threshold:
                break

    if settings.method in ("global", "auto") and best.q >= threshold:
        # The global model stays collinear: the general one (scip_model, general=True) has
        # exact answers at these few sample points, since no area constraint holds for it,
        # and at 10 points SCIP found nothing better than Q 24 % in 5 s on a drawn bean.
        tasks: list[tuple[Callable[..., Any], dict[str, Any]]] = []
        keys: list[tuple[int, str]] = []
        for n in sample_numbers:
            for configuration in CONFIGURATIONS:
                kwargs: dict[str, Any] = {
                    "targets": samples[n],
                    "configuration": configuration,
                    "area": area,
                    "warm": collinear,
                    "security": settings.security,
                }
                tasks.append((solve_global, kwargs))
                keys.append((n, configuration))
        scip_records: list[dict[str, Any]] = []

        def on_global(index: int, result: Any) -> bool:
            n, configuration = keys[index]
            q, branch = (math.inf, 1)
            if result.params is not None:
                q, branch = score(result.params, dense)
            record = {
                "n_points": n,
                "configuration": configuration,
                "status": result.status,
                "e": None if math.isinf(result.e) else result.e,
                "bound_e": result.bound,
                "warm_started": result.warm_started,
                "Q": None if math.isinf(q) else q,
                "time_s": result.time_s,
            }
            scip_records.append(record)
            attempts.append(Attempt("global", n, configuration, q, result.time_s, record))
            if result.params is not None:
                best.offer(result.params, branch, q, "global")
            return best.q < threshold

        run_portfolio(tasks, max(1, settings.jobs), deadline, on_global)
        if scip_records:
            best.scip = {
                "models": scip_records,
                # The strongest claim SCIP made: the lowest e it proved optimal for a model.
                "best_bound_e": max(r["bound_e"] for r in scip_records),
                "e_units": "squared distance in the normalised frame (curve 4 units wide)",
                "scale_mm_per_unit": frame.scale,
            }
            best.bound = proven_bound(scip_records)
        left = deadline - time.monotonic()
        if settings.method == "auto" and best.params is not None and best.stage == "global":
            # Polish the global answer with the local stage's LM (seeded, short).
            polish = local_search(
                norm,
                replace(local_settings, starts=256, refine=16),
                max(0.5, min(left, 2.0)),
                threshold,
                best.params[None],
                [best.branch],
            )
            if polish.q < best.q:
                best.offer(polish.params, polish.branch, polish.q, "global+local")

    if settings.method == "ga":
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
            best.offer(result.params, result.branch, result.q, "ga")
            return best.q < threshold

        run_portfolio(ga_tasks, max(1, settings.jobs), deadline, on_ga)

    if best.params is None:
        # Nothing returned a four-bar at all (every model timed out empty): fall back
        # to a quick local answer so there is always a mechanism to show.
        res = local_search(norm, replace(local_settings, starts=500, refine=32), 1.0)
        best.offer(res.params, res.branch, res.q, "local (fallback)")
    assert best.params is not None
    world = transform_params(best.params[None], frame.offset, frame.scale)[0]
    fourbar = FourBar.from_params(
        world,
        best.branch,
        Q=best.q,
        time_s=time.monotonic() - start,
        method=settings.method,
        stage=best.stage,
        scip=best.scip,
        bound=best.bound,
    )
    return PathResult(
        fourbar,
        tuple(attempts),
        best.q < threshold,
        {n: frame.to_world(s) for n, s in samples.items()},
    )
