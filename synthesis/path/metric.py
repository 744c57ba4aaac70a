"""Q, the normalized Hausdorff distance of the paper's Sec. 4.1, in percent.

Both curves are resampled densely and evenly in arc length, so Q measures the
curves, not where their points happen to lie; d is normalised by the input
curve's max(dx, dy).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.curve import resample_closed

# Points per curve: with 1024 the discretisation error of d is below 0.1 % of the
# perimeter, far below the 1 % and 5 % levels that matter.
DENSE_POINTS = 1024


def hausdorff(a: ArrayLike, b: ArrayLike) -> float:
    """The symmetric Hausdorff distance between point sets ``(P, 2)`` and ``(R, 2)``."""
    from scipy.spatial import cKDTree

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    # Exact nearest neighbours from k-d trees (not the expansion of `squared_distances`,
    # whose rounding would make Q of identical curves 1e-6 % instead of 0).
    ab = cKDTree(b).query(a, k=1)[0]
    ba = cKDTree(a).query(b, k=1)[0]
    return float(max(ab.max(), ba.max()))


def q_percent(target: ArrayLike, candidate: ArrayLike, n: int = DENSE_POINTS) -> float:
    """Q [%] of closed polyline ``candidate`` ``(R, 2)`` against ``target`` ``(P, 2)``.

    Normalised by the target's max(dx, dy), as the paper does with the input curve.
    """
    t = resample_closed(target, n)
    c = resample_closed(candidate, n)
    size = float(np.max(np.ptp(np.asarray(target, dtype=np.float64), axis=0)))
    return 100.0 * hausdorff(t, c) / size


def squared_distances(a: FloatArray, b: FloatArray) -> FloatArray:
    """``(S, R, P)``: squared distances between points ``(S, R, 2)`` and ``(P, 2)``.

    Expanded as |a|^2 + |b|^2 - 2 a.b, one matrix product instead of an (S, R, P, 2)
    temporary; clamped at 0 against rounding.
    """
    cross = a @ b.T
    d2 = np.sum(a * a, axis=-1)[..., None] + np.sum(b * b, axis=-1) - 2.0 * cross
    return np.maximum(d2, 0.0)


def q_batch(target: ArrayLike, candidates: ArrayLike) -> FloatArray:
    """``(S,)`` Q [%] of ``(S, R, 2)`` point sets against ``(P, 2)`` target points, batched.

    A cheaper proxy than `q_percent` (no resampling of the candidates): for ranking.
    """
    t = np.asarray(target, dtype=np.float64)
    c = np.asarray(candidates, dtype=np.float64)
    size = float(np.max(np.ptp(t, axis=0)))
    d2 = squared_distances(c, t)  # (S, R, P)
    d = np.sqrt(np.maximum(d2.min(axis=1).max(axis=1), d2.min(axis=2).max(axis=1)))
    return 100.0 * d / size
