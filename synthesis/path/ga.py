"""The baseline: the genetic algorithm of Cabrera, Simon and Prado (2002), as in Sec. 5.2.

Precision-point formulation: an individual is the 8 defining parameters plus
one crank angle per sample point; fitness is the sum of squared distances from
the sample points to the coupler points at those angles, plus penalties for
breaking Grashof (with the security constant) and for crank angles out of
sequence. Cabrera et al.'s operators are differential: a mutant x_r1 + F (x_r2
- x_r3), binomial crossover with rate CR, and one-to-one replacement of the
parent by a better child. The whole population is evaluated as one numpy batch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.fourbar import (
    N_GENERAL,
    N_PARAMS,
    SECURITY,
    coupler_points,
    grashof_margins,
)
from linkwright.synthesis.path.local import clip_to_space
from linkwright.synthesis.path.metric import q_percent

# Penalty weights M1 (Grashof) and M2 (order of the crank angles) of Cabrera et al.
_M_GRASHOF = 100.0
_M_ORDER = 10.0


@dataclass(frozen=True, slots=True)
class GASettings:
    """population NP, differential weight F, crossover rate CR, generations between Q checks."""

    population: int = 200
    f: float = 0.7
    cr: float = 0.9
    check_every: int = 200
    seed: int = 0
    security: float = SECURITY
    general: bool = False  # individuals carry CE_normal too: the general four-bar


@dataclass(frozen=True)
class GAResult:
    params: FloatArray  # (8,), or (9,) general
    branch: int
    q: float
    generations: int


def _fitness(
    pop: FloatArray, branch: int, targets: FloatArray, security: float, dim: int = N_PARAMS
) -> FloatArray:
    """``(S,)`` Cabrera et al.'s penalised objective of individuals ``(S, dim + n)``."""
    params = pop[:, :dim]
    theta = pop[:, dim:]
    conf = coupler_points(params, np.full(len(pop), branch), theta)
    error = np.sum((conf.E - targets[None]) ** 2, axis=(1, 2))
    grashof = np.sum(np.minimum(grashof_margins(params, security), 0.0) ** 2, axis=1)
    # The crank passes the points in order within one turn: steps in [0, 2 pi).
    steps = np.diff(theta, axis=1)
    order = (
        np.sum(np.minimum(steps, 0.0) ** 2, axis=1)
        + np.maximum(theta[:, -1] - theta[:, 0] - 2 * np.pi, 0.0) ** 2
    )
    closes = np.sum(~conf.valid, axis=1)
    return error + _M_GRASHOF * (grashof + closes) + _M_ORDER * order


def run_ga(
    targets: ArrayLike,
    branch: int,
    dense: ArrayLike,
    time_limit_s: float,
    threshold_q: float = 0.0,
    settings: GASettings = GASettings(),
) -> GAResult:
    """Evolve until ``time_limit_s`` or Q < ``threshold_q``; the best individual, scored by Q.

    targets: ``(n, 2)`` sample points; dense: ``(P, 2)`` the curve Q is measured on
    (normalised frame, like the search box: coordinates in [-10, 10], lengths in [0, 10]).
    """
    deadline = time.monotonic() + time_limit_s
    t = np.asarray(targets, dtype=np.float64)
    n = len(t)
    rng = np.random.default_rng(settings.seed)
    dim = N_GENERAL if settings.general else N_PARAMS
    normal = [-10.0] if settings.general else []
    lo = np.array([-10, -10, -10, -10, 0, 0, 0, 0, *normal] + [0.0] * n, dtype=np.float64)
    hi = np.array([10] * dim + [2 * np.pi] * n, dtype=np.float64)
    size = settings.population
    pop = rng.uniform(lo, hi, (size, lo.size))
    pop[:, dim:] = np.sort(pop[:, dim:], axis=1)
    fit = _fitness(pop, branch, t, settings.security, dim)
    angles = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    best: GAResult | None = None
    generation = 0
    while True:
        r = np.array([rng.choice(size, 3, replace=False) for _ in range(size)])
        mutant = pop[r[:, 0]] + settings.f * (pop[r[:, 1]] - pop[r[:, 2]])
        cross = rng.random(pop.shape) < settings.cr
        cross[np.arange(size), rng.integers(0, lo.size, size)] = True
        child = np.where(cross, mutant, pop)
        child[:, :dim] = clip_to_space(child[:, :dim])
        child[:, dim:] = np.clip(child[:, dim:], -np.pi, 3 * np.pi)
        child_fit = _fitness(child, branch, t, settings.security, dim)
        better = child_fit < fit
        pop[better], fit[better] = child[better], child_fit[better]
        generation += 1
        done = time.monotonic() > deadline
        if generation % settings.check_every == 0 or done:
            i = int(np.argmin(fit))
            curve = coupler_points(pop[i : i + 1, :dim], [branch], angles)
            if curve.valid.all():
                q = q_percent(dense, curve.E[0])
                if best is None or q < best.q:
                    best = GAResult(pop[i, :dim].copy(), branch, q, generation)
            if done or (best is not None and best.q < threshold_q):
                break
    if best is None:
        i = int(np.argmin(fit))
        return GAResult(pop[i, :dim].copy(), branch, float("inf"), generation)
    return best
