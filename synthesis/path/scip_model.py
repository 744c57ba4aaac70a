"""The paper's quadratic model of the collinear four-bar (Sec. 4.3-4.4), on SCIP.

Variables and bounds of Table 1, constraints of Table 2 (Grashof with the
security constant s, the left (1) or right (2) configuration), the area
constraint Eq. 3, objective min e. As issue 8 found, CD is tied in by the one
constraint CE = w CD rather than by per-point |C_i - D_i| = CD. Everything is
in the normalised frame (curves 4 units wide), where Table 1's bounds make sense.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike
from pyscipopt import Model

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.fourbar import N_GENERAL, N_PARAMS, SECURITY, coupler_points
from linkwright.synthesis.path.task import Task

Configuration = Literal["left", "right"]
CONFIGURATIONS: tuple[Configuration, Configuration] = ("left", "right")
# Upper bound e_u on e, the squared distance of a sample point to its coupler point
# (normalised units^2): 0.1 is 0.32 units, 8 % of the curve's size.
E_UPPER = 0.1
# Eq. 3 holds exactly for the shoelace area of a coupler curve; a drawn curve is only
# close to one, so the model keeps the area within this relative band.
AREA_TOLERANCE = 0.05
_COORD, _LENGTH, _W = 10.0, 10.0, 5.0
# The models being solved on each thread of this process, and the threads told to stop
# (`stop_thread`): a portfolio run on threads (`portfolio.run_portfolio`) ends a solve as it
# would end a process. SCIP takes an interrupt while it presolves or solves (these stages).
_SOLVING: dict[int, Any] = {}
_STOPPED: set[int] = set()
_LOCK = threading.Lock()
_INTERRUPTIBLE_STAGES = (5, 9)  # SCIP_STAGE_PRESOLVING, SCIP_STAGE_SOLVING


@dataclass(frozen=True)
class PathModel:
    """A built SCIP model and its variables by name (``C_x[i]`` as ``("Cx", i)``)."""

    model: Any  # pyscipopt.Model; untyped
    var: dict[Any, Any]
    targets: FloatArray  # (n, 2)
    configuration: Configuration


@dataclass(frozen=True)
class GlobalResult:
    """What SCIP returned for one model.

    params ``(8,)`` of the best solution (None without one); e its objective
    (squared normalised distance); bound the dual bound SCIP proved on e;
    status SCIP's status string; warm_started whether the starting solution was accepted.
    """

    configuration: Configuration
    n_points: int
    params: FloatArray | None
    e: float
    bound: float
    status: str
    time_s: float
    warm_started: bool
    extra: dict[str, Any] = field(default_factory=dict)


def build_model(
    targets: ArrayLike,
    configuration: Configuration,
    area: float | None,
    security: float = SECURITY,
    e_upper: float = E_UPPER,
    area_band: tuple[float, float] | None = None,
    general: bool = False,
    task: Task | None = None,
    direction: int = 1,
) -> PathModel:
    """Table 2 on sample points ``targets`` ``(n, 2)``; ``area``: the curve's |area| or None.

    With ``area`` None the area constraint (Eq. 3) is left out.

    ``area_band`` overrides the band ``area (1 -+ AREA_TOLERANCE)`` of Eq. 3.

    ``general``: the coupler point anywhere on the coupler, E - C = (w I + v R90)(D - C)
    with CN = v CD (``CE_normal``); still bilinear. Eq. 3 holds for the collinear four-bar
    only, so the general model has no area constraint.

    ``task`` (normalised frame) adds, as the paper's gripper does (Sec. 5): a point per
    kept target, after the n sample points, held within its tolerance; the anchor region
    as bounds and half-planes on A and B; link and frame bounds on the lengths; with the
    order kept, each step from one target's crank position to the next turning the
    ``direction`` way (+1 counter-clockwise) by at most half a turn (the return from the
    last to the first is free). With no sample points (a task of targets only) the
    objective e is the worst squared error relative to the squared tolerance, at most 1.
    """
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    kept = [] if task is None else [tg for _, tg in task.active_targets()]
    n_curve = len(t)
    points = np.vstack([t, np.array([tg.point for tg in kept]).reshape(-1, 2)])
    m = Model("collinear-four-bar")
    m.hideOutput()
    v: dict[Any, Any] = {}
    lo_xy, hi_xy = np.full(2, -_COORD), np.full(2, _COORD)
    if task is not None and task.has("anchor_region"):
        assert task.anchor_region is not None
        # The region's box replaces Table 1's: the paper's gripper does just this.
        lo_xy, hi_xy = task.anchor_region.min(axis=0), task.anchor_region.max(axis=0)
    for name in ("Ax", "Ay", "Bx", "By"):
        k = 0 if name.endswith("x") else 1
        v[name] = m.addVar(name, lb=float(lo_xy[k]), ub=float(hi_xy[k]))
    spans = {name: (0.0, _LENGTH) for name in ("AB", "AC", "BD", "CD", "CE")}
    if task is not None and task.has("link_mm"):
        assert task.link is not None
        lo, hi = task.link
        for name in ("AC", "BD", "CD"):
            spans[name] = (lo, min(hi, _LENGTH))
        spans["CE"] = (0.0, min(hi, _LENGTH))
    if task is not None and task.has("frame_mm"):
        assert task.frame is not None
        spans["AB"] = (task.frame[0], min(task.frame[1], _LENGTH))
    for name, (lo, hi) in spans.items():
        v[name] = m.addVar(name, lb=lo, ub=max(lo, hi))
    v["w"] = m.addVar("w", lb=0.0, ub=_W)
    if n_curve == 0:
        e_upper = min(e_upper, 1.0)
    v["e"] = m.addVar("e", lb=0.0, ub=e_upper)
    if general:
        v["v"] = m.addVar("v", lb=-_W, ub=_W)
        v["CN"] = m.addVar("CN", lb=-_LENGTH, ub=_LENGTH)
        area, area_band = None, None
    for i in range(len(points)):
        for name in ("Cx", "Cy", "Dx", "Dy", "Ex", "Ey"):
            v[name, i] = m.addVar(f"{name}_{i}", lb=-_COORD, ub=_COORD)
        if i >= n_curve:
            # A target's coupler point lies in the box round its tolerance circle: implied
            # by its error constraint, and it lets SCIP propagate from the start.
            tg = kept[i - n_curve]
            reach = tg.tolerance * (math.sqrt(e_upper) if n_curve == 0 else 1.0)
            for k, name in enumerate(("Ex", "Ey")):
                m.chgVarLb(v[name, i], float(tg.point[k]) - reach)
                m.chgVarUb(v[name, i], float(tg.point[k]) + reach)
    ax, ay, bx, by = v["Ax"], v["Ay"], v["Bx"], v["By"]
    ab, ac, bd, cd, ce, w = v["AB"], v["AC"], v["BD"], v["CD"], v["CE"], v["w"]
    m.addCons((ax - bx) ** 2 + (ay - by) ** 2 == ab * ab, "AB")
    for i, (tx, ty) in enumerate(points):
        cx, cy, dx, dy, ex, ey = (v[n, i] for n in ("Cx", "Cy", "Dx", "Dy", "Ex", "Ey"))
        m.addCons((ax - cx) ** 2 + (ay - cy) ** 2 == ac * ac, f"AC_{i}")
        m.addCons((bx - dx) ** 2 + (by - dy) ** 2 == bd * bd, f"BD_{i}")
        if general:
            vn, cn = v["v"], v["CN"]
            m.addCons((cx - ex) ** 2 + (cy - ey) ** 2 == ce * ce + cn * cn, f"CE_{i}")
            m.addCons(w * (dx - cx) - vn * (dy - cy) == ex - cx, f"coupler_x_{i}")
            m.addCons(w * (dy - cy) + vn * (dx - cx) == ey - cy, f"coupler_y_{i}")
        else:
            m.addCons((cx - ex) ** 2 + (cy - ey) ** 2 == ce * ce, f"CE_{i}")
            m.addCons(w * (dx - cx) == ex - cx, f"collinear_x_{i}")
            m.addCons(w * (dy - cy) == ey - cy, f"collinear_y_{i}")
        left = (float(tx) - cx) * (by - cy)
        right = (float(ty) - cy) * (bx - cx)
        if configuration == "left":
            m.addCons(left >= right, f"configuration_{i}")  # constraint (1)
        else:
            m.addCons(left <= right, f"configuration_{i}")  # constraint (2)
        miss = (float(tx) - ex) ** 2 + (float(ty) - ey) ** 2
        if i < n_curve:
            m.addCons(miss <= v["e"], f"error_{i}")
        elif n_curve == 0:  # targets only: e is the worst (error / tolerance)^2
            m.addCons(miss <= kept[i - n_curve].tolerance ** 2 * v["e"], f"target_{i - n_curve}")
        else:
            m.addCons(miss <= kept[i - n_curve].tolerance ** 2, f"target_{i - n_curve}")
    if task is not None:
        _task_constraints(m, v, task, n_curve, general, direction)
    # Issue 8: CD enters through CE = w CD alone (with |E - C| = CE and E - C = w (D - C)
    # this makes |D - C| = CD); per-point |C - D| = CD made SCIP far slower.
    m.addCons(ce == w * cd, "CE_w_CD")
    if general:
        m.addCons(v["CN"] == v["v"] * cd, "CN_v_CD")
    m.addCons(ab >= ac, "grashof_AB")
    m.addCons(bd >= ac, "grashof_BD")
    m.addCons(cd >= ac, "grashof_CD")
    m.addCons(cd + bd >= ac + ab + security, "grashof_1")
    m.addCons(ab + cd >= ac + bd + security, "grashof_2")
    m.addCons(ab + bd >= ac + cd + security, "grashof_3")
    if area is not None or area_band is not None:
        if area_band is not None:
            lo, hi = area_band
        else:
            assert area is not None
            lo, hi = area * (1 - AREA_TOLERANCE), area * (1 + AREA_TOLERANCE)
        # Eq. 3, Area = pi AC^2 |w - 1|, with |w - 1| as u >= 0, u^2 = (w - 1)^2.
        v["AC2"] = m.addVar("AC2", lb=0.0, ub=_LENGTH**2)
        v["u"] = m.addVar("u", lb=0.0, ub=_W)
        m.addCons(v["AC2"] == ac * ac, "AC2")
        m.addCons(v["u"] * v["u"] == (w - 1.0) * (w - 1.0), "u_abs")
        m.addCons(math.pi * v["AC2"] * v["u"] >= lo, "area_lo")
        m.addCons(math.pi * v["AC2"] * v["u"] <= hi, "area_hi")
    m.setObjective(v["e"], "minimize")
    return PathModel(m, v, t, configuration)


def _task_constraints(
    m: Any, v: dict[Any, Any], task: Task, n_curve: int, general: bool, direction: int
) -> None:
    """The anchor region's half-planes, the coupler point's reach and the targets' order."""
    if task.has("anchor_region"):
        normal, c = task.half_planes()
        for k, ((nx, ny), ck) in enumerate(zip(normal, c, strict=True)):
            for pivot in ("A", "B"):
                m.addCons(
                    float(nx) * v[f"{pivot}x"] + float(ny) * v[f"{pivot}y"] <= float(ck),
                    f"anchor_{pivot}_{k}",
                )
    if general and task.has("link_mm"):
        assert task.link is not None
        m.addCons(v["CE"] * v["CE"] + v["CN"] * v["CN"] <= task.link[1] ** 2, "reach_E")
    if task.ordered and len(task.active_targets()) == len(task.targets):
        ax, ay = v["Ax"], v["Ay"]
        for j in range(len(task.targets) - 1):
            i, k = n_curve + j, n_curve + j + 1
            turn = (v["Cx", i] - ax) * (v["Cy", k] - ay) - (v["Cy", i] - ay) * (v["Cx", k] - ax)
            m.addCons(float(direction) * turn >= 0.0, f"order_{j}")


def solution_values(
    params: ArrayLike,
    branch: int,
    targets: ArrayLike,
    crank_rad: ArrayLike | None = None,
    crank_samples: int = 3600,
) -> dict[Any, float]:
    """Every model variable for four-bar ``params`` ``(8,)`` (``(9,)`` general) placed at
    the sample points.

    Target i gets crank angle ``crank_rad[i]`` if given, else the one (of
    ``crank_samples`` over a turn) whose coupler point is nearest it; e is the
    largest squared distance.
    """
    p = np.asarray(params, dtype=np.float64).reshape(-1)
    t = np.asarray(targets, dtype=np.float64)
    if crank_rad is None:
        angles = np.linspace(0.0, 2.0 * np.pi, crank_samples, endpoint=False)
    else:
        angles = np.asarray(crank_rad, dtype=np.float64)
    conf = coupler_points(p[None], [branch], angles)
    d2 = np.sum((conf.E[0][:, None] - t[None]) ** 2, axis=-1)  # (A, n)
    k = np.argmin(d2, axis=0) if crank_rad is None else np.arange(len(t))
    vals: dict[Any, float] = dict(zip(("Ax", "Ay", "Bx", "By"), map(float, p[:4]), strict=True))
    vals.update(AB=float(np.hypot(p[0] - p[2], p[1] - p[3])), AC=float(p[4]), BD=float(p[5]))
    vals.update(CD=float(p[6]), CE=float(p[7]), w=float(p[7] / p[6]))
    vals.update(AC2=float(p[4] ** 2), u=abs(float(p[7] / p[6]) - 1.0))
    if p.size == 9:
        vals.update(CN=float(p[8]), v=float(p[8] / p[6]))
    for i, j in enumerate(k):
        for name, xy in (("C", conf.C), ("D", conf.D), ("E", conf.E)):
            vals[f"{name}x", i] = float(xy[0, j, 0])
            vals[f"{name}y", i] = float(xy[0, j, 1])
    vals["e"] = float(d2[k, np.arange(len(t))].max())
    return vals


def satisfies_configuration(vals: dict[Any, float], targets: FloatArray) -> dict[str, bool]:
    """Which of constraints (1) left and (2) right the values meet at every point."""
    s = np.array(
        [
            (tx - vals["Cx", i]) * (vals["By"] - vals["Cy", i])
            - (ty - vals["Cy", i]) * (vals["Bx"] - vals["Cx", i])
            for i, (tx, ty) in enumerate(targets)
        ]
    )
    return {"left": bool(np.all(s >= 0.0)), "right": bool(np.all(s <= 0.0))}


def add_solution(pm: PathModel, vals: dict[Any, float], check_only: bool = False) -> bool:
    """Hand values to SCIP as a primal solution (or only check them); whether it is feasible."""
    sol = pm.model.createSol()
    for key, var in pm.var.items():
        if key in vals:
            pm.model.setSolVal(sol, var, vals[key])
    if check_only:
        ok = bool(pm.model.checkSol(sol, printreason=False, completely=True))
        pm.model.freeSol(sol)
        return ok
    # addSol, not trySol: SCIP accepts it before presolving and checks it when the
    # problem is transformed; checkSol first so the caller knows whether it counts.
    ok = bool(pm.model.checkSol(sol, printreason=False, completely=True))
    if not ok:
        # An infeasible start is no help, and SCIP handed one can lose its way: measured
        # on the gripper task, the model timed out at 10 s instead of solving in 0.5 s.
        pm.model.freeSol(sol)
        return False
    return bool(pm.model.addSol(sol, free=True))


def _objective(vals: dict[Any, float], points: FloatArray, n_curve: int, kept: list[Any]) -> float:
    """The model's e for values placed at ``points``: the worst squared error at the n_curve
    sample points, or, with none, the worst squared error over squared tolerance."""
    miss = np.array(
        [(x - vals["Ex", i]) ** 2 + (y - vals["Ey", i]) ** 2 for i, (x, y) in enumerate(points)]
    )
    if n_curve:
        return float(miss[:n_curve].max())
    return float(np.max(miss / np.array([tg.tolerance**2 for tg in kept])))


def branch_of(params: ArrayLike, vals: dict[Any, float], n: int) -> int:
    """The assembly branch of most sample points: the sign of cross(B - C_i, D_i - C_i)."""
    s = sum(
        np.sign(
            (vals["Bx"] - vals["Cx", i]) * (vals["Dy", i] - vals["Cy", i])
            - (vals["By"] - vals["Cy", i]) * (vals["Dx", i] - vals["Cx", i])
        )
        for i in range(n)
    )
    return 1 if s >= 0 else -1


def stop_thread(thread_id: int) -> bool:
    """Tell the SCIP solves of thread ``thread_id`` to stop: the one running ends at SCIP's
    next check (status ``userinterrupt``, its best four-bar kept), and any it starts after
    ends at once. False while the running one is in a stage that takes no interrupt yet
    (setting up): call again. `release_thread` when the thread ends."""
    with _LOCK:
        _STOPPED.add(thread_id)
        model = _SOLVING.get(thread_id)
        if model is None:
            return True
        if model.getStage() not in _INTERRUPTIBLE_STAGES:
            return False
        model.interruptSolve()
        return True


def release_thread(thread_id: int) -> None:
    """Forget a `stop_thread` of a thread that has ended (a new thread may get its id)."""
    with _LOCK:
        _STOPPED.discard(thread_id)


def solve_global(
    targets: ArrayLike,
    configuration: Configuration,
    area: float | None,
    time_limit_s: float,
    warm: tuple[FloatArray, int] | None = None,
    security: float = SECURITY,
    e_upper: float = E_UPPER,
    general: bool = False,
    task: Task | None = None,
    direction: int = 1,
    seed: int = 0,
    most_s: float | None = None,
    cpu_clock: bool = False,
    lp: bool = True,
) -> GlobalResult:
    """Build and solve one model within ``time_limit_s``; warm-started from ``warm`` if it fits.

    ``general``: the general four-bar's model (`build_model`); a collinear warm start is
    the general four-bar with CE_normal 0. ``task``, ``direction``: as `build_model`;
    ``seed``: SCIP's random seed shift.

    ``most_s``: at most this long, whatever ``time_limit_s`` leaves. ``cpu_clock``: both
    limits are of this process's CPU time (SCIP's CPU clock), not wall time: a run then does
    the same work on a loaded machine, only slower, and its wall time is the caller's to
    bound (a portfolio kills its processes at its deadline). Only for a process of its own:
    SCIP's CPU clock counts every thread of the process.

    ``lp`` False: SCIP solves no LP relaxation; it branches on pseudo solutions, and its NLP
    heuristic runs at once. For a task of targets alone, whose exact answers hold the dual
    bound at 0 while SCIP separates cuts at the root for seconds before that heuristic
    runs, the first answer can come ten times sooner (benchmarks/RESULTS.md).

    A warm start outside the model's e bound or area band widens them to admit it,
    so SCIP starts from the local answer and can only improve on it.
    """
    start = time.monotonic()
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    kept = [] if task is None else [tg for _, tg in task.active_targets()]
    points = np.vstack([t, np.array([tg.point for tg in kept]).reshape(-1, 2)])
    vals = None
    band = None
    if warm is not None:
        start_params: FloatArray | None = np.asarray(warm[0], dtype=np.float64)
        assert start_params is not None
        if general and start_params.size == N_PARAMS:
            start_params = np.append(start_params, 0.0)
        elif not general and start_params.size == N_GENERAL:
            # The collinear model can start from a collinear four-bar only.
            start_params = start_params[:N_PARAMS] if start_params[8] == 0.0 else None
        vals = None if start_params is None else solution_values(start_params, warm[1], points)
    if vals is not None:
        vals["e"] = _objective(vals, points, len(t), kept)
        if not satisfies_configuration(vals, points)[configuration]:
            vals = None
        else:
            e_upper = max(e_upper, 1.0001 * vals["e"])
            if area is not None and not general:
                got = math.pi * vals["AC2"] * vals["u"]
                lo, hi = area * (1 - AREA_TOLERANCE), area * (1 + AREA_TOLERANCE)
                band = (min(lo, got * (1 - 1e-6)), max(hi, got * (1 + 1e-6)))
    pm = build_model(t, configuration, area, security, e_upper, band, general, task, direction)
    m = pm.model
    limit_s = max(0.1, time_limit_s - (time.monotonic() - start))
    if cpu_clock:
        m.setParam("timing/clocktype", 1)  # CPU time
    m.setParam("limits/time", limit_s if most_s is None else min(limit_s, most_s))
    if not lp:
        m.setParam("lp/solvefreq", -1)
    m.setParam("parallel/maxnthreads", 1)
    if seed:
        # SCIP's time to a first solution of these nonconvex models is heavy-tailed
        # (0.5 s or over 4 s on the gripper task, by seed): restarts with other seeds help.
        m.setParam("randomization/randomseedshift", seed)
    m.setParam("misc/catchctrlc", False)  # a Ctrl-C is the caller's to handle
    accepted = add_solution(pm, vals) if vals is not None else False
    me = threading.get_ident()
    with _LOCK:
        if me in _STOPPED:
            m.setParam("limits/time", 0.0)  # told to stop before it began: report at once
        _SOLVING[me] = m
    try:
        # Without the GIL: the portfolio's threads solve their models on cores of their own.
        m.optimizeNogil()
    finally:
        with _LOCK:
            del _SOLVING[me]
    status = str(m.getStatus())
    params = None
    e = math.inf
    extra: dict[str, Any] = {}
    if m.getNSols() > 0:
        sol = m.getBestSol()
        names = ["Ax", "Ay", "Bx", "By", "AC", "BD", "CD", "CE"] + (["CN"] if general else [])
        params = np.array([m.getSolVal(sol, pm.var[k]) for k in names])
        e = float(m.getSolObjVal(sol))
        values = {k: m.getSolVal(sol, var) for k, var in pm.var.items()}
        extra["branch"] = branch_of(params, values, len(points))
    return GlobalResult(
        configuration,
        len(t),
        params,
        e,
        float(m.getDualbound()),
        status,
        time.monotonic() - start,
        accepted,
        extra,
    )
