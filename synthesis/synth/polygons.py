"""Points in a polygon for synthesis's sampling: the crossing-number test over a batch
(compiled, on `synthesis.synth.geom`'s test), uniform samples by rejection, and an interior
point.
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.geom import point_in_polygon
from linkwright.synthesis.synth.jit import jit

BoolArray = NDArray[np.bool_]


@jit
def points_in_polygon(points: FloatArray, polygon: FloatArray) -> BoolArray:
    """Crossing-number test: ``points (S, 2)`` inside ``polygon (P, 2)`` -> ``(S,)``.

    Points exactly on the boundary may go either way; callers test interior points only.
    """
    out = np.empty(points.shape[0], dtype=np.bool_)
    for s in range(points.shape[0]):
        out[s] = point_in_polygon(points[s, 0], points[s, 1], polygon, 0, polygon.shape[0])
    return out


def sample_in_polygon(rng: np.random.Generator, polygon: ArrayLike, n: int) -> FloatArray:
    """``(n, 2)`` points uniform in ``polygon (P, 2)``, by rejection from its bounding box."""
    poly = np.asarray(polygon, dtype=np.float64)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    fill = abs(float(shapely.area(shapely.polygons(poly)))) / float(np.prod(hi - lo))
    out = np.empty((0, 2))
    while out.shape[0] < n:
        want = int(1.2 * (n - out.shape[0]) / max(fill, 1e-3)) + 16
        pts = rng.uniform(lo, hi, size=(want, 2))
        out = np.concatenate([out, pts[points_in_polygon(pts, poly)]])
    return out[:n]


def inner_point(polygon: ArrayLike) -> FloatArray:
    """``(2,)`` a point strictly inside ``polygon (P, 2)`` (its centroid when that is inside)."""
    shape = shapely.polygons(np.asarray(polygon, dtype=np.float64))
    point = shapely.point_on_surface(shape)
    return np.array(shapely.get_coordinates(point)[0], dtype=np.float64)
