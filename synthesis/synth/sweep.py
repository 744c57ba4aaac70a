"""Compiled hard constraints and soft costs of candidate linkages (the multi-pose paper,
Sec. 5-6), one candidate at a time with an exit at its first failure, batched over candidates
on every core.

`kinematic_batch` runs the cheap checks (degenerate joints, order, circuit, branch, reach),
chooses the crank angle at which the linkage meets each pose best (`accuracy`), sweeps from
the first pose to the last (assembly, transmission angle) and scores the survivors by Eq.
10-14; `collision_batch` sweeps them again for collisions: moving
bodies against the fixed bodies and each other, links against the avoid regions. Between
two crank steps the test is continuous: a step whose ends are not far enough apart for
everything that moves in it is bisected.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth import defects
from linkwright.synthesis.synth.accuracy import (
    Placement,
    best_pose_angles,
    n_terms,
    pose_residuals,
)
from linkwright.synthesis.synth.defects import carry, loop_defect, order_ok, pose_angles
from linkwright.synthesis.synth.geom import (
    at_least,
    at_most,
    field_lower_bound,
    field_upper_bound,
    point_in_polygon,
    point_polygon_distance,
    segment_polygon_gap,
    segment_segment_dist2,
    segments_cross,
)
from linkwright.synthesis.synth.jit import jit, leaf
from linkwright.synthesis.synth.layers import layering_conflict
from linkwright.synthesis.synth.mechanisms.base import FamilyArrays
from linkwright.synthesis.synth.problem import Checks, Scene
from linkwright.synthesis.synth.stepper import body_poses, place, prepare

# Cheapest first; a candidate's `failed` code indexes this tuple (-1: it passed them all).
CONSTRAINTS = (
    "degenerate",  # two joints closer than a pin's keep-out, or the fit diverged
    "order",  # Sec. 5.1: crank angle not monotonic over the poses
    "circuit",  # Sec. 5.2: Grashof loop whose fixed-sign angles change sign between poses
    "branch",  # Sec. 5.3: non-rotatable loop whose transmission angle changes sign
    "assembly",  # a loop fails to close somewhere in the sweep (cannot move between poses)
    "reach",  # on its branch, the linkage is not where the candidate was built to be
    "transmission",  # Sec. 5.4: transmission angle below the bound somewhere in the sweep
    "collision",  # Sec. 5.5: bodies hit fixed bodies or each other; links enter avoid regions
    "layering",  # Sec. 7.2: the links' forced stacking has a cycle (`layers`)
)
COSTS = ("accuracy", "smoothness", "location", "size")
DEGENERATE, ORDER, CIRCUIT, BRANCH, ASSEMBLY, REACH, TRANSMISSION, COLLISION, LAYERING = range(9)
_FAR = 1e300


@leaf
def _degenerate(xy: FloatArray, phi: float, shortest: float) -> bool:
    if not math.isfinite(phi):
        return True
    for i in range(xy.shape[0]):
        if not (math.isfinite(xy[i, 0]) and math.isfinite(xy[i, 1])):
            return True
        for j in range(i):
            if not at_least(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1], shortest):
                return True
    return False


@leaf
def _steps_between(a0: float, a1: float, step: float) -> int:
    return max(1, int(math.ceil(abs(a1 - a0) / step - 1e-9)))


# The kinematic pass ------------------------------------------------------------------------


@jit
def kinematic_pass(
    xy: FloatArray,
    phi: float,
    targets: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    angles: FloatArray,
    costs: FloatArray,
    pose_error: FloatArray,
    stroke: FloatArray,
) -> tuple[int, float]:
    """Every check but collision, and the soft costs, for one candidate.

    xy ``(J, 2)``, phi: its joints and guide angle; targets ``(K, N, 3)`` the poses it was
    fitted to. Fills angles ``(N,)`` (the crank angle at each pose: where the linkage meets
    the input pose best near where its crank tip is carried, `accuracy.best_pose_angles`),
    and for a candidate that passes costs ``(4,)``, pose_error ``(K, N, 2)`` (origin mm,
    angle rad against the input poses) and stroke ``(2,)``. Returns the failed constraint
    (-1: none) and the worst transmission angle of the sweep.
    """
    n_poses, n_joints = targets.shape[1], xy.shape[0]
    if _degenerate(xy, phi, checks.shortest_mm):
        return DEGENERATE, 0.0
    carried = np.empty((n_poses, n_joints, 2))
    carry(xy, targets, fam.joint_body, carried)
    pose_angles(carried, fam.crank, angles)
    if not order_ok(angles, checks.min_pose_step_rad):
        return ORDER, 0.0
    ux, uy = math.cos(phi), math.sin(phi)
    defect = loop_defect(carried, fam, 0, fam.loops.shape[0], ux, uy)
    if defect == defects.CIRCUIT:
        return CIRCUIT, 0.0
    if defect == defects.BRANCH:
        return BRANCH, 0.0

    consts = prepare(fam.steps, xy, ux, uy)
    joints = xy.copy()
    failed = _reach(xy, consts, carried, angles, fam, scene, checks, joints)
    if failed >= 0:
        return failed, 0.0
    wanted = np.empty((n_poses, n_joints, 2))
    carry(xy, scene.poses, fam.joint_body, wanted)
    at = Placement(xy, consts, wanted, joints, np.empty((scene.poses.shape[0], 4)))
    terms = np.empty(n_terms(fam, scene))
    best_pose_angles(at, fam, scene, checks, angles, np.empty(n_poses), terms)
    at_poses = np.empty((n_poses, n_joints, 2))
    moving = fam.moving
    n_moving = moving.size
    arc = np.zeros((n_poses - 1, n_moving))
    ok, worst = place(fam.steps, consts, angles[0], joints, True)
    if not ok:
        return ASSEMBLY, 0.0
    if worst < checks.min_transmission_rad:
        return TRANSMISSION, worst
    at_poses[0] = joints
    sj = fam.slider_joint
    lo = hi = 0.0
    prev = joints.copy()
    for i in range(n_poses - 1):
        a0, a1 = angles[i], angles[i + 1]
        n_steps = _steps_between(a0, a1, checks.step_rad)
        for m in range(1, n_steps + 1):
            ok, mu = place(fam.steps, consts, a0 + (a1 - a0) * m / n_steps, joints, True)
            if not ok:
                return ASSEMBLY, worst
            worst = min(worst, mu)
            if mu < checks.min_transmission_rad:
                return TRANSMISSION, worst
            for q in range(n_moving):
                j = moving[q]
                arc[i, q] += math.hypot(joints[j, 0] - prev[j, 0], joints[j, 1] - prev[j, 1])
            if sj >= 0:
                s = (joints[sj, 0] - xy[sj, 0]) * ux + (joints[sj, 1] - xy[sj, 1]) * uy
                lo, hi = min(lo, s), max(hi, s)
            prev[:, :] = joints
        at_poses[i + 1] = joints
    stroke[0], stroke[1] = lo, hi
    _soft_costs(xy, at_poses, wanted, arc, fam, scene, checks, stroke, costs, pose_error, terms)
    return -1, worst


@leaf
def _reach(
    xy: FloatArray,
    consts: FloatArray,
    carried: FloatArray,
    angles: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    joints: FloatArray,
) -> int:
    """-1, or `REACH` where at a pose angle (``angles (N,)``, where the crank tip is carried
    to) some moving joint lies farther than ``checks.reach_d`` d from where the candidate's
    own poses carry it (``carried (N, J, 2)``): the linkage is on another branch; `ASSEMBLY`
    where a loop does not close there. ``joints (J, 2)`` is scratch (its ground joints set).
    """
    for n in range(1, angles.size):
        ok, _ = place(fam.steps, consts, angles[n], joints, False)
        if not ok:
            return ASSEMBLY
        for q in range(fam.moving.size):
            j = fam.moving[q]
            ex, ey = joints[j, 0] - carried[n, j, 0], joints[j, 1] - carried[n, j, 1]
            if not at_most(ex, ey, checks.reach_d * scene.d[fam.joint_body[j]]):
                return REACH
    return -1


@jit
def _soft_costs(
    xy: FloatArray,
    at_poses: FloatArray,
    wanted: FloatArray,
    arc: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    stroke: FloatArray,
    costs: FloatArray,
    pose_error: FloatArray,
    terms: FloatArray,
) -> None:
    """Eq. 10-13 (lengths in d / checks.units, E_acc's in d / checks.accuracy_units), and
    the pose errors.

    - E_acc: mean over poses, moving joints and the bodies' outline vertices of
      |j^i - j_hat^i|^2 / d^2, j^i carried by the input poses (``wanted (N, J, 2)``), j_hat^i
      where the linkage puts it (`accuracy.pose_residuals`, into ``terms``); d of the
      joint's body. Eq. 10 measures the moving joints only, but joints bunched near one edge
      of a body can sit right while its far end swings wide of its pose.
    - E_smooth: mean over moving joints and pose intervals of (path length) / (distance
      between its ends), both of the simulated path: >= 1, and 1 for straight moves.
    - E_loc: mean over all joints of their distance from their region / d.
    - E_size: mean length of the bars (every pair of joints of every link, and the slider
      guide's stroke) / the mean d.
    """
    poses, d = scene.poses, scene.d
    n_poses, n_joints = at_poses.shape[0], at_poses.shape[1]
    n_bodies = poses.shape[0]
    frame = np.empty((n_bodies, 4))
    total = 0.0
    count = n_poses * (fam.moving.size + scene.bodies.xy.shape[0])
    for n in range(n_poses):
        body_poses(at_poses[n], xy, fam.body_ref, poses[:, 0], frame)
        total += pose_residuals(at_poses[n], wanted[n], frame, fam, scene, n, terms)
        for k in range(n_bodies):
            x, y, c, s = frame[k, 0], frame[k, 1], frame[k, 2], frame[k, 3]
            pose_error[k, n, 0] = math.hypot(x - poses[k, n, 0], y - poses[k, n, 1])
            turn = math.atan2(s, c) - poses[k, n, 2]
            pose_error[k, n, 1] = (turn + math.pi) % (2.0 * math.pi) - math.pi
    ua = checks.accuracy_units
    costs[0] = total / count * ua * ua
    u = checks.units

    smooth = 0.0
    for i in range(n_poses - 1):
        for q in range(fam.moving.size):
            j = fam.moving[q]
            floor = 1e-6 * d[fam.joint_body[j]]
            chord = math.hypot(
                at_poses[i + 1, j, 0] - at_poses[i, j, 0], at_poses[i + 1, j, 1] - at_poses[i, j, 1]
            )
            # A joint that (nearly) stays put between two poses has no tortuosity to speak of.
            smooth += 1.0 if arc[i, q] < floor else arc[i, q] / max(chord, floor)
    costs[1] = smooth / ((n_poses - 1) * fam.moving.size)

    regions = scene.regions
    loc = 0.0
    for j in range(n_joints):
        r = max(fam.joint_body[j], 0)
        gap = point_polygon_distance(
            xy[j, 0], xy[j, 1], regions.xy, regions.start[r], regions.start[r + 1]
        )
        loc += gap / d[r]
    costs[2] = loc / n_joints * u

    size, bars = 0.0, fam.link_pairs.shape[0]
    for b in range(bars):
        i, j = fam.link_pairs[b, 0], fam.link_pairs[b, 1]
        size += math.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
    if fam.slider_joint >= 0:
        size += stroke[1] - stroke[0]
        bars += 1
    costs[3] = size / bars / scene.d_ref * u


@jit
def kinematic_batch(
    xy: FloatArray,
    phi: FloatArray,
    targets: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    failed: np.ndarray,
    angles: FloatArray,
    costs: FloatArray,
    pose_error: FloatArray,
    stroke: FloatArray,
    worst: FloatArray,
) -> None:
    """`kinematic_pass` for every candidate ``s`` of ``xy (S, J, 2)``, into the outputs' rows."""
    for s in range(xy.shape[0]):
        failed[s], worst[s] = kinematic_pass(
            xy[s],
            phi[s],
            targets[s],
            fam,
            scene,
            checks,
            angles[s],
            costs[s],
            pose_error[s],
            stroke[s],
        )


# Collisions -------------------------------------------------------------------------------


@leaf
def _body_vs_fixed(k: int, frame: FloatArray, scene: Scene, stack: np.ndarray, gap: float) -> float:
    """Clearance [mm] of body k at ``frame (K, 4)`` from the fixed bodies, less ``gap`` (the
    printing gap, `Scene.layer_margin_mm`: printed parts nearer than that rub); negative if
    they come nearer, -1 if they overlap.

    The field's bound culls the body by its bounding circle, then each edge, halved where
    it cannot clear it, down to pieces of `Scene.piece_mm`; only such pieces near a fixed
    body are tested exactly, against the fixed edges near them. stack: ``(64, 2) int64``
    scratch for the halving.
    """
    fixed, field, tol = scene.fixed, scene.fixed_field, scene.tol
    box = fixed.box
    x, y, c, s = frame[k, 0], frame[k, 1], frame[k, 2], frame[k, 3]
    cx = x + c * scene.centroid[k, 0] - s * scene.centroid[k, 1]
    cy = y + s * scene.centroid[k, 0] + c * scene.centroid[k, 1]
    bound = field_lower_bound(field, cx, cy) - scene.extent[k]
    if bound > gap + tol:
        return bound - gap
    best = _FAR
    bodies = scene.bodies
    lo, hi = bodies.start[k], bodies.start[k + 1]
    # Fixed edges farther than `near` from a piece's box cannot cross it, and leave it at
    # least `near` of clearance.
    near = 4.0 * field.h + gap + tol
    for edge in range(lo, hi):
        nxt = edge + 1 if edge + 1 < hi else lo
        ax = x + c * bodies.xy[edge, 0] - s * bodies.xy[edge, 1]
        ay = y + s * bodies.xy[edge, 0] + c * bodies.xy[edge, 1]
        bx = x + c * bodies.xy[nxt, 0] - s * bodies.xy[nxt, 1]
        by = y + s * bodies.xy[nxt, 0] + c * bodies.xy[nxt, 1]
        length = math.hypot(bx - ax, by - ay)
        n = max(1, int(math.ceil(length / scene.piece_mm)))
        # The pieces [i, j) of the edge cut in n, halved depth first while the field cannot
        # clear them.
        top = 0
        stack[0, 0], stack[0, 1] = 0, n
        while top >= 0:
            i, j = stack[top, 0], stack[top, 1]
            top -= 1
            t0, t1 = i / n, j / n
            mx, my = ax + (bx - ax) * 0.5 * (t0 + t1), ay + (by - ay) * 0.5 * (t0 + t1)
            half = 0.5 * (t1 - t0) * length
            b = field_lower_bound(field, mx, my) - half
            if b > gap + tol:
                best = min(best, b)
                continue
            if j - i > 1 and top + 2 < stack.shape[0]:
                m = (i + j) // 2
                top += 1
                stack[top, 0], stack[top, 1] = m, j
                top += 1
                stack[top, 0], stack[top, 1] = i, m
                continue
            if field_upper_bound(field, mx, my) < -tol:  # deep inside a fixed body
                return -1.0
            # The piece, reaching a hair past its ends so that an edge crossing exactly at
            # a cut is a crossing of one of its pieces.
            ex, ey = (
                (bx - ax) * (half + tol) / max(length, tol),
                (by - ay) * (half + tol) / max(length, tol),
            )
            p0x, p0y, p1x, p1y = mx - ex, my - ey, mx + ex, my + ey
            best = min(best, near)
            for f in range(box.shape[0]):
                if (
                    min(p0x, p1x) > box[f, 2] + near
                    or max(p0x, p1x) < box[f, 0] - near
                    or min(p0y, p1y) > box[f, 3] + near
                    or max(p0y, p1y) < box[f, 1] - near
                ):
                    continue
                apart = segment_polygon_gap(
                    p0x,
                    p0y,
                    p1x,
                    p1y,
                    fixed.xy,
                    fixed.start[f],
                    fixed.start[f + 1],
                    True,
                    tol,
                    near,
                )
                if apart < 0.0:
                    return -1.0
                best = min(best, apart)
    # No edges cross: overlap is now one shape wholly inside the other.
    ix = x + c * bodies.inner[k, 0] - s * bodies.inner[k, 1]
    iy = y + s * bodies.inner[k, 0] + c * bodies.inner[k, 1]
    if field_lower_bound(field, ix, iy) <= tol:
        for f in range(fixed.box.shape[0]):
            if point_in_polygon(ix, iy, fixed.xy, fixed.start[f], fixed.start[f + 1]):
                return -1.0
    reach = scene.extent[k] + tol
    for f in range(fixed.box.shape[0]):
        fx, fy = fixed.inner[f, 0] - cx, fixed.inner[f, 1] - cy
        if fx * fx + fy * fy > reach * reach:
            continue
        # Into the body's frame: the inverse rotation of (fixed point - origin).
        lx, ly = fixed.inner[f, 0] - x, fixed.inner[f, 1] - y
        if point_in_polygon(c * lx + s * ly, -s * lx + c * ly, bodies.xy, lo, hi):
            return -1.0
    return best - gap


@leaf
def _world_outline(k: int, frame: FloatArray, scene: Scene, out: FloatArray) -> int:
    """Body k's outline in the world at ``frame``, into ``out[:P]``; returns P."""
    bodies = scene.bodies
    x, y, c, s = frame[k, 0], frame[k, 1], frame[k, 2], frame[k, 3]
    lo, hi = bodies.start[k], bodies.start[k + 1]
    for v in range(lo, hi):
        out[v - lo, 0] = x + c * bodies.xy[v, 0] - s * bodies.xy[v, 1]
        out[v - lo, 1] = y + s * bodies.xy[v, 0] + c * bodies.xy[v, 1]
    return hi - lo


@leaf
def _body_vs_body(
    k: int, m: int, frame: FloatArray, scene: Scene, work: FloatArray, margin: float
) -> float:
    """Clearance [mm] between moving bodies k and m at ``frame``, less ``margin`` (the
    printing gap, as `_body_vs_fixed`); -1 if they overlap."""
    tol = scene.tol
    xk, yk, ck, sk = frame[k, 0], frame[k, 1], frame[k, 2], frame[k, 3]
    xm, ym, cm, sm = frame[m, 0], frame[m, 1], frame[m, 2], frame[m, 3]
    gap = math.hypot(
        xk
        + ck * scene.centroid[k, 0]
        - sk * scene.centroid[k, 1]
        - (xm + cm * scene.centroid[m, 0] - sm * scene.centroid[m, 1]),
        yk
        + sk * scene.centroid[k, 0]
        + ck * scene.centroid[k, 1]
        - (ym + sm * scene.centroid[m, 0] + cm * scene.centroid[m, 1]),
    )
    bound = gap - scene.extent[k] - scene.extent[m]
    if bound > margin + tol:
        return bound - margin
    na = _world_outline(k, frame, scene, work[0])
    nb = _world_outline(m, frame, scene, work[1])
    a, b = work[0], work[1]
    best2 = _FAR
    for i in range(na):
        i1 = i + 1 if i + 1 < na else 0
        for j in range(nb):
            j1 = j + 1 if j + 1 < nb else 0
            if segments_cross(
                a[i, 0], a[i, 1], a[i1, 0], a[i1, 1], b[j, 0], b[j, 1], b[j1, 0], b[j1, 1], tol
            ):
                return -1.0
            best2 = min(
                best2,
                segment_segment_dist2(
                    a[i, 0], a[i, 1], a[i1, 0], a[i1, 1], b[j, 0], b[j, 1], b[j1, 0], b[j1, 1]
                ),
            )
    # No edges cross: overlap is now one body wholly inside the other.
    inner = scene.bodies.inner
    ix, iy = xk + ck * inner[k, 0] - sk * inner[k, 1], yk + sk * inner[k, 0] + ck * inner[k, 1]
    if point_in_polygon(ix, iy, b, 0, nb):
        return -1.0
    ix, iy = xm + cm * inner[m, 0] - sm * inner[m, 1], ym + sm * inner[m, 0] + cm * inner[m, 1]
    if point_in_polygon(ix, iy, a, 0, na):
        return -1.0
    return math.sqrt(best2) - margin


@leaf
def _held_to(scene: Scene, region: int, owner: int) -> bool:
    """Whether a bar of `FamilyArrays.bar_owner` ``owner`` must keep out of avoid region r."""
    held = scene.avoid_owner[region]
    return held < 0 or held == owner


@leaf
def _bar_vs_avoid(ax: float, ay: float, bx: float, by: float, owner: int, scene: Scene) -> float:
    """Clearance [mm] of the plate along the segment a-b (a bar of a link, as wide as
    ``scene.plate_half_width_mm`` either side: the plate verify and fabrication build) from
    the avoid regions it is held to (`_held_to`); -1 if it enters one. The field covers
    every region, so its bound is low for a bar near a region it is not held to: the exact
    test then decides."""
    avoid, tol, width = scene.avoid, scene.tol, scene.plate_half_width_mm
    half = 0.5 * math.hypot(bx - ax, by - ay)
    bound = field_lower_bound(scene.avoid_field, 0.5 * (ax + bx), 0.5 * (ay + by)) - half - width
    if bound > tol:
        return bound
    best = _FAR
    for r in range(avoid.box.shape[0]):
        if not _held_to(scene, r, owner):
            continue
        lo, hi = avoid.start[r], avoid.start[r + 1]
        gap = segment_polygon_gap(ax, ay, bx, by, avoid.xy, lo, hi, True, tol)
        if gap < 0.0 or gap < width - tol:
            return -1.0
        if point_in_polygon(0.5 * (ax + bx), 0.5 * (ay + by), avoid.xy, lo, hi):
            return -1.0
        best = min(best, gap - width)
    return best


@leaf
def _clearances(
    joints: FloatArray,
    frame: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    out: FloatArray,
    work: FloatArray,
    stack: np.ndarray,
    gap: float,
) -> bool:
    """Fill ``out`` with each subject's clearance [mm]; False at the first overlap.

    Subjects: each body against the fixed bodies, each pair of bodies, each bar against the
    avoid regions (in that order; see `_n_subjects`). gap: how near two bodies may come
    (the printing gap; 0 in the sweep's end margins, where only a contact counts).
    """
    n_bodies = frame.shape[0]
    row = 0
    for k in range(n_bodies):
        out[row] = _body_vs_fixed(k, frame, scene, stack, gap) if scene.fixed.box.shape[0] else _FAR
        if out[row] < 0.0:
            return False
        row += 1
    for k in range(n_bodies):
        for m in range(k):
            out[row] = _body_vs_body(k, m, frame, scene, work, gap)
            if out[row] < 0.0:
                return False
            row += 1
    if scene.avoid.box.shape[0]:
        for b in range(fam.link_pairs.shape[0]):
            i, j = fam.link_pairs[b, 0], fam.link_pairs[b, 1]
            out[row] = _bar_vs_avoid(
                joints[i, 0], joints[i, 1], joints[j, 0], joints[j, 1], fam.bar_owner[b], scene
            )
            if out[row] < 0.0:
                return False
            row += 1
    return True


@leaf
def _n_subjects(fam: FamilyArrays, scene: Scene) -> int:
    k = scene.poses.shape[0]
    bars = fam.link_pairs.shape[0] if scene.avoid.box.shape[0] else 0
    return k + k * (k - 1) // 2 + bars


@leaf
def _travel(
    j0: FloatArray,
    f0: FloatArray,
    j1: FloatArray,
    f1: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    out: FloatArray,
    body: FloatArray,
) -> None:
    """How far any point of each subject can move from one configuration to the other [mm].

    A rigid motion moves a point by an amount convex in the point, so the most is at an
    outline vertex (a bar's end); the path is longer than that chord by a factor of about
    1 + a^2 / 24 for a turn of a, taken as 1 + a^2 / 20. A pair of bodies adds up both.
    body: ``(K,)`` scratch.
    """
    n_bodies = f0.shape[0]
    bodies = scene.bodies
    for k in range(n_bodies):
        x0, y0, c0, s0 = f0[k, 0], f0[k, 1], f0[k, 2], f0[k, 3]
        x1, y1, c1, s1 = f1[k, 0], f1[k, 1], f1[k, 2], f1[k, 3]
        most = 0.0
        for v in range(bodies.start[k], bodies.start[k + 1]):
            px, py = bodies.xy[v, 0], bodies.xy[v, 1]
            dx = (x1 + c1 * px - s1 * py) - (x0 + c0 * px - s0 * py)
            dy = (y1 + s1 * px + c1 * py) - (y0 + s0 * px + c0 * py)
            most = max(most, dx * dx + dy * dy)
        turn = math.atan2(c0 * s1 - s0 * c1, c0 * c1 + s0 * s1)
        body[k] = math.sqrt(most) * (1.0 + turn * turn / 20.0)
    row = 0
    for k in range(n_bodies):
        out[row] = body[k]
        row += 1
    for k in range(n_bodies):
        for m in range(k):
            out[row] = body[k] + body[m]
            row += 1
    if scene.avoid.box.shape[0]:
        for b in range(fam.link_pairs.shape[0]):
            i, j = fam.link_pairs[b, 0], fam.link_pairs[b, 1]
            ui, uj = j0[j, 0] - j0[i, 0], j0[j, 1] - j0[i, 1]
            vi, vj = j1[j, 0] - j1[i, 0], j1[j, 1] - j1[i, 1]
            turn = math.atan2(ui * vj - uj * vi, ui * vi + uj * vj)
            di = math.hypot(j1[i, 0] - j0[i, 0], j1[i, 1] - j0[i, 1])
            dj = math.hypot(j1[j, 0] - j0[j, 0], j1[j, 1] - j0[j, 1])
            out[row] = max(di, dj) * (1.0 + turn * turn / 20.0)
            row += 1


@leaf
def _point_in_quad(px: float, py: float, q: FloatArray) -> bool:
    """Crossing-number test against the quadrilateral ``q (4, 2)`` (it may be twisted)."""
    return point_in_polygon(px, py, q, 0, 4)


@leaf
def _swept_hits(
    chords: FloatArray,
    n: int,
    xy: FloatArray,
    lo: int,
    hi: int,
    inner_x: float,
    inner_y: float,
    tol: float,
    quad: FloatArray,
    gap: float,
) -> bool:
    """Whether the area swept by a moving outline comes within ``gap`` of the polygon
    ``xy[lo:hi]`` (0: meets it).

    chords: ``(n, 4)`` each vertex's positions at the two ends of a step (x0, y0, x1, y1),
    the outline's vertices in order, back to the first. The swept area of
    vertices moving along their chords is bounded by the outline at both ends (tested
    already, at least ``gap`` clear) and the chords: it comes nearer the polygon than
    ``gap`` if a chord does, or if the polygon lies inside the quadrilateral an edge
    sweeps. The true motion leaves the chords by its sagitta, far less than a step's travel.
    """
    for v in range(n):
        apart = segment_polygon_gap(
            chords[v, 0], chords[v, 1], chords[v, 2], chords[v, 3], xy, lo, hi, True, tol,
            gap + tol,
        )  # fmt: skip
        if apart < 0.0 or apart < gap:
            return True
    for v in range(n):
        w = v + 1 if v + 1 < n else 0
        quad[0, 0], quad[0, 1] = chords[v, 0], chords[v, 1]
        quad[1, 0], quad[1, 1] = chords[w, 0], chords[w, 1]
        quad[2, 0], quad[2, 1] = chords[w, 2], chords[w, 3]
        quad[3, 0], quad[3, 1] = chords[v, 2], chords[v, 3]
        if _point_in_quad(inner_x, inner_y, quad):
            return True
    return False


@leaf
def _body_chords(
    k: int, fa: FloatArray, fb: FloatArray, scene: Scene, out: FloatArray
) -> tuple[int, float, float, float, float]:
    """Body k's vertices at frames ``fa`` and ``fb`` (K, 4) into ``out`` as chords; returns
    their number and the bounding box of the swept area."""
    bodies = scene.bodies
    lo, hi = bodies.start[k], bodies.start[k + 1]
    x0, y0, c0, s0 = fa[k, 0], fa[k, 1], fa[k, 2], fa[k, 3]
    x1, y1, c1, s1 = fb[k, 0], fb[k, 1], fb[k, 2], fb[k, 3]
    bx0 = by0 = _FAR
    bx1 = by1 = -_FAR
    for v in range(lo, hi):
        px, py = bodies.xy[v, 0], bodies.xy[v, 1]
        r = v - lo
        out[r, 0], out[r, 1] = x0 + c0 * px - s0 * py, y0 + s0 * px + c0 * py
        out[r, 2], out[r, 3] = x1 + c1 * px - s1 * py, y1 + s1 * px + c1 * py
        bx0 = min(bx0, out[r, 0], out[r, 2])
        bx1 = max(bx1, out[r, 0], out[r, 2])
        by0 = min(by0, out[r, 1], out[r, 3])
        by1 = max(by1, out[r, 1], out[r, 3])
    return hi - lo, bx0, by0, bx1, by1


@leaf
def _swept_subject(
    q: int,
    fa: FloatArray,
    fb: FloatArray,
    scene: Scene,
    chords: FloatArray,
    quad: FloatArray,
    gap: float,
) -> bool:
    """Whether subject q (numbered as in `_clearances`) may meet its obstacle within a step
    from frames fa to fb (come nearer than the printing gap), by the swept-area test of
    `_swept_hits` (a link's plate: always may, and the step is bisected)."""
    n_bodies = fa.shape[0]
    tol = scene.tol
    if q < n_bodies:
        fixed = scene.fixed
        n, bx0, by0, bx1, by1 = _body_chords(q, fa, fb, scene, chords)
        box = fixed.box
        for f in range(box.shape[0]):
            if (
                bx0 > box[f, 2] + gap
                or bx1 < box[f, 0] - gap
                or by0 > box[f, 3] + gap
                or by1 < box[f, 1] - gap
            ):
                continue
            if _swept_hits(
                chords,
                n,
                fixed.xy,
                fixed.start[f],
                fixed.start[f + 1],
                fixed.inner[f, 0],
                fixed.inner[f, 1],
                tol,
                quad,
                gap,
            ):
                return True
        return False
    q -= n_bodies
    if q < n_bodies * (n_bodies - 1) // 2:
        k = 1
        while q >= k:  # pairs (k, m), m < k, in the order of `_clearances`
            q -= k
            k += 1
        m = q
        # Body k's motion seen from body m: both frames into m's at each end.
        bodies = scene.bodies
        lo, hi = bodies.start[k], bodies.start[k + 1]
        for end in range(2):
            fr = fa if end == 0 else fb
            dx, dy = fr[k, 0] - fr[m, 0], fr[k, 1] - fr[m, 1]
            cm, sm = fr[m, 2], fr[m, 3]
            rx, ry = cm * dx + sm * dy, -sm * dx + cm * dy
            rc = cm * fr[k, 2] + sm * fr[k, 3]
            rs = cm * fr[k, 3] - sm * fr[k, 2]
            for v in range(lo, hi):
                px, py = bodies.xy[v, 0], bodies.xy[v, 1]
                chords[v - lo, 2 * end] = rx + rc * px - rs * py
                chords[v - lo, 2 * end + 1] = ry + rs * px + rc * py
        return _swept_hits(
            chords,
            hi - lo,
            bodies.xy,
            bodies.start[m],
            bodies.start[m + 1],
            bodies.inner[m, 0],
            bodies.inner[m, 1],
            tol,
            quad,
            gap,
        )
    # A link's plate sweeps more than its centre line (and every plate has width: the
    # layering settings demand it): no proof here, the step is bisected and the plate's
    # clearance (`_bar_vs_avoid`) measured in between.
    return True


@jit
def sweep_angles(angles: FloatArray, step: float) -> FloatArray:
    """``(A,)`` the crank angles of the sweep: equal steps of at most ``step`` between
    consecutive pose angles ``angles (N,)``, each pose angle among them."""
    total = 1
    for i in range(angles.size - 1):
        total += _steps_between(angles[i], angles[i + 1], step)
    out = np.empty(total)
    out[0] = angles[0]
    a = 1
    for i in range(angles.size - 1):
        n = _steps_between(angles[i], angles[i + 1], step)
        for m in range(1, n + 1):
            out[a] = angles[i] + (angles[i + 1] - angles[i]) * m / n
            a += 1
    return out


@leaf
def _place_at(
    theta: float,
    xy: FloatArray,
    consts: FloatArray,
    fam: FamilyArrays,
    first: FloatArray,
    joints: FloatArray,
    frame: FloatArray,
) -> bool:
    """The linkage at crank angle theta into ``joints (J, 2)`` and its bodies' ``frame
    (K, 4)``; False where a loop does not close."""
    for j in range(xy.shape[0]):
        joints[j, 0], joints[j, 1] = xy[j, 0], xy[j, 1]
    ok, _ = place(fam.steps, consts, theta, joints, False)
    if ok:
        body_poses(joints, xy, fam.body_ref, first, frame)
    return ok


@jit
def _first_look(angles: FloatArray, step: float, ends: int, n_steps: int) -> np.ndarray:
    """The steps of the sweep whose clearances `collision_pass` measures first: every 16th
    and the two next to the end margins, the farthest from a pose first (ties in order).

    The bodies keep clear of everything at the poses (`synthesis.synth.run.check_pose_gaps`;
    the perturbed ones are redrawn until they do), so a collision is likeliest half-way
    between two, and any collision found ends the sweep: the order changes how soon, not
    what it finds. ``angles (N,)`` the pose angles, ``ends`` 1 with end margins (one step
    each, before the first pose and after the last), ``n_steps`` all the sweep's steps.
    """
    poses = np.empty(angles.size, dtype=np.int64)
    poses[0] = ends
    for i in range(angles.size - 1):
        poses[i + 1] = poses[i] + _steps_between(angles[i], angles[i + 1], step)
    picked = np.empty(n_steps, dtype=np.int64)
    n = 0
    for a in range(n_steps):
        if a % 16 == 0 or (ends == 1 and (a == 1 or a == n_steps - 2)):
            picked[n] = a
            n += 1
    away = np.empty(n)
    for c in range(n):
        away[c] = np.min(np.abs(poses - picked[c]))
    return picked[:n][np.argsort(-away, kind="mergesort")]


@jit
def collision_pass(
    xy: FloatArray,
    phi: float,
    angles: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
) -> int:
    """-1, or `COLLISION` where one candidate (which passed `kinematic_pass`) collides
    from its first pose angle to its last (``angles (N,)``) and ``checks.end_margin_rad``
    past either end, or `LAYERING` where its links could not be stacked over that motion
    (`synthesis.synth.layers`), or `ASSEMBLY` where a loop opens in a margin.

    The clearances are measured at every 16th step first (`_first_look`), so that a gross
    collision is found at once. Then the sweep advances: a subject that had clearance c at
    the last step measured, and has moved less than c since, cannot have touched anything
    (conservative advancement), so most steps far from everything are never measured. A
    step that is measured is proven free back to the one before if the two clearances
    (plus twice the contact depth allowed) cover how far the subject moves, or else if the
    area it sweeps meets nothing (`_swept_hits`); one neither proves is bisected, up to
    ``checks.bisections`` times.
    Between the first and the last pose the bodies must keep the printing gap
    (`Scene.layer_margin_mm`) from the fixed bodies and each other; in the end margins,
    only not touch.
    """
    n_joints, n_bodies = xy.shape[0], scene.poses.shape[0]
    n_subj = _n_subjects(fam, scene)
    ux, uy = math.cos(phi), math.sin(phi)
    consts = prepare(fam.steps, xy, ux, uy)
    first = scene.poses[:, 0]
    # The end margins: one crank step of their own before the first pose and after the last.
    margin = checks.end_margin_rad if angles[-1] >= angles[0] else -checks.end_margin_rad
    ends = 1 if margin != 0.0 else 0
    inner = sweep_angles(angles, checks.step_rad)
    theta = np.empty(inner.size + 2 * ends)
    theta[ends : ends + inner.size] = inner
    if ends:
        theta[0], theta[-1] = angles[0] - margin, angles[-1] + margin
    n_steps = theta.size
    extra = 2**checks.bisections  # slots a bisection of one step can fill
    slots = n_steps + extra
    joints = np.empty((slots, n_joints, 2))
    frame = np.empty((slots, n_bodies, 4))
    clear = np.empty((slots, n_subj))
    where = np.empty(slots)
    measured = np.zeros(n_steps, dtype=np.bool_)
    travel = np.empty(n_subj)
    per_body = np.empty(n_bodies)
    bound = np.empty(n_subj)
    work = np.empty((2, scene.bodies.xy.shape[0], 2))
    chords = np.empty((max(scene.bodies.xy.shape[0], 2), 4))
    quad = np.empty((4, 2))
    stack = np.empty((2 * checks.bisections + 4, 3), dtype=np.int64)
    halving = np.empty((64, 2), dtype=np.int64)

    # The end margins are placed first: a loop can open only there (it closed at every
    # step between the poses, `kinematic_pass`). The steps between are placed when first
    # needed, so that a sweep its first look ends places few of them.
    placed = np.zeros(n_steps, dtype=np.bool_)
    for a in (0, n_steps - 1):
        where[a] = theta[a]
        placed[a] = _place_at(theta[a], xy, consts, fam, first, joints[a], frame[a])
        if not placed[a]:
            return ASSEMBLY
    # The printing gap holds from the first pose to the last; in the end margins (the servo's
    # error past an end pose) only a contact counts. The poses next to them are measured, so
    # that no bound of the margins' carries into the motion.
    gap_of = np.full(n_steps, scene.layer_margin_mm)
    if ends:
        gap_of[0] = gap_of[n_steps - 1] = 0.0
    for a in _first_look(angles, checks.step_rad, ends, n_steps):
        if not placed[a]:
            where[a] = theta[a]
            placed[a] = _place_at(theta[a], xy, consts, fam, first, joints[a], frame[a])
        if not placed[a]:
            return ASSEMBLY
        measured[a] = True
        if not _clearances(joints[a], frame[a], fam, scene, clear[a], work, halving, gap_of[a]):
            return COLLISION
    depth2 = 2.0 * checks.depth_mm
    bound[:] = clear[0]
    for b in range(1, n_steps):
        a = b - 1
        if not placed[b]:
            where[b] = theta[b]
            placed[b] = _place_at(theta[b], xy, consts, fam, first, joints[b], frame[b])
        if not placed[b]:
            return ASSEMBLY
        step_gap = min(gap_of[a], gap_of[b])
        _travel(joints[a], frame[a], joints[b], frame[b], fam, scene, travel, per_body)
        if not measured[b]:
            advance = True
            for q in range(n_subj):
                advance = advance and bound[q] > travel[q]
            if advance:
                for q in range(n_subj):
                    bound[q] -= travel[q]
                continue
            measured[b] = True
            if not _clearances(joints[b], frame[b], fam, scene, clear[b], work, halving, gap_of[b]):
                return COLLISION
        # Prove the step a -> b, a's clearance known no better than `bound`.
        clear[a] = bound
        top = 0
        stack[0, 0], stack[0, 1], stack[0, 2] = a, b, 0
        used = n_steps
        first_pair = True
        while top >= 0:
            sa, sb, level = stack[top, 0], stack[top, 1], stack[top, 2]
            top -= 1
            if not first_pair:
                _travel(joints[sa], frame[sa], joints[sb], frame[sb], fam, scene, travel, per_body)
            first_pair = False
            free = True
            for q in range(n_subj):
                if clear[sa, q] + clear[sb, q] + depth2 >= travel[q]:
                    continue
                if _swept_subject(q, frame[sa], frame[sb], scene, chords, quad, step_gap):
                    free = False
                    break
            if free or level >= checks.bisections:
                continue
            mid = used
            used += 1
            where[mid] = 0.5 * (where[sa] + where[sb])
            if not _place_at(where[mid], xy, consts, fam, first, joints[mid], frame[mid]):
                return ASSEMBLY
            if not _clearances(
                joints[mid], frame[mid], fam, scene, clear[mid], work, halving, step_gap
            ):
                return COLLISION
            top += 1
            stack[top, 0], stack[top, 1], stack[top, 2] = mid, sb, level + 1
            top += 1
            stack[top, 0], stack[top, 1], stack[top, 2] = sa, mid, level + 1
        bound[:] = clear[b]
    # The stack is judged over the whole sweep, the end margins too: the depth ordering
    # sweeps as far past the end poses (`synthesis.layering.layering_problem`).
    if layering_conflict(xy, ux, uy, joints[:n_steps], frame[:n_steps], fam, scene):
        return LAYERING
    return -1


@jit
def collision_batch(
    xy: FloatArray,
    phi: FloatArray,
    angles: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    checks: Checks,
    failed: np.ndarray,
) -> None:
    """`collision_pass` for every candidate into ``failed (S,)``."""
    for s in range(xy.shape[0]):
        failed[s] = collision_pass(xy[s], phi[s], angles[s], fam, scene, checks)


@jit
def poses_collide(poses: FloatArray, scene: Scene) -> bool:
    """Whether the bodies at ``poses (K, A, 3)`` overlap a fixed body or each other at some
    step (the perturbed poses of sampling; no linkage yet)."""
    n_bodies, n_steps = poses.shape[0], poses.shape[1]
    frame = np.empty((n_bodies, 4))
    work = np.empty((2, scene.bodies.xy.shape[0], 2))
    halving = np.empty((64, 2), dtype=np.int64)
    for a in range(n_steps):
        for k in range(n_bodies):
            frame[k, 0], frame[k, 1] = poses[k, a, 0], poses[k, a, 1]
            frame[k, 2], frame[k, 3] = math.cos(poses[k, a, 2]), math.sin(poses[k, a, 2])
        for k in range(n_bodies):
            gap = scene.layer_margin_mm
            if scene.fixed.box.shape[0] and _body_vs_fixed(k, frame, scene, halving, gap) < 0.0:
                return True
            for m in range(k):
                if _body_vs_body(k, m, frame, scene, work, gap) < 0.0:
                    return True
    return False
