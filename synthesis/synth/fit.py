"""E_rigid (the multi-pose paper's Eq. 3 and 5) minimised per candidate and per independent
piece by a compiled Levenberg-Marquardt with analytic Jacobians.

Residuals, for every rigid pair (m, n) of a piece and every pose i >= 2:
(|m^i - n^i| - |m^1 - n^1|) / d, where a joint of body k is carried to pose i by
T_k^i (T_k^1)^-1 (Eq. 3's map); for a joint q on a guide of direction u = (cos phi, sin phi):
cross(q^i - q^1, u) / d (Eq. 5). Dividing by d makes convergence independent of units.

Eq. 3 differences squared lengths. Those residuals shrink with the bar's length, so
least squares through poses no bar meets exactly slides bars short: fitted so, about half
the four-bars drawn for five perturbed poses collapsed a bar onto a pole (the degenerate
test's rejects). A difference of lengths weighs every bar alike, and has the same zeros.

A ternary rocker of the K-body chain ties three frames (the ground or body k - 1, body k,
body k + 1). Its dyad on the two lower frames is fitted first, like any four-bar's rocker;
the rocker's motion is then known, and its joint on the top frame must ride with it. With
the first and last poses of the top body held, that joint is the pole of the top body's
displacement against the rocker from the first pose to the last, and the top body's
intermediate poses (`FamilyArrays.comp_free`) are moved to the nearest, over the body's
outline, that carry the joint with the rocker (`_attach`). The fit is then exact, and
E_acc scores how far those poses are from the input.

A K-body chain fits a few dozen pieces per candidate (each unit up to `comp_tries`
starts), so the kernels below `fit_batch` allocate nothing: it allocates one scratch
buffer (`candidate_work_size` floats) and each level carves its arrays from it.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.defects import NONE, carry, loop_defect, order_ok, pose_angles
from linkwright.synthesis.synth.geom import CLEAR, Polygons, at_least, at_most
from linkwright.synthesis.synth.jit import jit, leaf
from linkwright.synthesis.synth.mechanisms.base import LOCK_POINT, LOCK_SEGMENT, FamilyArrays
from linkwright.synthesis.synth.stepper import N_CONSTS, place, prepare_into

ITERATIONS = 40
# A step that lowers E_rigid by less than this fraction has converged: what is left to gain
# is far below what the later checks (which re-measure the linkage) can tell apart.
_MIN_RELATIVE_DECREASE = 1e-6
# Residuals are length changes over d: 1e-20 is a link length steady to about 1e-10 d, an
# exact solution for every purpose.
_EXACT_COST = 1e-20
# A fit keeps its joints this many times the degenerate test's least spacing apart, so that
# what it settles on passes the test with room to spare.
_KEEP_OUT = 1.25
# A bar shorter than this [mm] counts as this long in the residuals' derivatives.
_TINY = 1e-12


@leaf
def hold_joint(kind: int, ends: FloatArray, x: FloatArray, o: int) -> None:
    """Put the joint ``x[o], x[o + 1]`` where its pivot lock (`FamilyArrays.lock_kind`)
    keeps it: on the point, or at the nearest point of the segment ``ends (2, 2)``."""
    if kind == LOCK_POINT:
        x[o], x[o + 1] = ends[0, 0], ends[0, 1]
    elif kind == LOCK_SEGMENT:
        ex, ey = ends[1, 0] - ends[0, 0], ends[1, 1] - ends[0, 1]
        t = ((x[o] - ends[0, 0]) * ex + (x[o + 1] - ends[0, 1]) * ey) / (ex * ex + ey * ey)
        t = min(1.0, max(0.0, t))
        x[o], x[o + 1] = ends[0, 0] + t * ex, ends[0, 1] + t * ey


@leaf
def hold_columns(kind: int, ends: FloatArray, jac: FloatArray, o: int) -> None:
    """Keep only the moves a joint's pivot lock allows in its Jacobian columns ``o, o + 1``
    of ``jac (M, V)``: none for a point, along the segment ``ends (2, 2)`` for a segment.

    With the columns so, the damped normal equations give the joint a step along what
    the lock allows and exactly none across it (their gradient has no component there);
    `hold_joint` after each step only removes rounding and the segment's ends.
    """
    if kind == LOCK_POINT:
        for r in range(jac.shape[0]):
            jac[r, o], jac[r, o + 1] = 0.0, 0.0
    elif kind == LOCK_SEGMENT:
        ex, ey = ends[1, 0] - ends[0, 0], ends[1, 1] - ends[0, 1]
        length = math.hypot(ex, ey)
        ux, uy = ex / length, ey / length
        for r in range(jac.shape[0]):
            along = jac[r, o] * ux + jac[r, o + 1] * uy
            jac[r, o], jac[r, o + 1] = along * ux, along * uy


@leaf
def hold_piece(
    x: FloatArray,
    jac: FloatArray,
    joints: np.ndarray,
    n_vars: int,
    lock_kind: np.ndarray,
    lock_xy: FloatArray,
) -> None:
    """`hold_joint` on each fitted joint of a piece in ``x``, and `hold_columns` on its
    columns of ``jac`` (a step not yet evaluated passes one of no rows): the joints
    ``joints[:n_vars]``, joint ``joints[lj]`` at ``x[2 * lj]``."""
    for lj in range(n_vars):
        j = joints[lj]
        hold_joint(lock_kind[j], lock_xy[j], x, 2 * lj)
        hold_columns(lock_kind[j], lock_xy[j], jac, 2 * lj)


@leaf
def _joint_xy(
    x: FloatArray, xy: FloatArray, joints: np.ndarray, n_vars: int, lj: int
) -> tuple[float, float]:
    """A piece's joint lj at the first pose: a variable (from x) or held (from xy)."""
    if lj < n_vars:
        return x[2 * lj], x[2 * lj + 1]
    return xy[joints[lj], 0], xy[joints[lj], 1]


@leaf
def _frames(targets: FloatArray, out: FloatArray) -> None:
    """Each body's poses ``targets (K, N, 3)`` as ``out (K, N, 4)``: x, y, and the cos and
    sin of the turn from the first pose (computed once per fit, not per residual)."""
    for b in range(targets.shape[0]):
        t1 = targets[b, 0, 2]
        for i in range(targets.shape[1]):
            out[b, i, 0], out[b, i, 1] = targets[b, i, 0], targets[b, i, 1]
            out[b, i, 2] = math.cos(targets[b, i, 2] - t1)
            out[b, i, 3] = math.sin(targets[b, i, 2] - t1)


@leaf
def _place_joints(
    x: FloatArray,
    xy: FloatArray,
    frames: FloatArray,
    joint_body: np.ndarray,
    joints: np.ndarray,
    n_joints: int,
    n_vars: int,
    i: int,
    out: FloatArray,
) -> None:
    """Each of the piece's joints at pose i (0-based, >= 1) and how it moves there.

    frames: `_frames` of the poses. out ``(3, 6)`` per joint: world x, y; rotation cos,
    sin (of pose i against pose 1); (u, v) = joint - frame origin at pose 1.
    """
    for lj in range(n_joints):
        jx, jy = _joint_xy(x, xy, joints, n_vars, lj)
        b = joint_body[joints[lj]]
        if b < 0:
            out[lj, 0], out[lj, 1], out[lj, 2], out[lj, 3] = jx, jy, 1.0, 0.0
            out[lj, 4], out[lj, 5] = 0.0, 0.0
            continue
        x1, y1 = frames[b, 0, 0], frames[b, 0, 1]
        xi, yi, c, s = frames[b, i, 0], frames[b, i, 1], frames[b, i, 2], frames[b, i, 3]
        u, v = jx - x1, jy - y1
        out[lj, 0], out[lj, 1] = xi + c * u - s * v, yi + s * u + c * v
        out[lj, 2], out[lj, 3], out[lj, 4], out[lj, 5] = c, s, u, v


@leaf
def _residuals(
    x: FloatArray,
    xy: FloatArray,
    frames: FloatArray,
    joint_body: np.ndarray,
    joints: np.ndarray,
    n_joints: int,
    n_vars: int,
    pairs: np.ndarray,
    n_pairs: int,
    line: int,
    d: float,
    keep: FloatArray,
    n_keep: int,
    spacing: float,
    res: FloatArray,
    jac: FloatArray,
    at: FloatArray,
) -> float:
    """Fill ``res (M,)`` and ``jac (M, V)`` at ``x (V,)``; return the sum of squares.

    x: the piece's fitted joints (2 each), then the guide angle if it has one; its held
    joints are read from ``xy``; frames: `_frames` of the poses. at: ``(3, 6)`` scratch.

    After the rigidity rows, the keep-out rows: for each fitted joint and each of the
    ``keep[:n_keep]`` joints placed before (and each other fitted joint),
    max(0, spacing - distance) / d. Where a placed joint moves as a fitted one could (a
    rocker's pin, seen from the body it rides on), putting the two together is an exact
    answer the degenerate test rejects, and the one least squares finds most often.
    """
    n_poses = frames.shape[1]
    jac[:, :] = 0.0
    phi_var = 2 * n_vars
    row = 0
    total = 0.0
    for i in range(1, n_poses):
        _place_joints(x, xy, frames, joint_body, joints, n_joints, n_vars, i, at)
        for p in range(n_pairs):
            m, n = pairs[p, 0], pairs[p, 1]
            ex, ey = at[m, 0] - at[n, 0], at[m, 1] - at[n, 1]
            mx, my = _joint_xy(x, xy, joints, n_vars, m)
            nx, ny = _joint_xy(x, xy, joints, n_vars, n)
            e1x, e1y = mx - nx, my - ny
            li = max(math.sqrt(ex * ex + ey * ey), _TINY)
            l1 = max(math.sqrt(e1x * e1x + e1y * e1y), _TINY)
            r = (li - l1) / d
            res[row] = r
            total += r * r
            # The chain rule through m^i = R_m (m - o) + o_i: R_m^T e^i / |e^i| - e^1 / |e^1|.
            for side in range(2):
                q, sign = (m, 1.0) if side == 0 else (n, -1.0)
                c, s = at[q, 2], at[q, 3]
                if q < n_vars:
                    jac[row, 2 * q] += sign * ((c * ex + s * ey) / li - e1x / l1) / d
                    jac[row, 2 * q + 1] += sign * ((-s * ex + c * ey) / li - e1y / l1) / d
            row += 1
        if line >= 0:
            qx, qy, phi = x[2 * line], x[2 * line + 1], x[phi_var]
            c, s = at[line, 2], at[line, 3]
            ax, ay = at[line, 0] - qx, at[line, 1] - qy
            ux, uy = math.cos(phi), math.sin(phi)
            r = (ax * uy - ay * ux) / d
            res[row] = r
            total += r * r
            # d r / d q = (R - I)^T (uy, -ux) / d
            jac[row, 2 * line] = ((c - 1.0) * uy - s * ux) / d
            jac[row, 2 * line + 1] = (-s * uy - (c - 1.0) * ux) / d
            jac[row, phi_var] = (ax * ux + ay * uy) / d
            row += 1
    clear2 = (CLEAR * spacing) ** 2
    for lj in range(n_vars):
        jx, jy = x[2 * lj], x[2 * lj + 1]
        for o in range(n_keep + n_vars):
            if o >= n_keep and o - n_keep <= lj:
                continue  # each pair of fitted joints once
            if o < n_keep:
                ox, oy = keep[o, 0], keep[o, 1]
            else:
                ox, oy = x[2 * (o - n_keep)], x[2 * (o - n_keep) + 1]
            if (jx - ox) ** 2 + (jy - oy) ** 2 > clear2:
                res[row] = 0.0  # farther than the spacing: the row is zero, as below
                row += 1
                continue
            gap = max(math.hypot(jx - ox, jy - oy), _TINY)
            r = max(0.0, spacing - gap) / d
            res[row] = r
            total += r * r
            if r > 0.0:
                ex, ey = (jx - ox) / (gap * d), (jy - oy) / (gap * d)
                jac[row, 2 * lj] -= ex
                jac[row, 2 * lj + 1] -= ey
                if o >= n_keep:
                    jac[row, 2 * (o - n_keep)] += ex
                    jac[row, 2 * (o - n_keep) + 1] += ey
            row += 1
    return total


@leaf
def normal_equations(jac: FloatArray, res: FloatArray, hess: FloatArray, grad: FloatArray) -> None:
    """The Gauss-Newton system of residuals ``res (M,)`` with Jacobian ``jac (M, V)``:
    ``hess (V, V)`` = J^T J and ``grad (V,)`` = -J^T r."""
    n_res, n_vars = jac.shape
    for a in range(n_vars):
        g = 0.0
        for r in range(n_res):
            g += jac[r, a] * res[r]
        grad[a] = -g
        for b in range(a + 1):
            h = 0.0
            for r in range(n_res):
                h += jac[r, a] * jac[r, b]
            hess[a, b] = h
            hess[b, a] = h


@leaf
def solve_spd(
    a: FloatArray, b: FloatArray, out: FloatArray, low: FloatArray, y: FloatArray
) -> bool:
    """Solve a x = b for a small symmetric positive definite ``a (V, V)`` by Cholesky;
    low ``(V, V)`` and y ``(V,)`` scratch."""
    n = b.size
    for i in range(n):
        for j in range(i + 1):
            acc = a[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                low[i, i] = math.sqrt(acc)
            else:
                low[i, j] = acc / low[j, j]
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= low[i, k] * y[k]
        y[i] = acc / low[i, i]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k, i] * out[k]
        out[i] = acc / low[i, i]
    return True


@leaf
def _levenberg_marquardt(
    x: FloatArray,
    xy: FloatArray,
    frames: FloatArray,
    joint_body: np.ndarray,
    joints: np.ndarray,
    n_joints: int,
    n_vars_joints: int,
    pairs: np.ndarray,
    n_pairs: int,
    line: int,
    d: float,
    keep: FloatArray,
    n_keep: int,
    spacing: float,
    n_res: int,
    iterations: int,
    lock_kind: np.ndarray,
    lock_xy: FloatArray,
    work: FloatArray,
) -> float:
    """Minimise the piece's sum of squares from ``x`` (updated in place); return it.

    Damping by a multiple of the identity (not of diag(J^T J)) keeps the under-determined
    systems (a four-bar dyad through three poses) well posed: the step is the least-norm
    one, so a joint moves no further from its start than the equations
    require.

    work: scratch of at least `_lm_work_size(n_res, x.size)` floats: the kernel allocates
    nothing (a sampled candidate fits up to a few dozen pieces, each once per start).
    """
    n_vars = x.size
    m, v2 = n_res * n_vars, n_vars * n_vars
    res, res_new = work[:n_res], work[n_res : 2 * n_res]
    o = 2 * n_res
    jac, jac_new = (
        work[o : o + m].reshape((n_res, n_vars)),
        work[o + m : o + 2 * m].reshape((n_res, n_vars)),
    )
    o += 2 * m
    low, hess = (
        work[o : o + v2].reshape((n_vars, n_vars)),
        work[o + v2 : o + 2 * v2].reshape((n_vars, n_vars)),
    )
    o += 2 * v2
    y, grad = work[o : o + n_vars], work[o + n_vars : o + 2 * n_vars]
    step, x_new = work[o + 2 * n_vars : o + 3 * n_vars], work[o + 3 * n_vars : o + 4 * n_vars]
    o += 4 * n_vars
    at = work[o : o + 18].reshape((3, 6))
    no_rows = jac[:0]
    hold_piece(x, no_rows, joints, n_vars_joints, lock_kind, lock_xy)
    cost = _residuals(
        x,
        xy,
        frames,
        joint_body,
        joints,
        n_joints,
        n_vars_joints,
        pairs,
        n_pairs,
        line,
        d,
        keep,
        n_keep,
        spacing,
        res,
        jac,
        at,
    )
    hold_piece(x, jac, joints, n_vars_joints, lock_kind, lock_xy)
    if cost == 0.0:
        return cost
    hess_scale = 0.0
    for r in range(n_res):
        for v in range(n_vars):
            hess_scale += jac[r, v] * jac[r, v]
    hess_scale /= n_vars
    lam = 1e-3 * hess_scale + 1e-12
    for _ in range(iterations):
        normal_equations(jac, res, hess, grad)
        for a in range(n_vars):
            hess[a, a] += lam
        if not solve_spd(hess, grad, step, low, y):
            lam *= 4.0
            continue
        for v in range(n_vars):
            x_new[v] = x[v] + step[v]
        hold_piece(x_new, no_rows, joints, n_vars_joints, lock_kind, lock_xy)
        cost_new = _residuals(
            x_new,
            xy,
            frames,
            joint_body,
            joints,
            n_joints,
            n_vars_joints,
            pairs,
            n_pairs,
            line,
            d,
            keep,
            n_keep,
            spacing,
            res_new,
            jac_new,
            at,
        )
        hold_piece(x_new, jac_new, joints, n_vars_joints, lock_kind, lock_xy)
        if cost_new < cost:
            decrease = (cost - cost_new) / cost
            for v in range(n_vars):
                x[v] = x_new[v]
            for r in range(n_res):
                res[r] = res_new[r]
                for v in range(n_vars):
                    jac[r, v] = jac_new[r, v]
            cost = cost_new
            # The floor keeps J^T J + lam I invertible when the system is under-determined.
            lam = max(lam / 3.0, 1e-9 * hess_scale + 1e-15)
            if decrease < _MIN_RELATIVE_DECREASE or cost < _EXACT_COST:
                break
        else:
            lam *= 4.0
            if lam > 1e10 * hess_scale + 1.0:
                break
    return cost


@leaf
def _piece_shape(c: int, arrays: FamilyArrays) -> tuple[int, int]:
    """How many joints and rigid pairs piece c has (its rows are -1 padded)."""
    n_joints = 0
    while n_joints < 3 and arrays.comp_joints[c, n_joints] >= 0:
        n_joints += 1
    n_pairs = 0
    while n_pairs < 3 and arrays.comp_pairs[c, n_pairs, 0] >= 0:
        n_pairs += 1
    return n_joints, n_pairs


@leaf
def _piece_vector(c: int, xy: FloatArray, phi: float, arrays: FamilyArrays, x: FloatArray) -> None:
    """The variables of piece c into ``x``, laid out as `_residuals` reads them."""
    n_vars = arrays.comp_vars[c]
    for lj in range(n_vars):
        j = arrays.comp_joints[c, lj]
        x[2 * lj], x[2 * lj + 1] = xy[j, 0], xy[j, 1]
    if arrays.comp_line[c] >= 0:
        x[2 * n_vars] = phi


@leaf
def _world(xy: FloatArray, targets: FloatArray, b: int, j: int, i: int) -> tuple[float, float]:
    """Joint j (of body b, -1 the ground) carried to pose i."""
    if b < 0:
        return xy[j, 0], xy[j, 1]
    x0, y0, t0 = targets[b, 0, 0], targets[b, 0, 1], targets[b, 0, 2]
    c, s = math.cos(targets[b, i, 2] - t0), math.sin(targets[b, i, 2] - t0)
    u, v = xy[j, 0] - x0, xy[j, 1] - y0
    return targets[b, i, 0] + c * u - s * v, targets[b, i, 1] + s * u + c * v


@leaf
def _attach(
    c: int, xy: FloatArray, targets: FloatArray, arrays: FamilyArrays, outline: Polygons, d: float
) -> float:
    """The attachment piece c: its one fitted joint f, on body b = ``comp_free[c]``, riding
    the rocker of its two held joints; return its E_rigid / d^4.

    The rocker moves h1 to h1^i and turns by alpha^i at pose i. With b's first and last
    poses held, f is the point P of b (in b's frame) that the last pose and the rocker put
    in the same place: (R(theta^N) - R(alpha^N + theta^1)) P = h1^N + R(alpha^N)(t^1 - h1^1)
    - t^N, for b's poses (t, theta). Each intermediate pose of b then turns about f's
    place on the rocker to the angle nearest its own over b's outline (a Procrustes fit
    with one point fixed): theta = atan2(sum a x e, sum a . e), a = v - P and e = (the
    pose's vertex v) - (f's place), v over the outline. No pole (b translating against the
    rocker) leaves f not finite, for the degenerate test.
    """
    n_poses = targets.shape[1]
    f, h1, h2 = arrays.comp_joints[c, 0], arrays.comp_joints[c, 1], arrays.comp_joints[c, 2]
    b, b1, b2 = arrays.comp_free[c], arrays.joint_body[h1], arrays.joint_body[h2]
    last = n_poses - 1
    h1x, h1y = xy[h1, 0], xy[h1, 1]
    e0x, e0y = xy[h2, 0] - h1x, xy[h2, 1] - h1y
    # The rocker at the last pose.
    ax, ay = _world(xy, targets, b1, h1, last)
    bx, by = _world(xy, targets, b2, h2, last)
    alpha = math.atan2(e0x * (by - ay) - e0y * (bx - ax), e0x * (bx - ax) + e0y * (by - ay))
    t1x, t1y, th1 = targets[b, 0, 0], targets[b, 0, 1], targets[b, 0, 2]
    tnx, tny, thn = targets[b, last, 0], targets[b, last, 1], targets[b, last, 2]
    ca, sa = math.cos(alpha), math.sin(alpha)
    rx = ax + ca * (t1x - h1x) - sa * (t1y - h1y) - tnx
    ry = ay + sa * (t1x - h1x) + ca * (t1y - h1y) - tny
    p = math.cos(thn) - math.cos(alpha + th1)
    q = math.sin(thn) - math.sin(alpha + th1)
    det = p * p + q * q
    if not det > 1e-18:
        xy[f, 0], xy[f, 1] = math.nan, math.nan
        return math.inf
    px, py = (p * rx + q * ry) / det, (-q * rx + p * ry) / det
    c1, s1 = math.cos(th1), math.sin(th1)
    fx, fy = t1x + c1 * px - s1 * py, t1y + s1 * px + c1 * py
    xy[f, 0], xy[f, 1] = fx, fy
    for i in range(1, last):
        ax, ay = _world(xy, targets, b1, h1, i)
        bx, by = _world(xy, targets, b2, h2, i)
        alpha = math.atan2(e0x * (by - ay) - e0y * (bx - ax), e0x * (bx - ax) + e0y * (by - ay))
        ca, sa = math.cos(alpha), math.sin(alpha)
        wx = ax + ca * (fx - h1x) - sa * (fy - h1y)
        wy = ay + sa * (fx - h1x) + ca * (fy - h1y)
        ti = targets[b, i, 2]
        ci, si = math.cos(ti), math.sin(ti)
        cross, dot = 0.0, 0.0
        for v in range(outline.start[b], outline.start[b + 1]):
            vx, vy = outline.xy[v, 0], outline.xy[v, 1]
            ux, uy = vx - px, vy - py
            ex = targets[b, i, 0] + ci * vx - si * vy - wx
            ey = targets[b, i, 1] + si * vx + ci * vy - wy
            cross += ux * ey - uy * ex
            dot += ux * ex + uy * ey
        theta = math.atan2(cross, dot) if cross != 0.0 or dot != 0.0 else ti
        ct, st = math.cos(theta), math.sin(theta)
        targets[b, i, 0] = wx - (ct * px - st * py)
        targets[b, i, 1] = wy - (st * px + ct * py)
        targets[b, i, 2] = theta
    # What is left of E_rigid: the rocker's own dyad, if it is not quite rigid.
    cost = 0.0
    for h, bh in ((h1, b1), (h2, b2)):
        l0 = math.hypot(fx - xy[h, 0], fy - xy[h, 1])
        for i in range(1, n_poses):
            mx, my = _world(xy, targets, b, f, i)
            nx, ny = _world(xy, targets, bh, h, i)
            r = (math.hypot(mx - nx, my - ny) - l0) / d
            cost += r * r
    return cost


@leaf
def _fit_piece(
    c: int,
    xy: FloatArray,
    phi: float,
    targets: FloatArray,
    arrays: FamilyArrays,
    outline: Polygons,
    d: float,
    iterations: int,
    spacing: float,
    work: FloatArray,
) -> tuple[float, float]:
    """Fit piece c of E_rigid in place (its joints of ``xy``; phi if it holds the guide;
    an attachment's body's intermediate poses of ``targets``), its joints kept ``spacing``
    mm from the joints placed before and from each other; return the new phi and the
    piece's final cost. work: scratch of at least `piece_work_size` floats."""
    if arrays.comp_free[c] >= 0:
        return phi, _attach(c, xy, targets, arrays, outline, d)
    n_joints, n_pairs = _piece_shape(c, arrays)
    n_vars = arrays.comp_vars[c]
    joints = arrays.comp_joints[c]
    line = arrays.comp_line[c]
    n_x = 2 * n_vars + (1 if line >= 0 else 0)
    x = work[:n_x]
    _piece_vector(c, xy, phi, arrays, x)
    o = n_x
    keep = work[o : o + 2 * xy.shape[0]].reshape((xy.shape[0], 2))
    o += 2 * xy.shape[0]
    frames = work[o : o + targets.shape[0] * targets.shape[1] * 4].reshape(
        (targets.shape[0], targets.shape[1], 4)
    )
    o += frames.size
    _frames(targets, frames)
    n_keep = 0
    if spacing > 0.0:
        for j in range(xy.shape[0]):
            if arrays.comp_of[j] < c:  # placed before (or, at -1, known from the start)
                keep[n_keep, 0], keep[n_keep, 1] = xy[j, 0], xy[j, 1]
                n_keep += 1
    n_res = _n_residuals(n_pairs, line, targets.shape[1], n_vars, n_keep)
    cost = 0.0
    if n_res > 0:
        cost = _levenberg_marquardt(
            x,
            xy,
            frames,
            arrays.joint_body,
            joints,
            n_joints,
            n_vars,
            arrays.comp_pairs[c],
            n_pairs,
            line,
            d,
            keep,
            n_keep,
            spacing,
            n_res,
            iterations,
            arrays.lock_kind,
            arrays.lock_xy,
            work[o:],
        )
    for lj in range(n_vars):
        xy[joints[lj], 0], xy[joints[lj], 1] = x[2 * lj], x[2 * lj + 1]
    return (x[2 * n_vars] if line >= 0 else phi), cost


@leaf
def _lm_work_size(n_res: int, n_x: int) -> int:
    """Floats of scratch `_levenberg_marquardt` needs for n_res residuals of n_x variables."""
    return 2 * n_res * (1 + n_x) + 2 * n_x * n_x + 4 * n_x + 18


@leaf
def piece_work_size(n_bodies: int, n_poses: int, n_joints: int) -> int:
    """Floats of scratch `_fit_piece` needs for any piece: at most 3 joints (7 variables
    with a guide angle), 3 rigid pairs and a guide row per pose, keep-out rows against
    every joint; and the poses' frames."""
    n_x = 7
    n_res = (n_poses - 1) * 4 + 3 * n_joints + 3
    return n_x + 2 * n_joints + n_bodies * n_poses * 4 + _lm_work_size(n_res, n_x)


@leaf
def candidate_work_size(n_bodies: int, n_poses: int, n_joints: int, n_steps: int) -> int:
    """Floats of scratch `fit_candidate` needs: the carried joints, the pose angles, a copy
    of the poses, each piece's cost (at most one per joint), the joints of a sweep and the
    constants of its n_steps steps, and a piece's scratch."""
    own = n_poses * n_joints * 2 + n_poses + n_bodies * n_poses * 3 + 3 * n_joints
    own += n_steps * N_CONSTS
    return own + piece_work_size(n_bodies, n_poses, n_joints)


@leaf
def _n_residuals(n_pairs: int, line: int, n_poses: int, n_vars: int, n_keep: int) -> int:
    """Rows of `_residuals`: rigidity (and guide) per pose after the first, then keep-out."""
    rigid = (n_poses - 1) * (n_pairs + (1 if line >= 0 else 0))
    return rigid + n_vars * n_keep + n_vars * (n_vars - 1) // 2


@leaf
def _checks_at(c: int, arrays: FamilyArrays) -> bool:
    """Whether piece c completes a check: the crank's order, or some loop."""
    if arrays.order_ready == c:
        return True
    for loop in range(arrays.loop_ready.size):
        if arrays.loop_ready[loop] == c:
            return True
    return False


@leaf
def _unit_passes(
    first: int,
    last_piece: int,
    xy: FloatArray,
    phi: float,
    targets: FloatArray,
    arrays: FamilyArrays,
    tests: FloatArray,
    d_body: FloatArray,
    carried: FloatArray,
    angles: FloatArray,
    joints: FloatArray,
    consts: FloatArray,
) -> bool:
    """Whether the checks that the unit of pieces ``first..last_piece`` completes hold.

    The unit's joints at least ``tests[3]`` mm from every joint placed before or with them
    (the degenerate test); the crank's order once the crank is fitted; each loop's circuit
    and branch tests once its last piece is, and its motion: swept from the first pose angle
    to the last in steps of at most ``tests[1]`` rad, the loops so far close everywhere
    with a transmission angle of at least ``tests[2]`` rad and reach each pose within
    ``tests[4]`` times their body's d (``d_body (K,)``).

    tests: ``(5,)`` (least step between pose angles, sweep step, transmission bound, least
    joint spacing, reach); carried ``(N, J, 2)``, angles ``(N,)``, joints ``(J, 2)``,
    consts ``(S, N_CONSTS)`` for the plan's S steps: scratch.
    """
    for j in range(xy.shape[0]):
        if arrays.comp_of[j] < first or arrays.comp_of[j] > last_piece:
            continue  # not fitted in this unit
        for other in range(xy.shape[0]):
            if other != j and arrays.comp_of[other] <= last_piece:  # placed already, or now
                dx, dy = xy[j, 0] - xy[other, 0], xy[j, 1] - xy[other, 1]
                if not at_least(dx, dy, tests[3]):
                    return False
    carry(xy, targets, arrays.joint_body, carried)
    pose_angles(carried, arrays.crank, angles)
    if first <= arrays.order_ready <= last_piece and not order_ok(angles, tests[0]):
        return False
    ux, uy = math.cos(phi), math.sin(phi)
    last = -1
    for loop in range(arrays.loops.shape[0]):
        if first <= arrays.loop_ready[loop] <= last_piece:
            if loop_defect(carried, arrays, loop, loop + 1, ux, uy) != NONE:
                return False
            last = max(last, arrays.loop_step[loop])
    if last < 0:
        return True
    steps = arrays.steps[: last + 1]
    prepare_into(steps, xy, ux, uy, consts)
    for j in range(xy.shape[0]):
        joints[j, 0], joints[j, 1] = xy[j, 0], xy[j, 1]
    for i in range(angles.size - 1):
        span = angles[i + 1] - angles[i]
        n = max(1, int(math.ceil(abs(span) / tests[1])))
        for m in range(1, n + 1):
            ok, worst = place(steps, consts, angles[i] + span * m / n, joints, True)
            if not ok or worst < tests[2]:
                return False
        for k in range(last + 1):
            j = steps[k, 1]
            b = arrays.joint_body[j]
            if b >= 0:
                ex = joints[j, 0] - carried[i + 1, j, 0]
                ey = joints[j, 1] - carried[i + 1, j, 1]
                if not at_most(ex, ey, tests[4] * d_body[b]):
                    return False
    return True


@jit
def fit_candidate(
    xy: FloatArray,
    phi: float,
    targets: FloatArray,
    arrays: FamilyArrays,
    outline: Polygons,
    d: float,
    iterations: int,
    redraw_xy: FloatArray,
    redraw_phi: FloatArray,
    tests: FloatArray,
    d_body: FloatArray,
    work: FloatArray,
) -> tuple[float, float]:
    """Fit one candidate's joints ``xy (J, 2)`` (in place), guide angle ``phi`` and free
    poses (in ``targets (K, N, 3)``, in place) to its poses, piece by piece; return the new
    phi and E_rigid / d^4. outline: the bodies' outlines, in their frames (`_attach`).

    redraw_xy ``(R, J, 2)``, redraw_phi ``(R,)``: other starts for the pieces. The pieces
    are fitted in units, each ending with a piece that completes a check (and the
    attachment that rides on it, whose place that piece decides): a unit that fails its
    checks (`_unit_passes`, with ``tests``) starts again, every piece of it from the next
    of those starts (and its free poses from where they were), up to ``comp_tries`` of its
    pieces times in all; the last try stays, for the checks to reject. Once a unit has
    failed every try, the units after it are fitted from their first start alone: the
    sweep's checks make the same tests of the failed unit (on the motion between the crank
    angles where the poses are met best, not where the crank tip is carried, so nearly
    always with the same verdict), and those units' retries were most of a multi-body
    sampling's fit.

    work: scratch of at least `candidate_work_size` floats.
    """
    n_poses, n_joints = targets.shape[1], xy.shape[0]
    n_pieces = arrays.comp_joints.shape[0]
    spacing = _KEEP_OUT * tests[3]
    o = n_poses * n_joints * 2
    carried = work[:o].reshape((n_poses, n_joints, 2))
    angles = work[o : o + n_poses]
    o += n_poses
    start = work[o : o + targets.size].reshape(targets.shape)
    start[:] = targets
    o += targets.size
    costs = work[o : o + n_pieces]
    costs[:] = 0.0
    o += n_pieces
    joints = work[o : o + 2 * n_joints].reshape((n_joints, 2))
    o += 2 * n_joints
    n_steps = arrays.steps.shape[0]
    consts = work[o : o + n_steps * N_CONSTS].reshape((n_steps, N_CONSTS))
    o += n_steps * N_CONSTS
    piece_work = work[o:]
    first = 0
    checked = False
    failed = False  # some unit failed its checks at every try
    for c in range(n_pieces):
        checked = checked or _checks_at(c, arrays)
        attached_next = c + 1 < n_pieces and arrays.comp_free[c + 1] >= 0
        if c < n_pieces - 1 and (not checked or attached_next):
            continue  # the unit goes on to the next piece
        tries = 1
        if checked and not failed:
            for u in range(first, c + 1):
                tries = max(tries, min(arrays.comp_tries[u], redraw_xy.shape[0] + 1))
        passed = True
        for attempt in range(tries):
            for u in range(first, c + 1):
                if attempt > 0:
                    for lj in range(arrays.comp_vars[u]):
                        j = arrays.comp_joints[u, lj]
                        xy[j, 0] = redraw_xy[attempt - 1, j, 0]
                        xy[j, 1] = redraw_xy[attempt - 1, j, 1]
                    if arrays.comp_line[u] >= 0:
                        phi = redraw_phi[attempt - 1]
                    if arrays.comp_free[u] >= 0:
                        targets[arrays.comp_free[u]] = start[arrays.comp_free[u]]
                phi, costs[u] = _fit_piece(
                    u, xy, phi, targets, arrays, outline, d, iterations, spacing, piece_work
                )
            passed = tries == 1 or _unit_passes(
                first, c, xy, phi, targets, arrays, tests, d_body, carried, angles, joints, consts
            )
            if passed:
                break
        failed = failed or not passed
        first = c + 1
        checked = False
    return phi, float(np.sum(costs))


@jit
def fit_batch(
    xy: FloatArray,
    phi: FloatArray,
    targets: FloatArray,
    arrays: FamilyArrays,
    outline: Polygons,
    d: float,
    iterations: int,
    redraw_xy: FloatArray,
    redraw_phi: FloatArray,
    tests: FloatArray,
    d_body: FloatArray,
    cost: FloatArray,
) -> None:
    """`fit_candidate` for every candidate: ``xy (S, J, 2)``, ``phi (S,)`` and ``targets
    (S, K, N, 3)`` in place, each with its own redraws ``(S, R, J, 2)``, ``(S, R)``; the
    final costs into ``cost (S,)``."""
    n_bodies, n_poses = targets.shape[1], targets.shape[2]
    work = np.empty(candidate_work_size(n_bodies, n_poses, xy.shape[1], arrays.steps.shape[0]))
    for s in range(xy.shape[0]):
        phi[s], cost[s] = fit_candidate(
            xy[s],
            phi[s],
            targets[s],
            arrays,
            outline,
            d,
            iterations,
            redraw_xy[s],
            redraw_phi[s],
            tests,
            d_body,
            work,
        )


def rigidity_residuals(
    xy: FloatArray,
    phi: float,
    targets: FloatArray,
    arrays: FamilyArrays,
    d: float,
    keep: FloatArray | None = None,
    spacing: float = 0.0,
) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray]]:
    """Each fitted piece's variables, residuals and Jacobian at one candidate (for tests
    against finite differences, through `piece_residuals`); attachments, solved in closed
    form, are left out."""
    xs, rows, jacs = [], [], []
    for c in range(arrays.comp_joints.shape[0]):
        if arrays.comp_free[c] >= 0:
            continue
        x = np.empty(2 * int(arrays.comp_vars[c]) + (1 if arrays.comp_line[c] >= 0 else 0))
        _piece_vector(c, xy, phi, arrays, x)
        res, jac = piece_residuals(c, x, xy, targets, arrays, d, keep, spacing)
        xs.append(x)
        rows.append(res)
        jacs.append(jac)
    return xs, rows, jacs


def piece_residuals(
    c: int,
    x: FloatArray,
    xy: FloatArray,
    targets: FloatArray,
    arrays: FamilyArrays,
    d: float,
    keep: FloatArray | None = None,
    spacing: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Residuals ``(M,)`` and Jacobian ``(M, V)`` of piece c at its variables ``x (V,)``
    (its held joints read from ``xy (J, 2)``), keep-out rows against ``keep (P, 2)``."""
    n_joints, n_pairs = _piece_shape(c, arrays)
    line = int(arrays.comp_line[c])
    keep = np.zeros((0, 2)) if keep is None else np.ascontiguousarray(keep, dtype=np.float64)
    n_vars = int(arrays.comp_vars[c])
    n_res = _n_residuals(n_pairs, line, targets.shape[1], n_vars, len(keep))
    res, jac = np.empty(n_res), np.empty((n_res, x.size))
    frames = np.empty((*targets.shape[:2], 4))
    _frames(targets, frames)
    _residuals(
        np.asarray(x, dtype=np.float64),
        xy,
        frames,
        arrays.joint_body,
        arrays.comp_joints[c],
        n_joints,
        n_vars,
        arrays.comp_pairs[c],
        n_pairs,
        line,
        d,
        keep,
        len(keep),
        spacing,
        res,
        jac,
        np.empty((3, 6)),
    )
    return res, jac
