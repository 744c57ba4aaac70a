"""A four-bar measured against a task (`synthesis.path.task`): batched for the solvers,
one by one for the report.

Every constraint group of a task gets a violation ``>= 0`` in the task's length unit
(0 when met): a target by how far E's nearest approach misses its tolerance, the anchor
region by how far a pivot lies outside it, link and frame bounds by how far a length
falls outside them, the order by `ORDER_VIOLATION` when E meets the targets out of
order. `Scorer` ranks four-bars by (total violation, objective), the objective being Q on
the curve or, for a task of targets only, the worst error relative to its tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.fourbar import coupler_points
from linkwright.synthesis.path.metric import q_percent
from linkwright.synthesis.path.task import Task

# Crank angles over a turn for a target's nearest approach (then refined by a parabola).
NEAREST_ANGLES = 720
# The violation of a broken order, in the task's length unit (normalised frame: a
# quarter of the curve's size): enough that any ordered four-bar ranks above it.
ORDER_VIOLATION = 1.0
# A violation below this (task length units: the normalised frame, a curve 4 units wide)
# counts as met: SCIP's own feasibility tolerance is 1e-6, and its answers sit on the edge.
MET_TOLERANCE = 1e-6
# And in the report, in mm: a tenth of a micron, far below what a printer holds.
MET_TOLERANCE_MM = 1e-4


@dataclass(frozen=True)
class Approach:
    """Where S four-bars come nearest m targets: distances ``(S, m)``, crank angles
    ``(S, m)`` [rad], and whether each four-bar assembles over the whole turn ``(S,)``."""

    distance: FloatArray
    angle: FloatArray
    assembles: NDArray[np.bool_]


def nearest_approach(
    params: ArrayLike, branch: ArrayLike, points: ArrayLike, n_angles: int = NEAREST_ANGLES
) -> Approach:
    """E's nearest approach to each of ``points`` ``(m, 2)`` over one crank turn, for S
    four-bars ``(S, P)``: the best of ``n_angles`` samples refined by a parabola through it
    and its neighbours (then evaluated exactly)."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    s, m = p.shape[0], pts.shape[0]
    step = 2.0 * np.pi / n_angles
    angles = np.arange(n_angles) * step
    conf = coupler_points(p, branch, angles)
    d2 = np.sum((conf.E[:, :, None, :] - pts[None, None]) ** 2, axis=-1)  # (S, A, m)
    k = np.argmin(d2, axis=1)  # (S, m)
    rows = np.arange(s)[:, None]
    cols = np.arange(m)[None, :]
    f0 = d2[rows, (k - 1) % n_angles, cols]
    f1 = d2[rows, k, cols]
    f2 = d2[rows, (k + 1) % n_angles, cols]
    curvature = f0 - 2.0 * f1 + f2
    shift = np.where(curvature > 0.0, 0.5 * (f0 - f2) / np.where(curvature > 0, curvature, 1), 0.0)
    t = (k + np.clip(shift, -1.0, 1.0)) * step
    e = coupler_points(p, branch, t).E  # (S, m, 2)
    d = np.hypot(*(e - pts[None]).transpose(2, 0, 1))
    better = d * d <= f1
    d = np.where(better, d, np.sqrt(f1))
    t = np.where(better, t, k * step)
    return Approach(d, np.mod(t, 2.0 * np.pi), np.asarray(conf.valid.all(axis=1)))


def in_cyclic_order(angle: ArrayLike) -> NDArray[np.bool_]:
    """``(S,)``: whether crank angles ``(S, m)`` come in their listed order round the turn,
    one way or the other (the crank may turn either way)."""
    a = np.asarray(angle, dtype=np.float64)
    if a.shape[-1] < 3:
        return np.ones(a.shape[:-1], dtype=bool)
    steps = np.mod(np.roll(a, -1, axis=-1) - a, 2.0 * np.pi)
    back = np.mod(a - np.roll(a, -1, axis=-1), 2.0 * np.pi)
    # Once round: the forward steps add up to one turn (each step in [0, 2 pi)).
    return (np.abs(steps.sum(axis=-1) - 2 * np.pi) < 1e-6) | (
        np.abs(back.sum(axis=-1) - 2 * np.pi) < 1e-6
    )


def link_lengths(params: ArrayLike) -> FloatArray:
    """``(S, 5)``: AB (the frame), AC, BD, CD, and the coupler point's distance from C."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    ab = np.hypot(p[:, 0] - p[:, 2], p[:, 1] - p[:, 3])
    ce = np.abs(p[:, 7]) if p.shape[1] == 8 else np.hypot(p[:, 7], p[:, 8])
    return np.stack([ab, p[:, 4], p[:, 5], p[:, 6], ce], axis=-1)


def pivot_outside(task: Task, params: ArrayLike) -> FloatArray:
    """``(S,)``: the larger of A's and B's signed distances outside the anchor region (a
    convex polygon: negative inside, the distance to the nearest edge)."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    normal, c = task.half_planes()
    out_a = (p[:, 0:2] @ normal.T - c).max(axis=1)
    out_b = (p[:, 2:4] @ normal.T - c).max(axis=1)
    return np.maximum(out_a, out_b)


def span_violation(
    lengths: FloatArray, span: tuple[float, float], upper_only: int = 0
) -> FloatArray:
    """``(S,)``: how far lengths ``(S, L)`` fall outside ``[lo, hi]`` in total; the last
    ``upper_only`` columns are held to ``hi`` only."""
    lo, hi = span
    below = np.maximum(lo - lengths, 0.0)
    if upper_only:
        below[:, -upper_only:] = 0.0
    return np.sum(below + np.maximum(lengths - hi, 0.0), axis=1)


def violations(
    task: Task, params: ArrayLike, branch: ArrayLike, approach: Approach | None = None
) -> tuple[list[str], FloatArray]:
    """The task's kept groups and their violations ``(S, G)`` (task length units)."""
    p = np.atleast_2d(np.asarray(params, dtype=np.float64))
    targets = task.active_targets()
    if approach is None and targets:
        approach = nearest_approach(p, branch, np.array([t.point for _, t in targets]))
    names: list[str] = []
    cols: list[FloatArray] = []
    if targets:
        assert approach is not None
        tol = np.array([t.tolerance for _, t in targets])
        for j, (i, _) in enumerate(targets):
            names.append(f"targets[{i}]")
            cols.append(np.maximum(approach.distance[:, j] - tol[j], 0.0))
        if task.ordered and len(targets) == len(task.targets):
            names.append("in_order")
            cols.append(np.where(in_cyclic_order(approach.angle), 0.0, ORDER_VIOLATION))
    if task.has("anchor_region"):
        names.append("anchor_region")
        cols.append(np.maximum(pivot_outside(task, p), 0.0))
    lengths = link_lengths(p)
    if task.has("link_mm"):
        assert task.link is not None
        names.append("link_mm")
        cols.append(span_violation(lengths[:, 1:], task.link, upper_only=1))
    if task.has("frame_mm"):
        assert task.frame is not None
        names.append("frame_mm")
        cols.append(span_violation(lengths[:, :1], task.frame))
    out = np.stack(cols, axis=-1) if cols else np.zeros((p.shape[0], 0))
    return names, out


def worst_ratio(task: Task, approach: Approach) -> FloatArray:
    """``(S,)``: the largest target error relative to its tolerance (1 = at the limit)."""
    tol = np.array([t.tolerance for _, t in task.active_targets()])
    if tol.size == 0:
        return np.zeros(approach.distance.shape[0])
    return np.max(approach.distance / tol, axis=1)


Merit = tuple[float, float]


class Scorer:
    """Ranks four-bars (normalised frame) by ``(violation, objective)``, lower first.

    objective: Q [%] against ``dense`` (the curve, resampled) when there is a curve, else
    the task's worst target error relative to its tolerance. A four-bar that does not
    assemble over the whole turn scores ``(inf, inf)``. Both assembly branches are tried.
    """

    def __init__(self, dense: FloatArray | None, task: Task | None) -> None:
        self.dense = dense
        self.task = task
        self.turn = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)

    def merit(self, params: ArrayLike, branch: int) -> Merit:
        p = np.asarray(params, dtype=np.float64).reshape(1, -1)
        conf = coupler_points(p, [branch], self.turn)
        if not conf.valid.all():
            return (math.inf, math.inf)
        violation = 0.0
        objective = 0.0
        if self.task is not None:
            targets = self.task.active_targets()
            approach = None
            if targets:
                approach = nearest_approach(p, [branch], np.array([t.point for _, t in targets]))
            _, v = violations(self.task, p, [branch], approach)
            violation = float(v.sum())
            if violation <= MET_TOLERANCE:
                violation = 0.0
            if self.dense is None and approach is not None:
                objective = float(worst_ratio(self.task, approach)[0])
        if self.dense is not None:
            objective = q_percent(self.dense, conf.E[0])
        return (violation, objective)

    def best_branch(self, params: ArrayLike) -> tuple[Merit, int]:
        """The better of the two assembly branches of ``params`` and its merit."""
        return min((self.merit(params, b), b) for b in (1, -1))

    def met(self, merit: Merit, threshold_q: float) -> bool:
        """Whether ``merit`` ends the search: every constraint met and Q below
        ``threshold_q`` [%] (for a task of targets only, the worst target's error below
        ``threshold_q`` % of its tolerance)."""
        if merit[0] > 0.0:
            return False
        return merit[1] < (threshold_q if self.dense is not None else threshold_q / 100.0)


def report(task: Task, params: ArrayLike, branch: int) -> dict[str, Any]:
    """Each constraint's value, limit and slack (>= 0 met, mm) for one four-bar (mm, world
    frame): the ``task`` record of ``fourbar.json``."""
    p = np.asarray(params, dtype=np.float64).reshape(1, -1)
    rows: list[dict[str, Any]] = []
    ratio = None
    order: list[int] | None = None
    if task.targets:
        approach = nearest_approach(p, [branch], np.array([t.point for t in task.targets]), 3600)
        ratio = float(worst_ratio(task, approach)[0])
        for i, t in enumerate(task.targets):
            d = float(approach.distance[0, i])
            rows.append(
                {
                    "constraint": f"targets[{i}]",
                    "what": task.describe(f"targets[{i}]"),
                    "value_mm": d,
                    "limit_mm": t.tolerance,
                    "slack_mm": t.tolerance - d,
                    "crank_deg": math.degrees(float(approach.angle[0, i])),
                    "met": d <= t.tolerance + MET_TOLERANCE_MM,
                }
            )
        order = [int(i) for i in np.argsort(approach.angle[0], kind="stable")]
        if task.in_order and len(task.targets) >= 4:
            ok = bool(in_cyclic_order(approach.angle)[0])
            rows.append(
                {
                    "constraint": "in_order",
                    "what": task.describe("in_order"),
                    "value_mm": None,
                    "limit_mm": None,
                    "slack_mm": None,
                    "met": ok,
                }
            )
    lengths = link_lengths(p)[0]
    if task.anchor_region is not None:
        inside = 0.0 - float(pivot_outside(task, p)[0])
        rows.append(
            {
                "constraint": "anchor_region",
                "what": task.describe("anchor_region"),
                "value_mm": inside,
                "limit_mm": 0.0,
                "slack_mm": inside,
                "met": inside >= -MET_TOLERANCE_MM,
            }
        )
    for group, span, values in (
        ("link_mm", task.link, lengths[1:4]),
        ("frame_mm", task.frame, lengths[:1]),
    ):
        if span is None:
            continue
        lo, hi = span
        top = float(values.max())
        if group == "link_mm":
            top = max(top, float(lengths[4]))
        slack = min(float(values.min()) - lo, hi - top)
        rows.append(
            {
                "constraint": group,
                "what": task.describe(group),
                "value_mm": [float(values.min()), top],
                "limit_mm": [lo, hi],
                "slack_mm": slack,
                "met": slack >= -MET_TOLERANCE_MM,
            }
        )
    return {
        "met": all(r["met"] for r in rows),
        "worst_ratio": ratio,
        "order_round_the_turn": order,
        "constraints": rows,
    }
