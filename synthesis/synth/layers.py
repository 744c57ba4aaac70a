"""A necessary condition of the depth ordering (the multi-pose paper, Sec. 7.2), compiled, so
that synthesis rejects a linkage no ordering can stack before it is the winner.

`synthesis.layering` solves the full ordering as an integer program, too costly for every
candidate. Its ordering rules are mostly of one kind, "this plate lies below that one": a
pin rises from its connector, so the connector is the lowest plate on the pin; a plate
that passes over a connector's attachment column lies above that connector (Eq. 16). A
third rule ties them together: a plate that passes over a pin it is not on lies below or
above that pin's whole stack (Eq. 17), so once it is forced above (below) one plate of the
stack, it is above (below) all of them. The plates here are the links, the connectors and
the slider's guide (its axis; not its arm to the fixed body), swept at the synthesis's
crank steps, its end margins past the first and the last pose among them, as the ordering
sweeps them (`synthesis.hold.end_margin_deg`); a cycle in the relations this forces leaves
no ordering. Leaving rules and footprint out only drops relations, so the test never
rejects a linkage that has one.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.geom import (
    point_in_polygon,
    point_segment_dist2,
    segment_segment_dist2,
    segments_cross,
)
from linkwright.synthesis.synth.jit import jit, leaf
from linkwright.synthesis.synth.mechanisms.base import FamilyArrays
from linkwright.synthesis.synth.problem import Scene

LINK, CONNECTOR, GUIDE = 0, 1, 2
# Taken off every slack that lets a later test be skipped [mm]: far more than the rounding
# of the distances and motions it is reckoned from, far less than anything that moves.
_ROUNDING_MM = 1e-6


@leaf
def _nearest_in(
    px: float, py: float, xy: FloatArray, start: np.ndarray, owner: np.ndarray, of: int
) -> tuple[float, float]:
    """The point of the pieces of ``of`` (``owner[piece] == of``) nearest p (p itself when
    it is inside one)."""
    best, bx, by = np.inf, px, py
    for piece in range(owner.size):
        if owner[piece] != of:
            continue
        lo, hi = start[piece], start[piece + 1]
        if point_in_polygon(px, py, xy, lo, hi):
            return px, py
        j = hi - 1
        for i in range(lo, hi):
            ax, ay, cx, cy = xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1]
            dx, dy = cx - ax, cy - ay
            n2 = dx * dx + dy * dy
            t = 0.0 if n2 <= 0.0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / n2))
            qx, qy = ax + t * dx, ay + t * dy
            dist = math.hypot(px - qx, py - qy)
            if dist < best:
                best, bx, by = dist, qx, qy
            j = i
    return bx, by


@jit
def _attachments(
    xy: FloatArray, fam: FamilyArrays, scene: Scene
) -> tuple[FloatArray, np.ndarray, np.ndarray]:
    """Where each joint's connector column stands: ``(J, 2)`` in its body's frame (a moving
    joint) or the world (a ground joint); ``(J,)`` whether it has one; ``(J,)`` the fixed
    body a ground joint's connector is fused to (-1 for a moving joint).

    As `synthesis.layering.connector_attachment`: the point nearest the joint that lies the
    connector inset inside its body (for a ground joint, inside the nearest fixed body).
    """
    n_joints = xy.shape[0]
    out = np.zeros((n_joints, 2))
    has = np.zeros(n_joints, dtype=np.bool_)
    on_fixed = np.full(n_joints, -1, dtype=np.int64)
    poses, fixed = scene.poses, scene.fixed
    for j in range(n_joints):
        b = fam.joint_body[j]
        if b >= 0:
            x1, y1, t1 = poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2]
            c, s = math.cos(t1), math.sin(t1)
            dx, dy = xy[j, 0] - x1, xy[j, 1] - y1
            lx, ly = c * dx + s * dy, -s * dx + c * dy
            out[j, 0], out[j, 1] = _nearest_in(
                lx, ly, scene.inset.xy, scene.inset.start, scene.inset_owner, b
            )
            has[j] = True
        elif fixed.box.shape[0]:
            nearest, gap = 0, np.inf
            for f in range(fixed.box.shape[0]):
                lo, hi = fixed.start[f], fixed.start[f + 1]
                g = 0.0
                if not point_in_polygon(xy[j, 0], xy[j, 1], fixed.xy, lo, hi):
                    g = np.inf
                    k = hi - 1
                    for i in range(lo, hi):
                        g = min(
                            g,
                            point_segment_dist2(
                                xy[j, 0],
                                xy[j, 1],
                                fixed.xy[k, 0],
                                fixed.xy[k, 1],
                                fixed.xy[i, 0],
                                fixed.xy[i, 1],
                            ),
                        )
                        k = i
                if g < gap:
                    nearest, gap = f, g
            out[j, 0], out[j, 1] = _nearest_in(
                xy[j, 0],
                xy[j, 1],
                scene.fixed_inset.xy,
                scene.fixed_inset.start,
                scene.fixed_inset_owner,
                nearest,
            )
            has[j] = True
            on_fixed[j] = nearest
    return out, has, on_fixed


@jit
def _guide_arm(ends: FloatArray, scene: Scene, out: FloatArray) -> bool:
    """The slider guide's arm (`synthesis.layering._guide`), from the point of the nearest
    fixed body, shrunk by the connector inset, nearest the guide's axis ``ends (4,)``, to the
    axis: ``out (4,)`` as (column x, y, foot x, y); returns whether there is one. Where the
    axis meets the shrunk body, the column is at the point shapely gives (see below).
    """
    fixed = scene.fixed
    if fixed.box.shape[0] == 0:
        return False
    ax, ay, bx, by = ends[0], ends[1], ends[2], ends[3]
    body, gap = 0, np.inf
    for f in range(fixed.box.shape[0]):
        g = _segment_polygon_distance(ax, ay, bx, by, fixed.xy, fixed.start[f], fixed.start[f + 1])
        if g < gap:
            body, gap = f, g
    # The shrunk body, or the body itself when shrinking leaves nothing (as the layering).
    if scene.fixed_inset_exact[body]:
        xy, start, owner, of = (
            scene.fixed_inset.xy,
            scene.fixed_inset.start,
            scene.fixed_inset_owner,
            body,
        )
    else:
        xy, start, owner, of = fixed.xy, fixed.start, np.arange(fixed.box.shape[0]), body
    # shapely's nearest_points(inner, axis), where they meet: the axis's first end if it is
    # inside, else where the first edge of the ring (in its order) crosses the axis.
    for piece in range(owner.size):
        lo, hi = start[piece], start[piece + 1]
        if owner[piece] == of and point_in_polygon(ax, ay, xy, lo, hi):
            out[0], out[1], out[2], out[3] = ax, ay, ax, ay
            return True
    for piece in range(owner.size):
        if owner[piece] != of:
            continue
        lo, hi = start[piece], start[piece + 1]
        for i in range(lo, hi):
            k = i + 1 if i + 1 < hi else lo
            cx, cy, dx, dy = xy[i, 0], xy[i, 1], xy[k, 0], xy[k, 1]
            ex, ey, fx, fy = bx - ax, by - ay, dx - cx, dy - cy
            den = ex * fy - ey * fx
            if den == 0.0:
                continue
            t = ((cx - ax) * fy - (cy - ay) * fx) / den
            u = ((cx - ax) * ey - (cy - ay) * ex) / den
            if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0:
                px, py = ax + t * ex, ay + t * ey
                out[0], out[1], out[2], out[3] = px, py, px, py
                return True
    best = np.inf
    for piece in range(owner.size):
        if owner[piece] != of:
            continue
        lo, hi = start[piece], start[piece + 1]
        j = hi - 1
        for i in range(lo, hi):
            cx, cy, dx, dy = xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1]
            j = i
            # The nearest pair of two disjoint segments has an end of one of them.
            for px, py, s0x, s0y, s1x, s1y, on_axis in (
                (ax, ay, cx, cy, dx, dy, True),
                (bx, by, cx, cy, dx, dy, True),
                (cx, cy, ax, ay, bx, by, False),
                (dx, dy, ax, ay, bx, by, False),
            ):
                fx, fy = _foot(px, py, s0x, s0y, s1x, s1y)
                dist = math.hypot(px - fx, py - fy)
                if dist < best:
                    best = dist
                    if on_axis:  # p on the axis, its foot on the body
                        out[0], out[1], out[2], out[3] = fx, fy, px, py
                    else:
                        out[0], out[1], out[2], out[3] = px, py, fx, fy
    return best < np.inf


@leaf
def _foot(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> tuple[float, float]:
    """The point of segment a-b nearest p."""
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = 0.0 if n2 <= 0.0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / n2))
    return ax + t * dx, ay + t * dy


@leaf
def _segment_polygon_distance(
    ax: float, ay: float, bx: float, by: float, xy: FloatArray, lo: int, hi: int
) -> float:
    """Distance from segment a-b to the area of ``xy[lo:hi]`` (0 where they meet)."""
    if point_in_polygon(ax, ay, xy, lo, hi) or point_in_polygon(bx, by, xy, lo, hi):
        return 0.0
    best = np.inf
    j = hi - 1
    for i in range(lo, hi):
        cx, cy, dx, dy = xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1]
        if segments_cross(ax, ay, bx, by, cx, cy, dx, dy, 0.0):
            return 0.0
        best = min(best, segment_segment_dist2(ax, ay, bx, by, cx, cy, dx, dy))
        j = i
    return math.sqrt(best)


@leaf
def _slack(
    px: float,
    py: float,
    seg: FloatArray,
    p: int,
    n_seg: int,
    radius: FloatArray,
    reach: float,
) -> float:
    """How far point p lies outside plate p's footprint grown by ``reach`` [mm]: the least,
    over its segments k < n_seg (``seg (P, 3, 4)``: x0, y0, x1, y1), of its distance from
    segment k less ``radius[p, k] + reach``; -1 where it lies within one (by the squared
    distance)."""
    best = np.inf
    for k in range(n_seg):
        r = radius[p, k] + reach
        d2 = point_segment_dist2(px, py, seg[p, k, 0], seg[p, k, 1], seg[p, k, 2], seg[p, k, 3])
        if d2 < r * r:
            return -1.0
        best = min(best, math.sqrt(d2) - r)
    return best


@leaf
def _footprint(
    seg: FloatArray,
    p: int,
    a: int,
    joints: FloatArray,
    column: FloatArray,
    plate_joints: np.ndarray,
    kind: np.ndarray,
    of: np.ndarray,
    guide_ends: FloatArray,
    guide_arm: FloatArray,
    has_arm: bool,
) -> int:
    """Plate p's footprint at step a into ``seg[p] (3, 4)`` as segments (x0, y0, x1, y1; a
    disc is a segment of length 0); returns how many: a link's between each two of its
    joints, a connector's from its column ``column (A, J, 2)`` to its joint, the guide's
    axis and its arm."""
    if kind[p] == LINK:
        n = 0
        for u in range(3):
            for v in range(u + 1, 3):
                i, j = plate_joints[p, u], plate_joints[p, v]
                if i >= 0 and j >= 0:
                    seg[p, n, 0], seg[p, n, 1] = joints[a, i, 0], joints[a, i, 1]
                    seg[p, n, 2], seg[p, n, 3] = joints[a, j, 0], joints[a, j, 1]
                    n += 1
        return n
    if kind[p] == CONNECTOR:
        j = of[p]
        seg[p, 0, 0], seg[p, 0, 1] = column[a, j, 0], column[a, j, 1]
        seg[p, 0, 2], seg[p, 0, 3] = joints[a, j, 0], joints[a, j, 1]
        return 1
    for c in range(4):
        seg[p, 0, c] = guide_ends[c]
        seg[p, 1, c] = guide_arm[c]
    return 2 if has_arm else 1


@leaf
def _due(point: FloatArray, plate: FloatArray, a: int, slack: float) -> int:
    """The first step after a at which the motion summed since a, of a point ``point (A,)``
    and a plate ``plate (A,)`` (both from the sweep's start, so never decreasing), reaches
    ``slack``: the next step at which a test that left that slack at step a can pass; A
    when none does."""
    reach = point[a] + plate[a] + slack
    lo, hi = a + 1, point.size
    while lo < hi:
        mid = (lo + hi) // 2
        if point[mid] + plate[mid] >= reach:
            hi = mid
        else:
            lo = mid + 1
    return lo


@leaf
def _close_below(below: np.ndarray) -> bool:
    """Close ``below (P, P)`` transitively in place; whether a plate ends below itself."""
    n = below.shape[0]
    for k in range(n):
        for p in range(n):
            if below[p, k]:
                for q in range(n):
                    if below[k, q]:
                        below[p, q] = True
    for p in range(n):
        if below[p, p]:
            return True
    return False


@jit
def layering_conflict(
    xy: FloatArray,
    ux: float,
    uy: float,
    joints: FloatArray,
    frames: FloatArray,
    fam: FamilyArrays,
    scene: Scene,
    every_step: bool = False,
) -> bool:
    """Whether the stacking the sweep ``joints (A, J, 2)``, ``frames (A, K, 4)`` forces has
    a cycle, so that no depth ordering exists; xy: ``(J, 2)`` the joints at the first pose,
    (ux, uy) the slider guide's direction. Each test is made at the first step, then only at
    the steps `_due` finds, until it finds the point under the plate; with ``every_step``,
    at every step of the sweep, none skipped by the slack it had at an earlier one (what
    the tests hold the skipping to).
    """
    n_joints, n_steps = xy.shape[0], joints.shape[0]
    n_links = fam.plate_joints.shape[0]
    attach, has, on_fixed = _attachments(xy, fam, scene)
    # Plates: the links, then each joint's connector, then the guide.
    conn = np.full(n_joints, -1, dtype=np.int64)
    n_plates = n_links
    for j in range(n_joints):
        if has[j]:
            conn[j] = n_plates
            n_plates += 1
    sj = fam.slider_joint
    guide = n_plates if sj >= 0 else -1
    if sj >= 0:
        n_plates += 1
    kind = np.zeros(n_plates, dtype=np.int64)
    of = np.full(n_plates, -1, dtype=np.int64)  # a connector's joint
    for j in range(n_joints):
        if conn[j] >= 0:
            kind[conn[j]], of[conn[j]] = CONNECTOR, j
    if guide >= 0:
        kind[guide] = GUIDE
    # Stacks: which plates each pin passes through.
    on = np.zeros((n_plates, n_joints), dtype=np.bool_)
    for p in range(n_links):
        for a in range(3):
            if fam.plate_joints[p, a] >= 0:
                on[p, fam.plate_joints[p, a]] = True
    for j in range(n_joints):
        if conn[j] >= 0:
            on[conn[j], j] = True
    if guide >= 0:
        on[guide, sj] = True

    def fused(p: int, q: int) -> bool:
        # One rigid part (plates fused to one body) never collides with itself. The guide's
        # fixed body is not known here: it is taken as fused with every ground connector.
        if kind[p] == LINK or kind[q] == LINK:
            return False
        if kind[p] == GUIDE or kind[q] == GUIDE:
            other = q if kind[p] == GUIDE else p
            return kind[other] == CONNECTOR and fam.joint_body[of[other]] < 0
        bp, bq = fam.joint_body[of[p]], fam.joint_body[of[q]]
        if bp >= 0 or bq >= 0:
            return bp == bq
        return on_fixed[of[p]] == on_fixed[of[q]]

    w = scene.plate_half_width_mm
    margin = scene.layer_margin_mm
    radius = np.full((n_plates, 3), w)
    guide_ends = np.zeros(4)
    guide_arm = np.zeros(4)
    has_arm = False
    if guide >= 0:
        lo_s, hi_s = 0.0, 0.0
        for a in range(n_steps):
            s = (joints[a, sj, 0] - xy[sj, 0]) * ux + (joints[a, sj, 1] - xy[sj, 1]) * uy
            lo_s, hi_s = min(lo_s, s), max(hi_s, s)
        reach = scene.guide_reach_mm
        lo_s, hi_s = lo_s - reach, hi_s + reach
        ox, oy = xy[sj, 0], xy[sj, 1]
        guide_ends[0], guide_ends[1] = ox + lo_s * ux, oy + lo_s * uy
        guide_ends[2], guide_ends[3] = ox + hi_s * ux, oy + hi_s * uy
        radius[guide, 0] = scene.guide_half_width_mm
        has_arm = _guide_arm(guide_ends, scene, guide_arm)
    over_pin = np.zeros((n_plates, n_joints), dtype=np.bool_)
    over_column = np.zeros((n_plates, n_plates), dtype=np.bool_)  # plate over connector
    # The tests that can be made at all, listed once instead of sought at every step: a
    # plate over a pin it is not on, over the column of a connector it is not fused with,
    # and over the guide's column (plate, joint; the arm's with joint -1).
    pin_tests = np.empty((n_plates * n_joints, 2), dtype=np.int64)
    column_tests = np.empty((n_plates * n_joints + n_plates, 2), dtype=np.int64)
    n_pin = n_column = 0
    for p in range(n_plates):
        for j in range(n_joints):
            if not on[p, j]:
                pin_tests[n_pin, 0], pin_tests[n_pin, 1] = p, j
                n_pin += 1
        for j in range(n_joints):
            q = conn[j]
            if q >= 0 and q != p and not fused(p, q):
                column_tests[n_column, 0], column_tests[n_column, 1] = p, j
                n_column += 1
        if has_arm and p != guide and not fused(p, guide):
            column_tests[n_column, 0], column_tests[n_column, 1] = p, -1
            n_column += 1
    # The sweep's motion summed from its first step: how far at most each joint, each
    # connector's column and each plate has moved by each step. The distance from a point to
    # a segment changes by no more than the point and the segment's ends move, so a test
    # that left slack s at step a is not made again before the step at which the point's
    # and the plate's motion since a add up to s (`_due`).
    column = np.empty((n_steps, n_joints, 2))
    cum_joint = np.zeros((n_joints, n_steps))
    cum_column = np.zeros((n_joints, n_steps))
    cum_plate = np.zeros((n_plates, n_steps))  # the guide's row stays 0: it does not move
    still = np.zeros(n_steps)  # the guide's column, where its arm meets its fixed body
    moved = np.zeros(n_joints)
    for a in range(n_steps):
        if a > 0:
            # How far each joint moved: a bound the slacks' rounding allowance covers, so
            # the square root of the sum (not libm's slower, exactly rounded hypot).
            for j in range(n_joints):
                dx = joints[a, j, 0] - joints[a - 1, j, 0]
                dy = joints[a, j, 1] - joints[a - 1, j, 1]
                moved[j] = math.sqrt(dx * dx + dy * dy)
                cum_joint[j, a] = cum_joint[j, a - 1] + moved[j]
            for p in range(n_links):
                most = 0.0
                for u in range(3):
                    if fam.plate_joints[p, u] >= 0:
                        most = max(most, moved[fam.plate_joints[p, u]])
                cum_plate[p, a] = cum_plate[p, a - 1] + most
        for j in range(n_joints):
            if conn[j] < 0:
                continue
            cx, cy = attach[j, 0], attach[j, 1]
            b = fam.joint_body[j]
            if b >= 0:
                x, y, c, s = frames[a, b, 0], frames[a, b, 1], frames[a, b, 2], frames[a, b, 3]
                cx = x + c * attach[j, 0] - s * attach[j, 1]
                cy = y + s * attach[j, 0] + c * attach[j, 1]
            column[a, j, 0], column[a, j, 1] = cx, cy
            if a > 0:
                dx, dy = cx - column[a - 1, j, 0], cy - column[a - 1, j, 1]
                column_moved = math.sqrt(dx * dx + dy * dy)
                cum_column[j, a] = cum_column[j, a - 1] + column_moved
                cum_plate[conn[j], a] = cum_plate[conn[j], a - 1] + max(column_moved, moved[j])
    seg = np.empty((n_plates, 3, 4))
    pin_reach = scene.pin_radius_mm + margin
    for t in range(n_pin):
        p, j = pin_tests[t, 0], pin_tests[t, 1]
        a = 0
        while a < n_steps:
            n = _footprint(seg, p, a, joints, column, fam.plate_joints, kind, of, guide_ends,
                           guide_arm, has_arm)  # fmt: skip
            left = _slack(joints[a, j, 0], joints[a, j, 1], seg, p, n, radius, pin_reach)
            if left < 0.0:
                over_pin[p, j] = True
                break
            a = a + 1 if every_step else _due(cum_joint[j], cum_plate[p], a, left - _ROUNDING_MM)
    for t in range(n_column):
        p, j = column_tests[t, 0], column_tests[t, 1]
        q = conn[j] if j >= 0 else guide
        moves = cum_column[j] if j >= 0 else still
        a = 0
        while a < n_steps:
            n = _footprint(seg, p, a, joints, column, fam.plate_joints, kind, of, guide_ends,
                           guide_arm, has_arm)  # fmt: skip
            cx, cy = (column[a, j, 0], column[a, j, 1]) if j >= 0 else (guide_arm[0], guide_arm[1])
            left = _slack(cx, cy, seg, p, n, radius, w + margin)
            if left < 0.0:
                over_column[p, q] = True
                break
            a = a + 1 if every_step else _due(moves, cum_plate[p], a, left - _ROUNDING_MM)
    below = np.zeros((n_plates, n_plates), dtype=np.bool_)
    for j in range(n_joints):
        if conn[j] >= 0:
            for p in range(n_plates):
                if on[p, j] and p != conn[j]:
                    below[conn[j], p] = True  # the pin rises from its connector
    for p in range(n_plates):
        for q in range(n_plates):
            if over_column[p, q]:
                below[q, p] = True  # Eq. 16
    if _close_below(below):
        return True
    # Eq. 17, until nothing changes: forced to one side of one plate of a stack it passes
    # over, a plate is on that side of the whole stack.
    changed = True
    while changed:
        changed = False
        for p in range(n_plates):
            for j in range(n_joints):
                if not over_pin[p, j]:
                    continue
                # A plate fused to one of the stack may share a level with it instead
                # (`synthesis.layering.Outside.level_with`): no relation is forced then.
                sibling = False
                for q in range(n_plates):
                    sibling = sibling or (on[q, j] and fused(p, q))
                if sibling:
                    continue
                up = down = False
                for q in range(n_plates):
                    if on[q, j]:
                        up = up or below[q, p]
                        down = down or below[p, q]
                for q in range(n_plates):
                    if not on[q, j]:
                        continue
                    if up and not below[q, p]:
                        below[q, p] = True
                        changed = True
                    if down and not below[p, q]:
                        below[p, q] = True
                        changed = True
        if changed and _close_below(below):
            return True
    return False
