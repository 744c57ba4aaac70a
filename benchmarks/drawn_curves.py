"""Closed curves people draw, for the path benchmark's ``--drawn`` mode (issue 14, item 4).

A seeded generator of geometric shapes that are not four-bar coupler curves: rounded
triangles, squares and pentagons, teardrops, kidneys, the outlines of the letters D, O,
C and L, figure-eights (self-intersecting, which ``curve.json`` accepts), straight-line-
with-return loops, superellipses, hearts and smooth star-ish blobs. Each is sized like a
desk prototype (``SIZE_MM``: max(dx, dy) of its bounding box), turned, placed on the
sheet, and resampled evenly by arc length. Each curve draws its variation (aspect ratio,
rounding, rotation, size, position) from its own generator seeded by ``(seed, index)``,
so the first N curves of a set are the set of N.

    .venv/bin/python benchmarks/drawn_curves.py OUT_FOLDER [--curves 24] [--seed 2026]

writes them as ``OUT_FOLDER/NAME.json`` for ``linkwright path`` and ``linkwright batch path``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.curve import Curve, resample_closed, save_curve

# max(dx, dy) of a curve [mm]: a desk prototype's coupler curve.
SIZE_MM = (45.0, 140.0)
POINTS = 320  # points per curve, evenly spaced in arc length
_DENSE = 4000  # points of the construction polyline before the final resampling
_DECIMALS = 4  # mm, so that a curve written as curve.json reads back the same

Rng = np.random.Generator
Shape = Callable[[Rng], tuple[FloatArray, float]]


def _arc(centre: Sequence[float], r: float, a0: float, sweep: float, n: int = 64) -> FloatArray:
    t = a0 + sweep * np.linspace(0.0, 1.0, n)
    return np.stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t)], axis=-1)


def _fillet(vertices: FloatArray, radii: ArrayLike) -> FloatArray:
    """A polygon ``(K, 2)`` (simple, any orientation) with each corner rounded by a circular
    arc of its radius, tangent to both edges; convex and concave corners alike. A radius
    is cut to what the shorter of its two edges allows (half of it)."""
    v = np.asarray(vertices, dtype=np.float64)
    k = len(v)
    r_all = np.broadcast_to(np.asarray(radii, dtype=np.float64), (k,))
    out = []
    for i in range(k):
        prev, here, nxt = v[i - 1], v[i], v[(i + 1) % k]
        d_in, d_out = here - prev, nxt - here
        len_in, len_out = float(np.hypot(*d_in)), float(np.hypot(*d_out))
        d_in, d_out = d_in / len_in, d_out / len_out
        turn = math.atan2(
            float(d_in[0] * d_out[1] - d_in[1] * d_out[0]), float(np.dot(d_in, d_out))
        )
        half = math.tan(abs(turn) / 2.0)
        r = min(float(r_all[i]), 0.5 * min(len_in, len_out) / max(half, 1e-12))
        if r <= 0.0 or abs(turn) < 1e-9:
            out.append(here[None])
            continue
        p1 = here - d_in * r * half
        left = np.array([-d_in[1], d_in[0]])
        centre = p1 + math.copysign(r, turn) * left
        a0 = math.atan2(*(p1 - centre)[::-1])
        out.append(_arc(centre, r, a0, turn, 32))
    return np.vstack(out)


def _regular(k: int, rng: Rng) -> tuple[FloatArray, float]:
    angles = np.pi / 2 + 2 * np.pi * np.arange(k) / k
    pts = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    pts[:, 0] *= rng.uniform(1.0, 1.6)  # aspect ratio, before rounding: the arcs stay round
    edge = float(np.min(np.hypot(*np.diff(np.vstack([pts, pts[:1]]), axis=0).T)))
    return _fillet(pts, rng.uniform(0.08, 0.3) * edge), rng.uniform(0, 2 * np.pi)


def rounded_triangle(rng: Rng) -> tuple[FloatArray, float]:
    return _regular(3, rng)


def rounded_square(rng: Rng) -> tuple[FloatArray, float]:
    return _regular(4, rng)


def rounded_pentagon(rng: Rng) -> tuple[FloatArray, float]:
    return _regular(5, rng)


def teardrop(rng: Rng) -> tuple[FloatArray, float]:
    """x = cos t, y = sin t sin^m(t/2): round at one end, a point at the other."""
    t = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    m = rng.uniform(1.0, 2.5)
    pts = np.stack([np.cos(t), np.sin(t) * np.sin(t / 2) ** m], axis=-1)
    pts[:, 0] *= rng.uniform(0.9, 1.5)
    return pts, rng.uniform(0, 2 * np.pi)


def kidney(rng: Rng) -> tuple[FloatArray, float]:
    """An ellipse in polar form with a smooth dent in one long side (r > 0: simple)."""
    th = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    a, b = rng.uniform(1.3, 1.8), 1.0
    r = a * b / np.hypot(b * np.cos(th), a * np.sin(th))
    off = np.angle(np.exp(1j * (th - np.pi / 2)))
    r *= 1.0 - rng.uniform(0.25, 0.45) * np.exp(-0.5 * (off / rng.uniform(0.35, 0.6)) ** 2)
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=-1), rng.uniform(0, 2 * np.pi)


def _upright(rng: Rng) -> float:
    """A letter's rotation: drawn nearly upright."""
    return float(rng.uniform(-0.15, 0.15))


def letter_d(rng: Rng) -> tuple[FloatArray, float]:
    """A stem, two short bars, and a half-ellipse bowl; the stem's corners rounded."""
    h, w = 1.0, rng.uniform(0.7, 1.0)
    bar = rng.uniform(0.25, 0.45) * w
    th = np.linspace(np.pi / 2, -np.pi / 2, 120)
    bowl = np.stack([bar + (w - bar) * np.cos(th), h / 2 + h / 2 * np.sin(th)], axis=-1)
    pts = np.vstack([[[0.0, 0.0], [0.0, h]], bowl])
    radii = np.zeros(len(pts))
    radii[:2] = rng.uniform(0.03, 0.1)
    return _fillet(pts, radii), _upright(rng)


def letter_o(rng: Rng) -> tuple[FloatArray, float]:
    """The outer contour of an O: a tall, slightly squarish oval."""
    return _superellipse(rng.uniform(2.15, 2.6), rng.uniform(1.15, 1.45)), _upright(rng)


def letter_c(rng: Rng) -> tuple[FloatArray, float]:
    """A ring sector with round ends: outer arc, end cap, inner arc back, end cap."""
    ri, alpha = rng.uniform(0.5, 0.68), rng.uniform(0.5, 0.9)
    rc, rm = (1 - ri) / 2, (1 + ri) / 2
    outer = _arc((0, 0), 1.0, alpha, 2 * np.pi - 2 * alpha, 400)
    beta = 2 * np.pi - alpha
    cap1 = _arc((rm * np.cos(beta), rm * np.sin(beta)), rc, beta, np.pi, 60)
    inner = _arc((0, 0), ri, beta, -(2 * np.pi - 2 * alpha), 300)
    cap2 = _arc((rm * np.cos(alpha), rm * np.sin(alpha)), rc, alpha + np.pi, np.pi, 60)
    pts = np.vstack([outer, cap1[1:-1], inner, cap2[1:-1]])
    pts[:, 1] *= rng.uniform(1.0, 1.25)
    return pts, _upright(rng)


def letter_l(rng: Rng) -> tuple[FloatArray, float]:
    """An L: a stem and a foot of one thickness, corners slightly rounded, the inner one more."""
    h, w = 1.0, rng.uniform(0.6, 0.9)
    t = rng.uniform(0.25, 0.38)
    pts = np.array([[0, 0], [w, 0], [w, t], [t, t], [t, h], [0, h]], dtype=np.float64)
    outer = rng.uniform(0.02, 0.06)
    radii = [outer, outer, outer, rng.uniform(0.04, 0.12), outer, outer]
    return _fillet(pts, radii), _upright(rng)


def figure_eight(rng: Rng) -> tuple[FloatArray, float]:
    """A lemniscate of Gerono with unequal lobes; it crosses itself once, at the waist."""
    t = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    k = rng.uniform(0.0, 0.35)
    h = rng.uniform(0.7, 1.1)
    pts = np.stack([np.cos(t), h * np.sin(t) * np.cos(t) * (1 + k * np.cos(t))], axis=-1)
    return pts, rng.uniform(0, 2 * np.pi)


def _blur(pts: FloatArray, width: float) -> FloatArray:
    """Round a closed polyline's corners: evenly resampled, then a Gaussian along arc
    length (``width`` in units of the perimeter). Straight runs stay straight."""
    dense = resample_closed(pts, _DENSE)
    sigma = width * _DENSE
    k = np.arange(-int(4 * sigma), int(4 * sigma) + 1)
    g = np.exp(-0.5 * (k / sigma) ** 2)
    g /= g.sum()
    out = np.zeros_like(dense)
    for shift, weight in zip(k, g, strict=True):
        out += weight * np.roll(dense, -int(shift), axis=0)
    return out


def straight_return(rng: Rng) -> tuple[FloatArray, float]:
    """The straight-line task: a long straight run and a curved (skewed) return, the two
    joints rounded."""
    half = 1.0
    h = rng.uniform(0.5, 1.0)
    k = rng.uniform(-0.3, 0.3)
    phi = np.linspace(0, np.pi, 400)
    ret = np.stack([half * np.cos(phi), h * np.sin(phi) * (1 + k * np.cos(phi))], axis=-1)
    pts = _blur(ret, rng.uniform(0.006, 0.015))
    return pts, rng.uniform(0, 2 * np.pi)


def _superellipse(n: float, aspect: float) -> FloatArray:
    t = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    return np.stack(
        [np.sign(c) * np.abs(c) ** (2 / n), aspect * np.sign(s) * np.abs(s) ** (2 / n)], -1
    )


def superellipse(rng: Rng) -> tuple[FloatArray, float]:
    """|x|^n + |y/a|^n = 1 with n of 3 to 6: a squircle."""
    return _superellipse(rng.uniform(3.0, 6.0), rng.uniform(1.0, 1.6)), rng.uniform(0, 2 * np.pi)


def heart(rng: Rng) -> tuple[FloatArray, float]:
    """The classic parametric heart (a dent at the top, a point at the bottom)."""
    t = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    pts = np.stack([x * rng.uniform(0.85, 1.15), y], axis=-1)
    return pts, _upright(rng)


def blob(rng: Rng) -> tuple[FloatArray, float]:
    """A smooth star-ish blob: r(θ) = 1 + a low-order Fourier series, one order dominant."""
    th = np.linspace(0, 2 * np.pi, _DENSE, endpoint=False)
    r = np.ones_like(th)
    main = int(rng.integers(3, 6))
    for order in range(2, 7):
        amp = rng.uniform(0.12, 0.28) if order == main else rng.uniform(0.0, 0.06)
        r += amp * np.cos(order * th + rng.uniform(0, 2 * np.pi))
    return np.stack([r * np.cos(th), r * np.sin(th)], axis=-1), rng.uniform(0, 2 * np.pi)


# The kinds in the order the set cycles through them: the first curves are all different.
KINDS: dict[str, Shape] = {
    "rounded-square": rounded_square,
    "teardrop": teardrop,
    "kidney": kidney,
    "letter-D": letter_d,
    "figure-eight": figure_eight,
    "straight-return": straight_return,
    "superellipse": superellipse,
    "heart": heart,
    "blob": blob,
    "rounded-triangle": rounded_triangle,
    "letter-C": letter_c,
    "letter-L": letter_l,
    "letter-O": letter_o,
    "rounded-pentagon": rounded_pentagon,
}


def kind_of(name: str) -> str:
    """The kind of a drawn curve's name: ``rounded-square-1`` -> ``rounded-square``."""
    return name.rsplit("-", 1)[0]


def drawn_curves(n: int = 24, seed: int = 2026) -> list[Curve]:
    """``n`` drawn closed curves [mm], ``POINTS`` points each, reproducible from ``seed``."""
    kinds = list(KINDS.items())
    out = []
    for i in range(n):
        kind, shape = kinds[i % len(kinds)]
        rng = np.random.default_rng([seed, i])
        pts, angle = shape(rng)
        c, s = math.cos(angle), math.sin(angle)
        pts = pts @ np.array([[c, s], [-s, c]])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        size = rng.uniform(*SIZE_MM)
        centre = rng.uniform(60.0, 140.0, 2)  # on the sheet, in the first quadrant
        pts = centre + (pts - (lo + hi) / 2) * (size / float(np.max(hi - lo)))
        pts = np.round(resample_closed(pts, POINTS), _DECIMALS)
        out.append(Curve(pts, f"{kind}-{i // len(kinds) + 1}"))
    return out


def write_drawn_set(folder: str | Path, n: int = 24, seed: int = 2026) -> list[Path]:
    """Write ``drawn_curves(n, seed)`` as ``folder/NAME.json`` (curve.json format); the paths."""
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    paths = []
    for curve in drawn_curves(n, seed):
        path = root / f"{curve.name}.json"
        save_curve(curve, path)
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--curves", type=int, default=24)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    for path in write_drawn_set(args.folder, args.curves, args.seed):
        print(path)


if __name__ == "__main__":
    main()
