"""2D outlines of the parts, cut into convex pieces, and extruded into 2.5D prisms.

MuJoCo collides a mesh as its convex hull, so a non-convex outline (an L-shaped
bed frame, a truck body) must become several convex meshes, one geom each: a
constrained Delaunay triangulation merged greedily back into convex parts.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import MultiPoint, Polygon

from linkwright.synthesis.geometry import FloatArray, signed_area

# Relative area tolerance of the convexity test (|area(hull) - area| / area): floating
# round-off of shapely's union is ~1e-15; a real notch is far larger.
_CONVEX_RTOL = 1e-9


def capsule_outline(a: ArrayLike, b: ArrayLike, radius_mm: float, segments: int) -> FloatArray:
    """``(P, 2)`` CCW outline of the points within ``radius_mm`` of segment a-b, as the
    printer gets it: the hull of two ``segments``-gons with their vertices on the circles
    (`fabrication.parts.capsule`)."""
    t = 2.0 * np.pi * np.arange(segments) / segments
    ring = radius_mm * np.column_stack([np.cos(t), np.sin(t)])
    points = np.concatenate([np.asarray(a)[:2] + ring, np.asarray(b)[:2] + ring])
    hull = MultiPoint(points).convex_hull
    return _ccw(np.asarray(hull.exterior.coords)[:-1])


def convex_pieces(polygon_mm: ArrayLike) -> list[FloatArray]:
    """Cut a simple polygon ``(P, 2)`` into convex polygons ``(Q, 2)``, CCW, that tile it."""
    polygon = Polygon(np.asarray(polygon_mm, dtype=np.float64))
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon).buffer(0)
    if _is_convex(polygon):
        return [_ccw(np.asarray(polygon.exterior.coords)[:-1])]
    triangles = list(shapely.constrained_delaunay_triangles(polygon).geoms)
    pieces: list[Polygon] = [t for t in triangles if t.area > 0.0]
    # Hertel-Mehlhorn style: merge two pieces sharing an edge while the union stays
    # convex. Greedy, so not always the fewest pieces, but at most 4x the optimum.
    merged = True
    while merged:
        merged = False
        for i in range(len(pieces)):
            for k in range(i + 1, len(pieces)):
                shared = pieces[i].boundary.intersection(pieces[k].boundary)
                if shared.length <= 0.0:
                    continue
                union = shapely.union(pieces[i], pieces[k])
                if isinstance(union, Polygon) and _is_convex(union):
                    pieces[i] = shapely.simplify(union, 0.0)
                    del pieces[k]
                    merged = True
                    break
            if merged:
                break
    return [_ccw(np.asarray(p.exterior.coords)[:-1]) for p in pieces]


def prism(polygon_m: ArrayLike, z0_m: float, z1_m: float) -> tuple[FloatArray, np.ndarray]:
    """A closed triangle mesh of a convex polygon ``(P, 2)`` extruded from ``z0_m`` to ``z1_m``.

    Returns vertices ``(2P, 3) float64`` and faces ``(4P - 4, 3) int`` wound outwards.
    """
    p = _ccw(np.asarray(polygon_m, dtype=np.float64))
    n = len(p)
    bottom = np.column_stack([p, np.full(n, z0_m)])
    top = np.column_stack([p, np.full(n, z1_m)])
    vertices = np.concatenate([bottom, top])
    faces = []
    for i in range(1, n - 1):  # fans: the bottom seen from below, the top from above
        faces.append((0, i + 1, i))
        faces.append((n, n + i, n + i + 1))
    for i in range(n):
        j = (i + 1) % n
        faces.append((i, j, n + j))
        faces.append((i, n + j, n + i))
    return vertices, np.asarray(faces, dtype=np.int64)


def _is_convex(polygon: Polygon) -> bool:
    area = polygon.area
    return area > 0.0 and abs(polygon.convex_hull.area - area) <= _CONVEX_RTOL * area


def _ccw(points: FloatArray) -> FloatArray:
    return points if signed_area(points) > 0.0 else points[::-1].copy()
