"""The minimax polish: a found four-bar moved to lower Q itself, the largest distance.

Least squares (the local stage) and SCIP's sampled-points model both fit a mean or a few
points; Q is the Hausdorff distance, the largest of the distances either way between the
curves. At a least-squares optimum a few points stand out, and a small move that pulls
them in while letting the others go out a little lowers Q. This stage makes those moves:
sequential linear programming on the epigraph of the largest distance, as Chebyshev
(minimax) fits are made.

Each step linearises every distance that is near the largest, in both directions (each
point of the dense input curve to the coupler curve's polyline, each coupler sample to
the input's polyline), with the closest points held fixed, at which the first-order change
of a nearest distance is that of the fixed pair (the envelope theorem). It then solves

    min t  s.t.  d_k + g_k . step <= t,   Grashof margins + J . step >= 0,
                 |step_i| <= radius,

with HiGHS (scipy's `linprog`), and keeps the step only if the four-bar's merit (`Scorer`:
the task's violation, then Q on the dense curve) improves; the trust radius grows after a
kept step and shrinks after a refused one. Every step is measured, so the polish never
makes an answer worse.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import cKDTree

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.constraints import Merit, Scorer
from linkwright.synthesis.path.fourbar import SECURITY, coupler_points, grashof_margins
from linkwright.synthesis.path.local import clip_to_space
from linkwright.synthesis.path.task import Task

# Crank angles of the coupler curve in the linearisation (the Scorer measures Q on 720).
ANGLES = 720
# Distances within this fraction of the largest enter each step's linear program: the
# ones a step of the trust radius can make the largest.
ACTIVE = 0.6
# Trust radius (normalised units, the curve 4 wide): first, largest, smallest.
RADIUS = (0.02, 0.2, 1e-6)
# The polish stops after this many kept steps in a row that each lower Q by less than
# STALL_GAIN of it: on the drawn curves it has reached its end within a few dozen steps.
STALL_STEPS = 5
STALL_GAIN = 1e-4


@dataclass(frozen=True)
class Polished:
    """The polish's four-bar ``params``, its ``merit``, and the steps tried and kept."""

    params: FloatArray
    merit: Merit
    steps: int
    kept: int


def _feet(points: FloatArray, poly: FloatArray) -> tuple[np.ndarray, np.ndarray, FloatArray]:
    """For each of ``points`` ``(m, 2)``, the nearest point of the closed polyline ``poly``
    ``(n, 2)`` (on the two segments beside its nearest vertex), as ``(1 - s) poly[a] +
    s poly[b]``: returns a, b ``(m,)`` and s ``(m,)``."""
    _, j = cKDTree(poly).query(points)
    n = len(poly)
    best = np.full(len(points), np.inf)
    a_at, b_at, s_at = j.copy(), j.copy(), np.zeros(len(points))
    for a, b in (((j - 1) % n, j), (j, (j + 1) % n)):
        seg = poly[b] - poly[a]
        s = np.sum((points - poly[a]) * seg, axis=1) / np.maximum(np.sum(seg * seg, axis=1), 1e-300)
        s = np.clip(s, 0.0, 1.0)
        d = np.hypot(*(points - (poly[a] + s[:, None] * seg)).T)
        closer = d < best
        best[closer], s_at[closer] = d[closer], s[closer]
        a_at[closer], b_at[closer] = a[closer], b[closer]
    return a_at, b_at, s_at


def distances_and_gradients(
    params: FloatArray, branch: int, dense: FloatArray, n_angles: int = ANGLES
) -> tuple[FloatArray, FloatArray]:
    """Every distance Q takes the largest of, ``(R,)``, and its gradient in the
    parameters ``(R, P)`` (forward differences at the fixed closest points).

    R is ``len(dense) + n_angles``: each dense input point to the coupler curve's
    polyline, then each coupler sample to the input's polyline.
    """
    p = np.asarray(params, dtype=np.float64)
    dim = p.size
    angles = np.linspace(0.0, 2.0 * np.pi, n_angles, endpoint=False)
    h = 1e-6 * np.maximum(1.0, np.abs(p))
    batch = np.vstack([p, p + np.diag(h)])
    e = coupler_points(batch, np.full(dim + 1, branch), angles).E  # (P + 1, A, 2)
    # Input -> coupler: the foot on the coupler polyline as a fixed blend of two coupler
    # samples, followed through the shifted four-bars.
    a, b, s = _feet(dense, e[0])
    foot = e[:, a] * (1.0 - s)[None, :, None] + e[:, b] * s[None, :, None]
    forward = np.hypot(*(foot - dense[None]).transpose(2, 0, 1))  # (P + 1, M)
    # Coupler -> input: each coupler sample to its fixed nearest point of the input.
    a, b, s = _feet(e[0], dense)
    near = dense[a] * (1.0 - s)[:, None] + dense[b] * s[:, None]
    backward = np.hypot(*(e - near[None]).transpose(2, 0, 1))  # (P + 1, A)
    d = np.concatenate([forward, backward], axis=1)
    return d[0], ((d[1:] - d[0]) / h[:, None]).T


def minimax_polish(
    params: FloatArray,
    branch: int,
    dense: FloatArray,
    scorer: Scorer,
    deadline: float,
    max_steps: int = 200,
    security: float = SECURITY,
    task: Task | None = None,
) -> Polished:
    """Sequential linear programming on Q from ``params`` (normalised frame, collinear
    ``(8,)`` or general ``(9,)``) on its ``branch``, until ``deadline`` (time.monotonic),
    ``max_steps`` steps, the trust radius below its floor or `STALL_STEPS` kept steps that
    gain almost nothing. ``dense``: the input curve,
    resampled (as `Scorer` has it); the task's constraints are not in the linear program,
    but a step that breaks one is refused by the merit."""
    p = np.array(params, dtype=np.float64)
    merit = scorer.merit(p, branch)
    radius, largest, smallest = RADIUS
    steps = kept = stall = 0
    dim = p.size
    cost = np.zeros(dim + 1)
    cost[-1] = 1.0
    while (
        steps < max_steps
        and radius >= smallest
        and stall < STALL_STEPS
        and time.monotonic() < deadline
    ):
        steps += 1
        d, grad = distances_and_gradients(p, branch, dense)
        active = d >= ACTIVE * d.max()
        margins = grashof_margins(p[None], security)[0]
        h = 1e-6 * np.maximum(1.0, np.abs(p))
        shifted = grashof_margins(p[None] + np.diag(h), security)
        margin_grad = (shifted - margins[None]) / h[:, None]  # (P, 6)
        # Rows: d_k + g_k . step - t <= 0, and -(margins + J . step) <= 0.
        a_ub = np.vstack(
            [
                np.hstack([grad[active], -np.ones((int(active.sum()), 1))]),
                np.hstack([-margin_grad.T, np.zeros((margins.size, 1))]),
            ]
        )
        b_ub = np.concatenate([-d[active], margins])
        bounds = [(-radius, radius)] * dim + [(None, None)]
        lp = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if lp.status != 0:  # the margins' linearisation has no room at this radius
            radius *= 0.5
            continue
        trial = clip_to_space((p + lp.x[:dim])[None], task)[0]
        # The model's space is Grashof with the security margin, as the other stages keep.
        turns = bool(np.all(grashof_margins(trial[None], security) >= -1e-9))
        trial_merit = scorer.merit(trial, branch) if turns else (np.inf, np.inf)
        if trial_merit < merit:
            small = trial_merit[0] == merit[0] and merit[1] - trial_merit[1] < STALL_GAIN * merit[1]
            stall = stall + 1 if small else 0
            p, merit = trial, trial_merit
            kept += 1
            radius = min(1.5 * radius, largest)
        else:
            radius *= 0.4
    return Polished(p, merit, steps, kept)
