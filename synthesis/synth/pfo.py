"""Particle filter optimisation (the multi-pose paper, Sec. 6; Liu et al. 2016).

Starts from the valid candidates; every round perturbs each particle's joints and the
intermediate poses it is fitted to, fits it again (so a particle stays a linkage that passes
through its own poses, as in the original tool), re-checks it against every hard
constraint, weights old and new by Eq. 15 and resamples.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from linkwright.synthesis.design import SearchSettings
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.evaluate import Evaluation, evaluate
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.problem import Checks, Problem
from linkwright.synthesis.synth.sampling import Candidates, fit, onto_locks

LAMBDA = 20.0  # Eq. 15's decay constant, the paper's value
FINAL_SCALE = 0.1  # the last round's proposal, as a fraction of the first's (sigma * d)
# How many of the cheapest distinct valid linkages the filter hands back: the winner is
# the cheapest of them that also passes the checks too costly to run on every particle.
ELITE = 64


@dataclass(frozen=True, eq=False)
class Scored:
    """Valid candidates with their Eq. 14 costs ``(S,)``, terms ``(S, 4)`` and the rest of
    their `Evaluation` rows."""

    cand: Candidates
    total: FloatArray
    costs: FloatArray
    pose_angles_rad: FloatArray
    pose_error: FloatArray
    min_transmission_rad: FloatArray
    stroke_mm: FloatArray

    @staticmethod
    def from_evaluation(cand: Candidates, ev: Evaluation) -> Scored:
        keep = np.flatnonzero(ev.valid)
        return Scored(
            cand.take(keep),
            ev.total[keep],
            ev.costs[keep],
            ev.pose_angles_rad[keep],
            ev.pose_error[keep],
            ev.min_transmission_rad[keep],
            ev.stroke_mm[keep],
        )

    def take(self, index: np.ndarray) -> Scored:
        return Scored(
            self.cand.take(index),
            self.total[index],
            self.costs[index],
            self.pose_angles_rad[index],
            self.pose_error[index],
            self.min_transmission_rad[index],
            self.stroke_mm[index],
        )

    @staticmethod
    def concat(parts: list[Scored]) -> Scored:
        return Scored(
            Candidates.concat([p.cand for p in parts]),
            np.concatenate([p.total for p in parts]),
            np.concatenate([p.costs for p in parts]),
            np.concatenate([p.pose_angles_rad for p in parts]),
            np.concatenate([p.pose_error for p in parts]),
            np.concatenate([p.min_transmission_rad for p in parts]),
            np.concatenate([p.stroke_mm for p in parts]),
        )

    def __len__(self) -> int:
        return int(self.total.size)

    def ranked(self, limit: int) -> Scored:
        """The ``limit`` cheapest entries, distinct to a micrometre, cheapest first."""
        order = np.argsort(self.total, kind="stable")
        key = np.round(self.cand.xy[order].reshape(order.size, -1), 3)
        _, first = np.unique(key, axis=0, return_index=True)
        keep = order[np.sort(first)][:limit]
        return self.take(keep)

    def best(self) -> int:
        """Index of the lowest cost (the first of equals, so ties resolve the same way)."""
        return int(np.argmin(self.total))


def perturb(
    problem: Problem, family: Family, cand: Candidates, rng: np.random.Generator, sigma: float
) -> Candidates:
    """Gaussian proposal of spread sigma * d: every joint moves by it (Sec. 6), and so does
    every intermediate pose the particle is fitted to (by the rule of `perturbed_poses`
    around its own value), so the filter can trade pose accuracy against the other costs.

    The slider's guide turns by sigma * d / (coupler length): the angle that moves the guide
    line by sigma * d at the coupler's distance. A locked pivot stays on its point, or
    moves along its segment only.
    """
    d = problem.d_mm[family.joint_region]
    xy = cand.xy + rng.normal(size=cand.xy.shape) * (sigma * d)[None, :, None]
    if family.locked.any():
        xy = onto_locks(family, xy)
    targets = cand.targets.copy()
    n_poses = targets.shape[2]
    if n_poses > 2:
        scale = sigma * problem.d_mm[None, :, None]
        inner = slice(1, n_poses - 1)
        targets[:, :, inner, :2] += (
            rng.normal(size=(*targets[:, :, inner, 0].shape, 2)) * (scale[..., None])
        )
        targets[:, :, inner, 2] += rng.normal(size=targets[:, :, inner, 2].shape) * (
            scale / problem.scene.extent[None, :, None]
        )
    phi = cand.phi
    if family.has_slider:
        tip, sj = family.arrays.crank[1], family.arrays.slider_joint
        coupler = np.hypot(*(cand.xy[:, sj] - cand.xy[:, tip]).T)
        ds = d[sj]
        phi = phi + rng.normal(size=phi.shape) * sigma * ds / np.maximum(coupler, ds)
    return Candidates(xy, targets, phi)


def particle_filter(
    problem: Problem,
    family: Family,
    start: Scored,
    rng: np.random.Generator,
    search: SearchSettings,
    checks: Checks,
    jobs: int,
    on_iteration: Callable[[int, float], None] | None = None,
) -> tuple[Scored, list[float], dict[str, int]]:
    """Run ``search.iterations`` rounds of ``search.particles`` particles from ``start``.

    ``on_iteration(it, best_cost)`` is called after each round.
    Returns the `ELITE` cheapest distinct valid linkages seen (starting set included),
    cheapest first; the best cost after each iteration; and how many perturbed particles
    each constraint removed. Eq. 15's normaliser is the largest cost of the starting set,
    so lambda means the same for every design.
    """
    removed: dict[str, int] = {}
    history = [float(start.total.min())] if len(start) else []
    if len(start) == 0:
        return start, history, removed
    scale = float(np.max(start.total)) or 1.0
    particles = start
    if len(start) > search.particles:
        # Thousands of valid samples would make the first round thousands of simulations;
        # draw the first particles from them by Eq. 15 instead.
        w = np.exp(-LAMBDA * (start.total - start.total.min()) / scale)
        pick = rng.choice(len(start), size=search.particles, replace=True, p=w / w.sum())
        particles = start.take(np.sort(pick))
    best = start.take(np.array([start.best()]))
    elite = start.ranked(ELITE)
    for it in range(search.iterations):
        # The paper's proposal is sigma * d throughout. On compact linkages (links of a few d)
        # that leaves few perturbed particles valid and the filter stalls, so the proposal
        # starts at sigma * d and shrinks geometrically to FINAL_SCALE of it by the last round.
        shrink = FINAL_SCALE ** (it / max(1, search.iterations - 1))
        proposal, _ = fit(
            problem,
            family,
            perturb(problem, family, particles.cand, rng, search.sigma * shrink),
            jobs,
        )
        ev = evaluate(problem, family, proposal, checks, jobs)
        for name, count in ev.removed().items():
            removed[name] = removed.get(name, 0) + count
        fresh = Scored.from_evaluation(proposal, ev)
        pool = Scored.concat([particles, fresh])
        w = np.exp(-LAMBDA * (pool.total - pool.total.min()) / scale)
        # Shifting by the pool's minimum cancels in the normalisation and keeps exp() from
        # underflowing to all zeros when costs are far above the starting maximum.
        pick = rng.choice(len(pool), size=search.particles, replace=True, p=w / w.sum())
        particles = pool.take(np.sort(pick))
        if len(fresh):
            i = fresh.best()
            if fresh.total[i] < best.total[0]:
                best = fresh.take(np.array([i]))
            elite = Scored.concat([elite, fresh]).ranked(ELITE)
        history.append(float(best.total[0]))
        if on_iteration is not None:
            on_iteration(it + 1, float(best.total[0]))
    return elite, history, removed
