"""How far a linkage leaves its bodies from the key poses, as E_acc measures it (the
multi-pose paper's Eq. 10, the outlines' vertices with the moving joints); the crank angle at
which it meets each pose best; and a fit of a linkage to the key poses by that measure, the
polish of a type that cannot meet all of them (`fit_to_poses`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.defects import carry, order_ok
from linkwright.synthesis.synth.fit import hold_piece, normal_equations, solve_spd
from linkwright.synthesis.synth.jit import jit, leaf
from linkwright.synthesis.synth.mechanisms.base import FamilyArrays
from linkwright.synthesis.synth.problem import Checks, Scene
from linkwright.synthesis.synth.stepper import N_CONSTS, body_poses, place, prepare_into
from linkwright.synthesis.synth.threads import run_chunks

# Choosing the crank angle at each key pose (`best_pose_angles`): Newton steps of at most
# _STEP_RAD, within _REACH_RAD of the angle the fit gave, central differences _DIFF_RAD
# apart; a pose whose misfit (the sum of squared errors / d^2) is below MET is met (errors
# of 1e-7 d and less) and left as it is.
_STEP_RAD = 0.1
_REACH_RAD = 0.35
_DIFF_RAD = 1e-5
_ITERATIONS = 6
MET = 1e-14
# The fit to the key poses (`_fit_one`): Levenberg-Marquardt iterations, the largest step
# and the forward differences as fractions of the mean d, and the relative decrease below
# which it has converged.
FIT_ITERATIONS = 20
FIT_STEP_D = 0.1
_FIT_DIFF_D = 1e-6
_FIT_MIN_DECREASE = 1e-4


class Placement(NamedTuple):
    """A linkage as the measure reads it: its joints at the first pose ``xy (J, 2)``, its
    steps' constants ``consts (S, N_CONSTS)`` (`stepper.prepare`), its joints carried by the
    input poses ``wanted (N, J, 2)``; and scratch, ``joints (J, 2)`` (the ground joints
    set) and ``frame (K, 4)``."""

    xy: FloatArray
    consts: FloatArray
    wanted: FloatArray
    joints: FloatArray
    frame: FloatArray


@leaf
def n_terms(fam: FamilyArrays, scene: Scene) -> int:
    """Residuals per pose of `pose_residuals`: x and y of each moving joint and vertex."""
    return 2 * (fam.moving.size + scene.bodies.xy.shape[0])


@leaf
def pose_residuals(
    joints: FloatArray,
    wanted: FloatArray,
    frame: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    n: int,
    out: FloatArray,
) -> float:
    """E_acc's terms at pose n into ``out (n_terms,)``, and their sum of squares: the error
    / d of each moving joint of ``joints (J, 2)`` from ``wanted (J, 2)`` (where input pose
    n carries it), then of each outline vertex of the bodies at ``frame (K, 4)`` from input
    pose n's; d of the joint's (the vertex's) body."""
    poses, d, bodies = scene.poses, scene.d, scene.bodies
    row = 0
    for q in range(fam.moving.size):
        j = fam.moving[q]
        dj = d[fam.joint_body[j]]
        out[row] = (joints[j, 0] - wanted[j, 0]) / dj
        out[row + 1] = (joints[j, 1] - wanted[j, 1]) / dj
        row += 2
    for k in range(poses.shape[0]):
        x, y, c, s = frame[k, 0], frame[k, 1], frame[k, 2], frame[k, 3]
        xi, yi, ti = poses[k, n, 0], poses[k, n, 1], poses[k, n, 2]
        ci, si = math.cos(ti), math.sin(ti)
        for v in range(bodies.start[k], bodies.start[k + 1]):
            px, py = bodies.xy[v, 0], bodies.xy[v, 1]
            out[row] = ((x + c * px - s * py) - (xi + ci * px - si * py)) / d[k]
            out[row + 1] = ((y + s * px + c * py) - (yi + si * px + ci * py)) / d[k]
            row += 2
    total = 0.0
    for r in range(row):
        total += out[r] * out[r]
    return total


@leaf
def _pose_rows(
    theta: float, fam: FamilyArrays, scene: Scene, at: Placement, n: int, rows: FloatArray
) -> float:
    """`pose_residuals` of pose n into ``rows`` with the linkage of ``at`` at crank angle
    theta; their sum of squares, inf where a loop does not close."""
    ok, _ = place(fam.steps, at.consts, theta, at.joints, False)
    if not ok:
        return math.inf
    body_poses(at.joints, at.xy, fam.body_ref, scene.poses[:, 0], at.frame)
    return pose_residuals(at.joints, at.wanted[n], at.frame, fam, scene, n, rows)


@leaf
def best_pose_angles(
    at: Placement,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    angles: FloatArray,
    found: FloatArray,
    out: FloatArray,
) -> None:
    """Move each pose angle after the first (``angles (N,)``, in place) to the crank angle
    nearby at which the linkage meets that pose best, by E_acc's measure.

    A candidate's angles are where its crank tip is carried to. Where it is fitted exactly,
    the whole linkage meets the pose there; where it is not (more poses than its type
    meets, or poses moved from the input), the rest of the linkage lags or leads the crank,
    and a stop a little before or after meets the pose better: by Newton's method on the
    misfit, each step at most `_STEP_RAD` and kept only if it lowers the misfit. The first
    pose is met exactly by construction. Angles that would no longer be in order stay as
    they were. Scratch: ``found (N,)``, ``out (n_terms,)``.
    """
    n_poses = angles.size
    found[0] = angles[0]
    h = _DIFF_RAD
    for n in range(1, n_poses):
        theta = angles[n]
        e0 = _pose_rows(theta, fam, scene, at, n, out)
        for _ in range(_ITERATIONS):
            if not e0 > MET:
                break
            ep = _pose_rows(theta + h, fam, scene, at, n, out)
            em = _pose_rows(theta - h, fam, scene, at, n, out)
            if not (math.isfinite(ep) and math.isfinite(em)):
                break
            slope, bend = (ep - em) / (2.0 * h), (ep - 2.0 * e0 + em) / (h * h)
            step = -slope / bend if bend > 0.0 else -math.copysign(_STEP_RAD, slope)
            step = min(_STEP_RAD, max(-_STEP_RAD, step))
            moved = False
            for _halving in range(4):
                trial = theta + step
                if abs(trial - angles[n]) <= _REACH_RAD:
                    e1 = _pose_rows(trial, fam, scene, at, n, out)
                    if e1 < e0:
                        theta, e0, moved = trial, e1, True
                        break
                step *= 0.5
            if not moved or abs(step) < h:
                break
        found[n] = theta
    if order_ok(found, checks.min_pose_step_rad):
        for n in range(1, n_poses):
            angles[n] = found[n]


@leaf
def _fit_residuals(
    x: FloatArray, phi: float, scale: float, fam: FamilyArrays, scene: Scene, at: Placement,
    res: FloatArray,
) -> float:  # fmt: skip
    """E_acc's terms of the linkage ``x`` (`_fit_one`'s layout; ``phi`` the guide angle of
    a family without a slider, which x does not hold) at every pose after the first into
    ``res ((N - 1) * n_terms,)``; their sum of squares, inf where a loop does not close.
    The linkage's state into ``at``."""
    n_joints, n_poses = at.xy.shape[0], scene.poses.shape[1]
    for j in range(n_joints):
        at.xy[j, 0], at.xy[j, 1] = x[2 * j], x[2 * j + 1]
        at.joints[j, 0], at.joints[j, 1] = x[2 * j], x[2 * j + 1]
    o = 2 * n_joints
    if fam.slider_joint >= 0:
        phi = x[o] / scale
        o += 1
    prepare_into(fam.steps, at.xy, math.cos(phi), math.sin(phi), at.consts)
    carry(at.xy, scene.poses, fam.joint_body, at.wanted)
    per = n_terms(fam, scene)
    total = 0.0
    for n in range(1, n_poses):
        rows = res[(n - 1) * per : n * per]
        total += _pose_rows(x[o + n - 1] / scale, fam, scene, at, n, rows)
    return total


@jit
def _fit_one(
    xy0: FloatArray,
    phi0: float,
    angles: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    path_xy: FloatArray,
    path_phi: FloatArray,
) -> int:
    """Fit one linkage ``xy0 (J, 2)``, ``phi0`` to the input poses by E_acc's measure, from
    its crank angles at the poses ``angles (N,)`` (its `Evaluation`'s); the linkages it
    passes on the way into ``path_xy (C, J, 2)`` and ``path_phi (C,)``; return how many.

    The variables are the joints, the guide's angle and the crank angle at every pose after
    the first, angles as arcs of the mean d (so that a unit step moves everything about
    alike); the residuals those of `pose_residuals` at those poses (the first is met by
    construction). Levenberg-Marquardt, the Jacobian by forward differences (a pose's crank
    angle moves that pose's rows only), no variable moving more than `FIT_STEP_D` d in a
    step. The fit to the poses alone knows nothing of the hard constraints, and its end can
    break one that a linkage on the way still keeps: the path is the linkage after the
    1st, 2nd, 4th, 8th ... accepted step, and the last. A linkage that meets the poses
    already has none.
    """
    n_joints, n_poses = xy0.shape[0], scene.poses.shape[1]
    slider = fam.slider_joint >= 0
    scale = scene.d_ref
    per = n_terms(fam, scene)
    n_res = (n_poses - 1) * per
    n_xy = 2 * n_joints + (1 if slider else 0)
    n_var = n_xy + n_poses - 1
    at = Placement(
        xy0.copy(),
        np.empty((fam.steps.shape[0], N_CONSTS)),
        np.empty((n_poses, n_joints, 2)),
        xy0.copy(),
        np.empty((scene.poses.shape[0], 4)),
    )
    res, trial_res = np.empty(n_res), np.empty(n_res)
    x = np.empty(n_var)
    for j in range(n_joints):
        x[2 * j], x[2 * j + 1] = xy0[j, 0], xy0[j, 1]
    if slider:
        x[2 * n_joints] = phi0 * scale
    for n in range(1, n_poses):
        x[n_xy + n - 1] = angles[n] * scale
    # The locked joints where their pivot locks keep them (every joint j at x[2 * j]).
    every = np.arange(n_joints)
    hold_piece(x, np.zeros((0, n_var)), every, n_joints, fam.lock_kind, fam.lock_xy)
    met = MET * (n_poses - 1)
    cost = _fit_residuals(x, phi0, scale, fam, scene, at, res)
    if not (cost > met and math.isfinite(cost)):
        return 0
    jac = np.zeros((n_res, n_var))
    hess, low = np.empty((n_var, n_var)), np.empty((n_var, n_var))
    grad, step, y, x_new = np.empty(n_var), np.empty(n_var), np.empty(n_var), np.empty(n_var)
    h = _FIT_DIFF_D * scale
    radius = FIT_STEP_D * scale
    lam = -1.0
    fresh = False  # whether jac is of the current x
    accepted = kept = 0
    mark = 1  # the next accepted step to keep
    for _ in range(FIT_ITERATIONS):
        if not fresh:
            if not _fit_jacobian(x, phi0, scale, n_xy, h, fam, scene, at, res, trial_res, jac):
                break
            hold_piece(x, jac, every, n_joints, fam.lock_kind, fam.lock_xy)
            normal_equations(jac, res, hess, grad)
            if lam < 0.0:
                trace = 0.0
                for a in range(n_var):
                    trace += hess[a, a]
                lam = 1e-3 * trace / n_var + 1e-12
            fresh = True
        for a in range(n_var):
            hess[a, a] += lam
        solved = solve_spd(hess, grad, step, low, y)
        for a in range(n_var):
            hess[a, a] -= lam
        if not solved:
            lam *= 4.0
            continue
        longest = 0.0
        for a in range(n_var):
            longest = max(longest, abs(step[a]))
        shrink = min(1.0, radius / longest) if longest > 0.0 else 1.0
        for a in range(n_var):
            x_new[a] = x[a] + shrink * step[a]
        hold_piece(x_new, jac[:0], every, n_joints, fam.lock_kind, fam.lock_xy)
        cost_new = _fit_residuals(x_new, phi0, scale, fam, scene, at, trial_res)
        if cost_new < cost:
            decrease = (cost - cost_new) / cost
            x[:] = x_new
            res[:] = trial_res
            cost = cost_new
            fresh = False
            lam /= 3.0
            accepted += 1
            done = decrease < _FIT_MIN_DECREASE or not cost > met
            if accepted == mark or done:
                _keep(x, n_joints, slider, scale, phi0, path_xy[kept], path_phi, kept)
                kept += 1
                mark *= 2
            if done or kept == path_phi.size:
                return kept
        else:
            lam *= 4.0
            if lam > 1e10:
                break
    if accepted and accepted != mark // 2:  # the last step is not kept yet
        _keep(x, n_joints, slider, scale, phi0, path_xy[kept], path_phi, kept)
        kept += 1
    return kept


@leaf
def _fit_jacobian(
    x: FloatArray, phi: float, scale: float, n_xy: int, h: float, fam: FamilyArrays,
    scene: Scene, at: Placement, res: FloatArray, trial: FloatArray, jac: FloatArray,
) -> bool:  # fmt: skip
    """``jac`` of `_fit_residuals` at ``x`` (whose residuals are ``res``, and whose state
    ``at`` holds) by forward differences of h; False where a loop does not close."""
    n_poses = scene.poses.shape[1]
    per = n_terms(fam, scene)
    jac[:, :] = 0.0
    # The crank angles first, while ``at`` holds the state of x itself.
    for n in range(1, n_poses):
        lo = (n - 1) * per
        rows = trial[lo : lo + per]
        if not math.isfinite(_pose_rows((x[n_xy + n - 1] + h) / scale, fam, scene, at, n, rows)):
            return False
        for r in range(per):
            jac[lo + r, n_xy + n - 1] = (rows[r] - res[lo + r]) / h
    for v in range(n_xy):
        x[v] += h
        moved = _fit_residuals(x, phi, scale, fam, scene, at, trial)
        x[v] -= h
        if not math.isfinite(moved):
            return False
        for r in range(res.size):
            jac[r, v] = (trial[r] - res[r]) / h
    return True


@leaf
def _keep(
    x: FloatArray,
    n_joints: int,
    slider: bool,
    scale: float,
    phi0: float,
    out_xy: FloatArray,
    out_phi: FloatArray,
    i: int,
) -> None:
    """The joints of ``x`` into ``out_xy (J, 2)``, its guide angle into ``out_phi[i]``."""
    for j in range(n_joints):
        out_xy[j, 0], out_xy[j, 1] = x[2 * j], x[2 * j + 1]
    out_phi[i] = x[2 * n_joints] / scale if slider else phi0


@jit
def fit_to_poses_batch(
    xy: FloatArray,
    phi: FloatArray,
    angles: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    path_xy: FloatArray,
    path_phi: FloatArray,
    kept: np.ndarray,
) -> None:
    """`_fit_one` for every linkage of ``xy (S, J, 2)``, ``phi (S,)`` from its crank angles
    ``angles (S, N)``: its path into ``path_xy (S, C, J, 2)``, ``path_phi (S, C)``, and how
    long it is into ``kept (S,)``."""
    for s in range(xy.shape[0]):
        kept[s] = _fit_one(xy[s], phi[s], angles[s], fam, scene, path_xy[s], path_phi[s])


# Linkages kept of one fit's path: after the 1st, 2nd, 4th, 8th and 16th step, and the last.
PATH = 6


def fit_to_poses(
    scene: Scene,
    fam: FamilyArrays,
    xy: FloatArray,
    phi: FloatArray,
    angles: FloatArray,
    jobs: int,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Linkages ``xy (S, J, 2)``, ``phi (S,)`` with crank angles ``angles (S, N)`` at the
    poses, fitted to the input poses by E_acc's measure (`_fit_one`), on ``jobs`` threads:
    the joints ``(P, J, 2)`` and guide angles ``(P,)`` of the linkages on the fits' paths,
    and the linkage ``(P,)`` each path started from."""
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    phi = np.ascontiguousarray(phi, dtype=np.float64)
    angles = np.ascontiguousarray(angles, dtype=np.float64)
    n = len(xy)
    path_xy = np.empty((n, PATH, *xy.shape[1:]))
    path_phi = np.empty((n, PATH))
    kept = np.zeros(n, dtype=np.int64)

    def work(lo: int, hi: int) -> None:
        fit_to_poses_batch(
            xy[lo:hi],
            phi[lo:hi],
            angles[lo:hi],
            fam,
            scene,
            path_xy[lo:hi],
            path_phi[lo:hi],
            kept[lo:hi],
        )

    run_chunks(work, n, jobs, chunk=8)
    on = np.arange(PATH)[None, :] < kept[:, None]
    return path_xy[on], path_phi[on], np.nonzero(on)[0]
