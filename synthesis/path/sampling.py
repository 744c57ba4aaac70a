"""Feature-identification sampling of the paper's Sec. 4.2 (Algorithm 1).

Features are local maxima of the squared exterior angle on the finely
resampled curve above median + 10 MAD; the other samples are spread evenly in
arc length between them. A curve without features gets uniform samples, one at
its point of maximal curvature.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.curve import resample_closed

# The "high resolution array" of Sec. 4.2.
FINE_POINTS = 1000
# Algorithm 1, line 5: keep maxima above median + 10 MAD.
MAD_FACTOR = 10.0


# Stencil of the exterior angle, in samples: segments i-k -> i and i -> i+k. With k = 1
# the linear resampling of a drawn polyline makes theta zero on straight pieces and
# spiky at the input's own vertices; k = 3 averages that out and keeps sharp turns sharp.
STENCIL = 3


def squared_exterior_angles(points: ArrayLike, k: int = STENCIL) -> FloatArray:
    """``(P,)``: theta_i^2, theta_i the turn between segments i-k -> i and i -> i+k [rad^2]."""
    p = np.asarray(points, dtype=np.float64)
    v_in = p - np.roll(p, k, axis=0)
    v_out = np.roll(p, -k, axis=0) - p
    cross = v_in[:, 0] * v_out[:, 1] - v_in[:, 1] * v_out[:, 0]
    dot = np.sum(v_in * v_out, axis=1)
    return np.arctan2(cross, dot) ** 2


def feature_indices(theta2: ArrayLike, min_gap: int = 1) -> NDArray[np.intp]:
    """Algorithm 1: indices of strict local maxima of ``theta2`` above median + 10 MAD.

    Beyond the paper: of maxima closer than ``min_gap`` samples only the sharpest
    is kept, since resampling a drawn polyline leaves ripples of several maxima
    on one sharp turn, and n samples spent on one turn describe nothing else.
    """
    th = np.asarray(theta2, dtype=np.float64)
    p = th.size
    peak = (th > np.roll(th, 1)) & (th >= np.roll(th, -1))
    m = np.median(th)
    mad = np.median(np.abs(th - m))
    found = np.flatnonzero(peak & (th > m + MAD_FACTOR * mad))
    kept: list[int] = []
    for i in found[np.argsort(th[found])[::-1]]:
        if all(min(abs(i - k), p - abs(i - k)) >= min_gap for k in kept):
            kept.append(int(i))
    return np.sort(np.array(kept, dtype=np.intp))


def feature_sample_indices(points: ArrayLike, n: int) -> NDArray[np.intp]:
    """Indices into the evenly spaced closed curve ``points`` ``(P, 2)`` of n samples, in order.

    With more features than n, the n sharpest are kept.
    """
    th = squared_exterior_angles(points)
    p = len(th)
    feats = feature_indices(th, max(1, p // (2 * n)))
    if feats.size == 0:
        feats = np.array([int(np.argmax(th))])
    if feats.size >= n:
        return np.sort(feats[np.argsort(th[feats])[::-1][:n]])
    feats = np.sort(feats)
    # Gaps between consecutive features, in samples (= arc length on an even resampling).
    gaps = (np.roll(feats, -1) - feats) % p
    gaps[gaps == 0] = p
    rest = n - feats.size
    share = rest * gaps / gaps.sum()
    count = np.floor(share).astype(int)
    # Largest remainder, so the counts add up to n exactly.
    for i in np.argsort(share - count)[::-1][: rest - int(count.sum())]:
        count[i] += 1
    out = list(feats)
    for f, g, c in zip(feats, gaps, count, strict=True):
        out += [(f + round(g * (j + 1) / (c + 1))) % p for j in range(c)]
    return np.sort(np.unique(np.array(out, dtype=np.intp)))


def feature_samples(points: ArrayLike, n: int, fine: int = FINE_POINTS) -> FloatArray:
    """``(n', 2)`` samples T_1..T_n' (n' <= n, in curve order) of a closed curve ``(P, 2)``."""
    dense = resample_closed(points, fine)
    return dense[feature_sample_indices(dense, n)]
