"""Compiled 2D geometry for synthesis: packed polygons, exact distances and crossings, and
signed distance fields that cull most tests with one lookup.

Every function here is a numba kernel on plain floats and arrays (lengths in mm), called per
candidate and crank step from `synthesis.synth.sweep`; `pack_polygons` and `distance_field`
build their inputs once per design.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.jit import jit, leaf

# A field cell of h mm: a point is within h / sqrt(2) of a node, whose exact value, less
# (or plus) that distance, bounds the point's distance (`field_lower_bound`).
_FIELD_NODES = 320  # nodes along the longer side of the scene
_NO_OBSTACLE = 1e300  # the lower bound of the distance to an empty set
# A squared distance beyond (CLEAR * bound)^2, or within (bound / CLEAR)^2, puts the
# distance itself beyond (within) the bound whatever the rounding of either, so a test that
# only compares it needs no hypot (libm's, a tenth of a multi-body synthesis) there: the
# verdict is the distance's own.
CLEAR = 1.0 + 1e-9


@leaf
def at_least(dx: float, dy: float, bound: float) -> bool:
    """Whether the distance ``hypot(dx, dy)`` is at least ``bound``, by its square where
    that is beyond doubt (`CLEAR`) and libm's hypot only near the bound."""
    if dx * dx + dy * dy > (CLEAR * bound) ** 2:
        return True
    return math.hypot(dx, dy) >= bound


@leaf
def at_most(dx: float, dy: float, bound: float) -> bool:
    """Whether the distance ``hypot(dx, dy)`` is at most ``bound``, as `at_least` does it."""
    if dx * dx + dy * dy < (bound / CLEAR) ** 2:
        return True
    return math.hypot(dx, dy) <= bound


class Polygons(NamedTuple):
    """Polygons packed for the kernels.

    xy: ``(V, 2)`` every vertex, polygon after polygon (counter-clockwise each); start:
    ``(P + 1,) int64`` polygon p is ``xy[start[p]:start[p + 1]]``; box: ``(P, 4)``
    (xmin, ymin, xmax, ymax); inner: ``(P, 2)`` a point strictly inside each.
    """

    xy: FloatArray
    start: np.ndarray
    box: FloatArray
    inner: FloatArray


def pack_polygons(polygons: Sequence[FloatArray], inner: Sequence[FloatArray]) -> Polygons:
    """Pack ``(n_i, 2)`` polygons with one interior point ``(2,)`` each."""
    if not polygons:
        return Polygons(
            np.zeros((0, 2)), np.zeros(1, dtype=np.int64), np.zeros((0, 4)), np.zeros((0, 2))
        )
    xy = np.concatenate([np.asarray(p, dtype=np.float64) for p in polygons])
    start = np.cumsum([0] + [len(p) for p in polygons]).astype(np.int64)
    box = np.array([[*np.min(p, axis=0), *np.max(p, axis=0)] for p in polygons], dtype=np.float64)
    return Polygons(xy, start, box, np.asarray(inner, dtype=np.float64).reshape(-1, 2))


class Field(NamedTuple):
    """A signed distance field of a set of polygons, sampled on a grid.

    values: ``(H, W)`` at nodes (x0 + i h, y0 + j h) as ``values[j, i]``: the exact distance
    to the nearest polygon edge, negative inside a polygon (so exact outside the polygons,
    and no lower than the signed distance inside). content: ``(4,)`` the bounding box
    of the polygons; empty: no polygons at all (every bound is huge).
    """

    values: FloatArray
    x0: float
    y0: float
    h: float
    content: FloatArray
    empty: bool


def distance_field(polygons: Polygons, scene: FloatArray) -> Field:
    """The field of ``polygons`` over ``scene`` ``(4,)`` (xmin, ymin, xmax, ymax) [mm]."""
    if polygons.box.shape[0] == 0:
        return Field(np.zeros((1, 1)), 0.0, 0.0, 1.0, np.zeros(4), True)
    content = np.array(
        [*polygons.box[:, :2].min(axis=0), *polygons.box[:, 2:].max(axis=0)], dtype=np.float64
    )
    lo = np.minimum(scene[:2], content[:2])
    hi = np.maximum(scene[2:], content[2:])
    h = float(np.max(hi - lo)) / (_FIELD_NODES - 1)
    lo, hi = lo - 2 * h, hi + 2 * h
    nx, ny = (int(math.ceil(v)) + 1 for v in (hi - lo) / h)
    values = _fill_field(polygons.xy, polygons.start, float(lo[0]), float(lo[1]), h, nx, ny)
    return Field(values, float(lo[0]), float(lo[1]), h, content, False)


@jit
def _fill_field(
    xy: FloatArray, start: np.ndarray, x0: float, y0: float, h: float, nx: int, ny: int
) -> FloatArray:
    out = np.empty((ny, nx))
    for j in range(ny):
        y = y0 + j * h
        for i in range(nx):
            x = x0 + i * h
            best = np.inf
            inside = False
            for p in range(start.size - 1):
                best = min(best, math.sqrt(point_boundary_dist2(x, y, xy, start[p], start[p + 1])))
                inside = inside or point_in_polygon(x, y, xy, start[p], start[p + 1])
            out[j, i] = -best if inside else best
    return out


# Footprints swept by the depth ordering -----------------------------------------------------


@jit
def footprint_gaps(
    ends_a: FloatArray, radii_a: FloatArray, ends_b: FloatArray, radii_b: FloatArray
) -> FloatArray:
    """``(A,)`` the gap [mm] between two footprints at each of A samples of a sweep (negative:
    they overlap), for `synthesis.layering`: footprint a is ``ends_a (A, Sa, 2, 2)``, its
    segments' two ends, and ``radii_a (Sa,)``, a capsule's radius about each; b likewise.

    The least over segment pairs of their distance (0 where they cross) less both radii,
    with every operation in the order of the whole-array numpy form that the sweep used
    before (tests/synthesis/test_layering.py keeps it, and holds this to it bit for bit), so
    the depth ordering's verdicts are those it gave.
    """
    n, sa, sb = ends_a.shape[0], ends_a.shape[1], ends_b.shape[1]
    out = np.empty(n)
    for s in range(n):
        best = np.inf
        for i in range(sa):
            a1x, a1y = ends_a[s, i, 0, 0], ends_a[s, i, 0, 1]
            b1x, b1y = ends_a[s, i, 1, 0], ends_a[s, i, 1, 1]
            for j in range(sb):
                a2x, a2y = ends_b[s, j, 0, 0], ends_b[s, j, 0, 1]
                b2x, b2y = ends_b[s, j, 1, 0], ends_b[s, j, 1, 1]
                # Each end of either segment against the other (the least of the four is
                # the same in any order: none is NaN).
                d = np.inf
                for e in range(2):
                    px, py = ends_a[s, i, e, 0], ends_a[s, i, e, 1]
                    d = min(d, _point_segment_distance(px, py, a2x, a2y, b2x, b2y))
                    px, py = ends_b[s, j, e, 0], ends_b[s, j, e, 1]
                    d = min(d, _point_segment_distance(px, py, a1x, a1y, b1x, b1y))
                ux, uy = b2x - a2x, b2y - a2y
                s1 = (ux * (a1y - a2y) - uy * (a1x - a2x)) * (ux * (b1y - a2y) - uy * (b1x - a2x))
                vx, vy = b1x - a1x, b1y - a1y
                s2 = (vx * (a2y - a1y) - vy * (a2x - a1x)) * (vx * (b2y - a1y) - vy * (b2x - a1x))
                if s1 < 0.0 and s2 < 0.0:
                    d = 0.0
                best = min(best, d - radii_a[i] - radii_b[j])
        out[s] = best
    return out


@leaf
def _point_segment_distance(
    px: float, py: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """Distance from point p to segment a-b: the projection clipped to the segment, then
    libm's hypot (numpy's too), each term in the order of `footprint_gaps`'s numpy form."""
    abx, aby = bx - ax, by - ay
    n2 = abx * abx + aby * aby
    t = 0.0
    if n2 > 0.0:
        t = min(max(((px - ax) * abx + (py - ay) * aby) / n2, 0.0), 1.0)
    return math.hypot(px - (ax + t * abx), py - (ay + t * aby))


# Points, segments, polygons -------------------------------------------------------------


@leaf
def point_segment_dist2(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance from point p to segment a-b."""
    dx, dy = bx - ax, by - ay
    n2 = dx * dx + dy * dy
    t = 0.0
    if n2 > 0.0:
        t = ((px - ax) * dx + (py - ay) * dy) / n2
        t = min(1.0, max(0.0, t))
    ex, ey = px - ax - t * dx, py - ay - t * dy
    return ex * ex + ey * ey


@leaf
def segments_cross(
    a0x: float,
    a0y: float,
    a1x: float,
    a1y: float,
    b0x: float,
    b0y: float,
    b1x: float,
    b1y: float,
    tol: float,
) -> bool:
    """Segments a and b cross with each end at least ``tol`` off the other's line.

    Touching (an end on the other segment, collinear overlap) is not crossing: sketched
    bodies often rest exactly on each other, and rounding must not turn that into a hit.
    """
    ax, ay = a1x - a0x, a1y - a0y
    bx, by = b1x - b0x, b1y - b0y
    la = tol * math.sqrt(ax * ax + ay * ay)
    lb = tol * math.sqrt(bx * bx + by * by)
    o1 = ax * (b0y - a0y) - ay * (b0x - a0x)
    o2 = ax * (b1y - a0y) - ay * (b1x - a0x)
    if not ((o1 > la and o2 < -la) or (o1 < -la and o2 > la)):
        return False
    o3 = bx * (a0y - b0y) - by * (a0x - b0x)
    o4 = bx * (a1y - b0y) - by * (a1x - b0x)
    return (o3 > lb and o4 < -lb) or (o3 < -lb and o4 > lb)


@leaf
def segment_segment_dist2(
    a0x: float,
    a0y: float,
    a1x: float,
    a1y: float,
    b0x: float,
    b0y: float,
    b1x: float,
    b1y: float,
) -> float:
    """Squared distance between segments a and b when they do not cross (their ends' least)."""
    return min(
        min(
            point_segment_dist2(a0x, a0y, b0x, b0y, b1x, b1y),
            point_segment_dist2(a1x, a1y, b0x, b0y, b1x, b1y),
        ),
        min(
            point_segment_dist2(b0x, b0y, a0x, a0y, a1x, a1y),
            point_segment_dist2(b1x, b1y, a0x, a0y, a1x, a1y),
        ),
    )


@leaf
def point_in_polygon(px: float, py: float, xy: FloatArray, lo: int, hi: int) -> bool:
    """Crossing-number test of p against polygon ``xy[lo:hi]`` (boundary: either way)."""
    inside = False
    j = hi - 1
    for i in range(lo, hi):
        xi, yi, xj, yj = xy[i, 0], xy[i, 1], xy[j, 0], xy[j, 1]
        if (yi > py) != (yj > py):
            x_cross = xi + (py - yi) * (xj - xi) / (yj - yi)
            if px < x_cross:
                inside = not inside
        j = i
    return inside


@leaf
def point_boundary_dist2(px: float, py: float, xy: FloatArray, lo: int, hi: int) -> float:
    """Squared distance from p to the boundary of polygon ``xy[lo:hi]``."""
    best = np.inf
    j = hi - 1
    for i in range(lo, hi):
        best = min(best, point_segment_dist2(px, py, xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1]))
        j = i
    return best


@leaf
def point_polygon_distance(px: float, py: float, xy: FloatArray, lo: int, hi: int) -> float:
    """Distance [mm] from p to the area of polygon ``xy[lo:hi]``: 0 inside."""
    if point_in_polygon(px, py, xy, lo, hi):
        return 0.0
    return math.sqrt(point_boundary_dist2(px, py, xy, lo, hi))


@leaf
def segment_polygon_gap(
    ax: float,
    ay: float,
    bx: float,
    by: float,
    xy: FloatArray,
    lo: int,
    hi: int,
    closed: bool,
    tol: float,
    limit: float = np.inf,
) -> float:
    """Gap [mm] between segment a-b and the boundary of ``xy[lo:hi]``; -1 if they cross.

    ``closed`` False treats ``xy[lo:hi]`` as a polyline (no edge back to the start). Edges
    whose boxes lie more than ``limit`` from the segment's are skipped: the gap returned is
    then at most ``limit``, still a lower bound of the true one.
    """
    best = limit * limit
    x0, x1, y0, y1 = (
        min(ax, bx) - limit,
        max(ax, bx) + limit,
        min(ay, by) - limit,
        max(ay, by) + limit,
    )
    first = lo if closed else lo + 1
    for i in range(first, hi):
        j = i - 1 if i > lo else hi - 1
        cx, cy, dx, dy = xy[j, 0], xy[j, 1], xy[i, 0], xy[i, 1]
        if (
            (cx < x0 and dx < x0)
            or (cx > x1 and dx > x1)
            or (cy < y0 and dy < y0)
            or (cy > y1 and dy > y1)
        ):
            continue
        if segments_cross(ax, ay, bx, by, cx, cy, dx, dy, tol):
            return -1.0
        best = min(best, segment_segment_dist2(ax, ay, bx, by, cx, cy, dx, dy))
    return math.sqrt(best)


# Fields -----------------------------------------------------------------------------------


@leaf
def field_lower_bound(field: Field, px: float, py: float) -> float:
    """A lower bound [mm] on the distance from p to the field's polygons (<= 0: maybe inside).

    Inside the grid: the nearest node's value less its distance from p (distance is
    1-Lipschitz and node values are exact outside the polygons, and <= 0 inside). Outside
    it: the distance to the polygons' bounding box, which every polygon lies in.
    """
    if field.empty:
        return _NO_OBSTACLE
    values, h = field.values, field.h
    fx, fy = (px - field.x0) / h, (py - field.y0) / h
    ny, nx = values.shape
    if 0.0 <= fx < nx - 1 and 0.0 <= fy < ny - 1:
        i, j = int(fx + 0.5), int(fy + 0.5)
        dx, dy = (fx - i) * h, (fy - j) * h
        return values[j, i] - math.sqrt(dx * dx + dy * dy)
    box = field.content
    dx = max(box[0] - px, 0.0, px - box[2])
    dy = max(box[1] - py, 0.0, py - box[3])
    return math.sqrt(dx * dx + dy * dy)


@leaf
def field_upper_bound(field: Field, px: float, py: float) -> float:
    """An upper bound [mm] on the signed distance from p to the field's polygons (negative:
    p is that deep inside one); huge outside the grid and for an empty field."""
    if field.empty:
        return _NO_OBSTACLE
    values, h = field.values, field.h
    fx, fy = (px - field.x0) / h, (py - field.y0) / h
    ny, nx = values.shape
    if 0.0 <= fx < nx - 1 and 0.0 <= fy < ny - 1:
        i, j = int(fx + 0.5), int(fy + 0.5)
        dx, dy = (fx - i) * h, (fy - j) * h
        return values[j, i] + math.sqrt(dx * dx + dy * dy)
    return _NO_OBSTACLE
