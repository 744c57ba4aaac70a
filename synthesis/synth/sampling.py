"""Candidate sampling (the multi-pose paper, Sec. 4.1-4.3): perturbed intermediate poses,
joints drawn in their linkage regions, and E_rigid fitted per candidate (`fit`).

Random numbers are drawn with numpy from the block's seeded generator, before any kernel
runs, so a block gives the same candidates on any number of threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.fit import ITERATIONS, fit_batch
from linkwright.synthesis.synth.jit import jit
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.mechanisms.base import LOCK_FREE, LOCK_POINT
from linkwright.synthesis.synth.polygons import sample_in_polygon
from linkwright.synthesis.synth.problem import MIN_POSE_STEP_RAD, Checks, Problem, Scene
from linkwright.synthesis.synth.sweep import poses_collide
from linkwright.synthesis.synth.threads import run_chunks

# Rounds of redrawing a perturbation that makes bodies collide before the candidate falls
# back to the input poses (which the user drew, so collisions there are the user's intent).
PERTURB_ROUNDS = 8
# With more poses than EXACT_POSES, this share of the samples is fitted to the input poses
# themselves. Three poses leave each dyad a plane of exact answers, and the perturbed poses
# vary the candidates; with more, the answers thin out (a curve for four poses, isolated
# points for five, none for six), and linkages fitted to poses moved by sigma * d seldom
# pass the hard constraints: a median of 21 to 24 of 10,000, as few as 1, on the original
# designs with poses added (benchmarks/RESULTS.md), where unperturbed fits to poses read off
# a four-bar pass by the thousand.
EXACT_POSES = 3
UNPERTURBED = 0.25


@dataclass(frozen=True, eq=False)
class Candidates:
    """S linkages of one family, each with the (perturbed) poses it was fitted to.

    xy: ``(S, J, 2)`` joints at the first pose [mm], in ``Family.joint_names`` order.
    targets: ``(S, K, N, 3)`` the poses the candidate was fitted to (the input poses with
        the intermediate ones perturbed; the first and last are never perturbed).
    phi: ``(S,)`` the slider guide's direction angle [rad] (zeros without a slider).
    """

    xy: FloatArray
    targets: FloatArray
    phi: FloatArray

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    def take(self, index: np.ndarray) -> Candidates:
        return Candidates(self.xy[index], self.targets[index], self.phi[index])

    @staticmethod
    def concat(parts: list[Candidates]) -> Candidates:
        return Candidates(
            np.concatenate([p.xy for p in parts]),
            np.concatenate([p.targets for p in parts]),
            np.concatenate([p.phi for p in parts]),
        )

    def direction(self) -> FloatArray:
        """``(S, 2)`` unit slider guide directions."""
        return np.stack([np.cos(self.phi), np.sin(self.phi)], axis=-1)


def onto_locks(family: Family, xy: FloatArray) -> FloatArray:
    """``xy (S, J, 2)`` with each locked joint moved where its pivot lock keeps it: onto
    the point, or to the nearest point of the segment (numpy's `fit.hold_joint`)."""
    out = np.array(xy, dtype=np.float64)
    kinds, ends = family.arrays.lock_kind, family.arrays.lock_xy
    for j in np.flatnonzero(kinds != LOCK_FREE):
        start, span = ends[j, 0], ends[j, 1] - ends[j, 0]
        if kinds[j] == LOCK_POINT:
            out[:, j] = start
        else:
            along = np.clip((out[:, j] - start) @ span / (span @ span), 0.0, 1.0)
            out[:, j] = start + along[:, None] * span
    return out


def fit(
    problem: Problem,
    family: Family,
    cand: Candidates,
    jobs: int,
    redraws: Candidates | None = None,
    checks: Checks | None = None,
    whole: bool = False,
) -> tuple[Candidates, FloatArray]:
    """``cand`` with its joints (and guide) fitted to its own poses, and the final E_rigid
    ``(S,)`` (over d^4), on ``jobs`` threads; the input is not modified.

    redraws: other starts for the pieces that fail a check they complete (its xy
    ``(S, R, J, 2)`` and phi ``(S, R)``; targets unused), or None for one start each;
    checks: the bounds those checks use (the transmission angle, the sweep's step), needed
    with redraws; whole: fit every piece whole, no pose free (`Family.whole`).
    """
    n = len(cand)
    xy = np.array(cand.xy, dtype=np.float64)
    phi = np.array(cand.phi, dtype=np.float64)
    targets = np.array(cand.targets, dtype=np.float64)  # a copy: free poses move
    if redraws is None:
        redraws = Candidates(np.zeros((n, 0, *xy.shape[1:])), targets, np.zeros((n, 0)))
    redraw_xy = np.ascontiguousarray(redraws.xy, dtype=np.float64)
    redraw_phi = np.ascontiguousarray(redraws.phi, dtype=np.float64)
    cost = np.empty(n)
    d, outline = problem.d_ref_mm, problem.scene.bodies
    arrays = family.whole if whole else family.arrays
    # The redraw's sweep is a coarse look (a few times the checks' step): it only has to
    # tell a loop that moves from one that locks between the poses.
    if checks is None:
        tests = np.array([MIN_POSE_STEP_RAD, 1.0, 0.0, 0.0, np.inf])
    else:
        tests = np.array(
            [
                MIN_POSE_STEP_RAD,
                4.0 * checks.step_rad,
                checks.min_transmission_rad,
                checks.shortest_mm,
                checks.reach_d,
            ]
        )
    d_body = problem.d_mm

    def work(lo: int, hi: int) -> None:
        fit_batch(
            xy[lo:hi],
            phi[lo:hi],
            targets[lo:hi],
            arrays,
            outline,
            d,
            ITERATIONS,
            redraw_xy[lo:hi],
            redraw_phi[lo:hi],
            tests,
            d_body,
            cost[lo:hi],
        )

    run_chunks(work, len(cand), jobs)
    return Candidates(xy, targets, phi), cost


def perturbed_poses(
    problem: Problem, rng: np.random.Generator, n: int, sigma: float, jobs: int
) -> tuple[FloatArray, int]:
    """``(n, K, N, 3)`` poses with the intermediate ones perturbed (Sec. 4.1), and how many
    perturbations were redrawn because they made bodies collide.

    Positions get Gaussian noise of sigma * d. The paper gives no rule for the angle; here
    the body turns about its centroid by an angle of deviation sigma * d / extent, so its
    farthest vertex moves by about sigma * d too, as much as the translation moves it. With
    more than `EXACT_POSES` poses, a share `UNPERTURBED` of the samples keeps the input
    poses.
    """
    poses = problem.poses
    k_bodies, n_poses = poses.shape[0], poses.shape[1]
    if n_poses <= 2 or sigma <= 0.0:
        return np.ascontiguousarray(np.broadcast_to(poses, (n, k_bodies, n_poses, 3))), 0
    scale = sigma * problem.d_mm
    shape = (n, PERTURB_ROUNDS, k_bodies, n_poses - 2)
    shift = rng.normal(size=(*shape, 2)) * scale[None, None, :, None, None]
    turn = rng.normal(size=shape) * (scale / problem.scene.extent)[None, None, :, None]
    out = np.empty((n, k_bodies, n_poses, 3))
    redrawn = np.zeros(n, dtype=np.int64)
    scene = problem.scene

    def work(lo: int, hi: int) -> None:
        _perturb_batch(poses, shift[lo:hi], turn[lo:hi], scene, out[lo:hi], redrawn[lo:hi])

    run_chunks(work, n, jobs)
    if n_poses > EXACT_POSES:
        plain = rng.random(n) < UNPERTURBED
        out[plain] = poses
        redrawn[plain] = 0
    return out, int(redrawn.sum())


@jit
def _perturb_batch(
    poses: FloatArray,
    shift: FloatArray,
    turn: FloatArray,
    scene: Scene,
    out: FloatArray,
    redrawn: np.ndarray,
) -> None:
    """Fill ``out (S, K, N, 3)``: each candidate takes the first round of noise whose poses
    collide with nothing (or, when none is free, the input poses); counts the redraws."""
    n, rounds = shift.shape[0], shift.shape[1]
    k_bodies, n_poses = poses.shape[0], poses.shape[1]
    for s in range(n):
        trial = poses.copy()
        chosen = False
        for r in range(rounds):
            for k in range(k_bodies):
                cx, cy = scene.centroid[k, 0], scene.centroid[k, 1]
                for i in range(n_poses - 2):
                    x, y, t = poses[k, i + 1, 0], poses[k, i + 1, 1], poses[k, i + 1, 2]
                    c0, s0 = math.cos(t), math.sin(t)
                    t1 = t + turn[s, r, k, i]
                    c1, s1 = math.cos(t1), math.sin(t1)
                    # Turn about the centroid, then shift the centroid.
                    wx = x + c0 * cx - s0 * cy + shift[s, r, k, i, 0]
                    wy = y + s0 * cx + c0 * cy + shift[s, r, k, i, 1]
                    trial[k, i + 1, 0] = wx - (c1 * cx - s1 * cy)
                    trial[k, i + 1, 1] = wy - (s1 * cx + c1 * cy)
                    trial[k, i + 1, 2] = t1
            if not poses_collide(trial[:, 1 : n_poses - 1], scene):
                chosen = True
                break
            redrawn[s] += 1
        out[s] = trial if chosen else poses


@dataclass(frozen=True, eq=False)
class Draws:
    """A block's random draws, before any fit: the candidates' first starts (their
    perturbed poses with them), the other starts for the pieces that fail a check
    (`fit`'s redraws), and how many perturbations were redrawn."""

    first: Candidates
    redraws: Candidates
    redrawn: int


def draw_candidates(
    problem: Problem, family: Family, rng: np.random.Generator, n: int, sigma: float
) -> Draws:
    """n candidates' perturbed poses and joints drawn in their regions, in the order they
    are drawn from ``rng``, on the calling thread alone: a synthesis on more than one job
    draws a block beside the kernels of the block before (`synthesis.synth.run`)."""
    targets, redrawn = perturbed_poses(problem, rng, n, sigma, 1)
    starts = int(np.max(family.arrays.comp_tries))
    xy = np.empty((n, starts, family.n_joints, 2))
    kinds, ends = family.arrays.lock_kind, family.arrays.lock_xy
    for j, region in enumerate(family.joint_region):
        if kinds[j] == LOCK_FREE:
            polygon = problem.sampling_region(int(region))
            xy[:, :, j] = sample_in_polygon(rng, polygon, n * starts).reshape(n, starts, 2)
        elif kinds[j] == LOCK_POINT:
            xy[:, :, j] = ends[j, 0]
        else:  # anywhere on its segment, evenly
            along = rng.random((n, starts, 1))
            xy[:, :, j] = ends[j, 0] + along * (ends[j, 1] - ends[j, 0])
    phi = rng.uniform(0.0, np.pi, (n, starts)) if family.has_slider else np.zeros((n, starts))
    redraws = Candidates(xy[:, 1:], targets, phi[:, 1:])
    return Draws(Candidates(xy[:, 0], targets, phi[:, 0]), redraws, redrawn)


def sample_candidates(
    problem: Problem,
    family: Family,
    rng: np.random.Generator,
    n: int,
    sigma: float,
    jobs: int,
    checks: Checks,
) -> tuple[Candidates, FloatArray, int]:
    """n candidates: perturbed poses, joints drawn in their regions, then E_rigid minimised.

    Returns the candidates, their final E_rigid costs ``(n,)`` and the number of redrawn
    perturbations.
    """
    drawn = draw_candidates(problem, family, rng, n, sigma)
    cand, cost = fit(problem, family, drawn.first, jobs, drawn.redraws, checks)
    return cand, cost, drawn.redrawn
