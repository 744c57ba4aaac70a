"""Points in a polygon for synthesis's sampling, batched with numpy: the crossing-number
test, uniform samples by rejection, and an interior point (the compiled tests of the sweep
are in `synthesis.synth.geom`).
"""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from synthesis.geometry import FloatArray

BoolArray = NDArray[np.bool_]


def points_in_polygon(points: ArrayLike, polygon: ArrayLike) -> BoolArray:
    """Crossing-number test: ``points (..., 2)`` inside ``polygon (..., P, 2)`` -> ``(...)``.

    Points exactly on the boundary may go either way; callers test interior points only.
    """
    pts = np.asarray(points, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64)
    px, py = pts[..., 0, None], pts[..., 1, None]
    x0, y0 = poly[..., 0], poly[..., 1]
    x1, y1 = np.roll(x0, -1, axis=-1), np.roll(y0, -1, axis=-1)
    straddles = (y0 > py) != (y1 > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
    crossings = straddles & (px < x_cross)
    return np.asarray(np.logical_xor.reduce(crossings, axis=-1), dtype=bool)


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
