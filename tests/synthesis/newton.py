"""Test helpers: random linkages, and a generic solver that knows nothing of dyads.

`NewtonSolver` solves every moving joint at once by Gauss-Newton on the
link-length, crank-angle and slider constraints; `continuation` follows one
assembly branch by stepping the crank and starting from the previous solution.
It is the independent reference that `synthesis.kinematics.solve` is checked
against.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from linkwright.synthesis.linkage import Linkage, chain_linkage, slider_crank_linkage


def link_pairs(linkage: Linkage) -> list[tuple[int, int, float]]:
    """Every pair of joints of every link, with its first-pose distance (mm)."""
    index = {n: i for i, n in enumerate(linkage.joint_names)}
    xy = linkage.xy
    pairs = []
    for link in linkage.links:
        for a, b in itertools.combinations(link.joints, 2):
            i, j = index[a], index[b]
            pairs.append((i, j, float(np.hypot(*(xy[j] - xy[i])))))
    return pairs


class NewtonSolver:
    """Gauss-Newton on all the constraints of a linkage at a given crank angle.

    Residuals, all in mm: (|x_i - x_j|^2 - L^2) / (2 L) for every pair of every
    link (first order in the distance error), the crank tip's distance from the
    ray's line, cross((cos t, sin t), tip - ground), and for a slider the joint's
    distance from its guide. Gauss-Newton rather than Newton so that a redundant
    set of pairs (a link with 4 joints) would still work; for the chains the
    system is square.
    """

    def __init__(self, linkage: Linkage, direction: Sequence[float] | None = None) -> None:
        self.linkage = linkage
        self.pairs = link_pairs(linkage)
        self.xy0 = linkage.xy
        names = linkage.joint_names
        self.moving = [i for i, j in enumerate(linkage.joints) if not j.ground]
        self.column = {j: 2 * k for k, j in enumerate(self.moving)}
        self.ground = names.index(linkage.crank.ground)
        self.tip = names.index(linkage.crank.tip)
        self.slider = -1
        if linkage.slider is not None:
            self.slider = names.index(linkage.slider.joint)
            u = np.asarray(
                linkage.slider.direction if direction is None else direction, dtype=np.float64
            )
            self.u = u / np.hypot(*u)
            self.origin = self.xy0[self.slider].copy()
        self.scale = float(np.max(np.abs(self.xy0))) + 1.0

    def residual_and_jacobian(self, xy: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        rows = len(self.pairs) + 1 + (self.slider >= 0)
        r = np.zeros(rows)
        jac = np.zeros((rows, 2 * len(self.moving)))
        for row, (i, j, length) in enumerate(self.pairs):
            v = xy[i] - xy[j]
            r[row] = (v @ v - length * length) / (2.0 * length)
            if i in self.column:
                jac[row, self.column[i] : self.column[i] + 2] = v / length
            if j in self.column:
                jac[row, self.column[j] : self.column[j] + 2] = -v / length
        row = len(self.pairs)
        e = np.array([np.cos(t), np.sin(t)])
        w = xy[self.tip] - xy[self.ground]
        r[row] = e[0] * w[1] - e[1] * w[0]
        jac[row, self.column[self.tip] : self.column[self.tip] + 2] = (-e[1], e[0])
        if self.slider >= 0:
            row += 1
            w = xy[self.slider] - self.origin
            r[row] = self.u[0] * w[1] - self.u[1] * w[0]
            jac[row, self.column[self.slider] : self.column[self.slider] + 2] = (
                -self.u[1],
                self.u[0],
            )
        return r, jac

    def solve(self, start: np.ndarray, t: float, iterations: int = 40) -> tuple[np.ndarray, float]:
        """Joints ``(J, 2)`` from ``start`` at crank angle ``t`` (rad), and max residual (mm)."""
        xy = np.array(start, dtype=np.float64)
        cols = np.array(self.moving)
        for _ in range(iterations):
            r, jac = self.residual_and_jacobian(xy, t)
            dx = np.linalg.lstsq(jac, -r, rcond=None)[0]
            xy[cols] += dx.reshape(-1, 2)
            if np.max(np.abs(dx)) < 1e-14 * self.scale:
                break
        r, _ = self.residual_and_jacobian(xy, t)
        return xy, float(np.max(np.abs(r)))

    def sigma_min(self, xy: np.ndarray, t: float) -> float:
        """Smallest singular value of the (unit-row) Jacobian: 0 at a singular configuration."""
        _, jac = self.residual_and_jacobian(xy, t)
        return float(np.linalg.svd(jac, compute_uv=False)[-1])


def continuation(
    solver: NewtonSolver, crank_rad: np.ndarray, min_sigma: float = 1e-4
) -> tuple[np.ndarray, np.ndarray]:
    """Follow the branch of the first pose through ``crank_rad`` ``(A,)`` (crank_rad[0] first).

    Each step starts from a linear extrapolation of the last two solutions.
    Returns the joints ``(A', J, 2)`` and max residuals ``(A',)`` of the steps
    reached before the Jacobian became (nearly) singular or Newton failed.
    """
    path = [solver.xy0.copy()]
    residuals = [solver.solve(path[0], float(crank_rad[0]))[1]]
    for t in crank_rad[1:]:
        guess = path[-1] if len(path) < 2 else 2.0 * path[-1] - path[-2]
        xy, res = solver.solve(guess, float(t))
        if res > 1e-9 or solver.sigma_min(xy, float(t)) < min_sigma:
            break
        path.append(xy)
        residuals.append(res)
    return np.array(path), np.array(residuals)


# Random linkages -------------------------------------------------------------


def fourbar(q0: object, r0: object, p1: object, q1: object) -> Linkage:
    """The 4R four-bar (the K = 1 chain): ground q0 r0, crank q0-p1, coupler p1-q1, rocker r0-q1."""
    return chain_linkage(np.array([q0, r0, p1, q1], dtype=np.float64), ["coupler"])


def fourbar_from_lengths(
    rng: np.random.Generator, ground: float, crank: float, coupler: float, rocker: float
) -> Linkage:
    """A four-bar with these lengths (mm), placed and assembled at a random crank angle.

    Retries crank angles until the loop closes there; the branch is random.
    """
    q0 = rng.uniform(-50.0, 50.0, 2)
    g = rng.uniform(-np.pi, np.pi)
    r0 = q0 + ground * np.array([np.cos(g), np.sin(g)])
    for _ in range(1000):
        t = rng.uniform(-np.pi, np.pi)
        p1 = q0 + crank * np.array([np.cos(t), np.sin(t)])
        d = float(np.hypot(*(r0 - p1)))
        if abs(coupler - rocker) < d < coupler + rocker:
            break
    else:
        raise ValueError("these lengths never close")
    along = (coupler**2 - rocker**2 + d * d) / (2.0 * d)
    h = np.sqrt(coupler**2 - along**2) * rng.choice([-1.0, 1.0])
    e = (r0 - p1) / d
    q1 = p1 + along * e + h * np.array([-e[1], e[0]])
    return fourbar(q0, r0, p1, q1)


def fourbar_lengths(linkage: Linkage) -> tuple[float, float, float, float]:
    """(ground d, crank a, coupler b, rocker c) of a four-bar, mm."""
    q0, r0, p1, q1 = (linkage.xy[linkage.joint_index(n)] for n in ("q0", "r0", "p1", "q1"))
    return (
        float(np.hypot(*(r0 - q0))),
        float(np.hypot(*(p1 - q0))),
        float(np.hypot(*(q1 - p1))),
        float(np.hypot(*(q1 - r0))),
    )


def is_grashof(linkage: Linkage) -> bool:
    s, p, q, long = sorted(fourbar_lengths(linkage))
    return s + long <= p + q


def random_chain(rng: np.random.Generator, k_bodies: int, box_mm: float = 100.0) -> Linkage:
    """A K-body chain with joints uniform in a box: it may lock up anywhere."""
    xy = rng.uniform(0.0, box_mm, (3 * k_bodies + 1, 2))
    return chain_linkage(xy, [f"body{k}" for k in range(1, k_bodies + 1)])


def slider_crank(
    rng: np.random.Generator,
    crank_mm: float,
    coupler_mm: float,
    offset_mm: float,
    guide_rad: float,
    ahead: bool,
) -> tuple[Linkage, dict[str, float | np.ndarray]]:
    """An offset slider-crank with its closed-form parameters.

    In the guide frame (origin q0, x along u = (cos guide, sin guide), y along the
    normal n) the guide is y = offset and the slider sits at
    s = r cos(t - guide) + sigma sqrt(l^2 - (r sin(t - guide) - e)^2), with
    sigma = +1 when the slider is ahead of the crank tip along u.
    """
    q0 = rng.uniform(-50.0, 50.0, 2)
    u = np.array([np.cos(guide_rad), np.sin(guide_rad)])
    n = np.array([-u[1], u[0]])
    sigma = 1.0 if ahead else -1.0
    for _ in range(1000):
        t0 = rng.uniform(-np.pi, np.pi)
        h2 = coupler_mm**2 - (crank_mm * np.sin(t0 - guide_rad) - offset_mm) ** 2
        if h2 > 0.01 * coupler_mm**2:
            break
    else:
        raise ValueError("this slider-crank never closes")
    s0 = crank_mm * np.cos(t0 - guide_rad) + sigma * np.sqrt(h2)
    p1 = q0 + crank_mm * np.array([np.cos(t0), np.sin(t0)])
    q1 = q0 + s0 * u + offset_mm * n
    linkage = slider_crank_linkage(p1, q0, q1, u, "slider_body")
    params: dict[str, float | np.ndarray] = {
        "q0": q0,
        "u": u,
        "n": n,
        "r": crank_mm,
        "l": coupler_mm,
        "e": offset_mm,
        "sigma": sigma,
        "guide": guide_rad,
        "t0": float(t0),
    }
    return linkage, params
