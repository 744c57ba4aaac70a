"""Where a linkage stops at each key pose and the fit to the key poses
(`synthesis.synth.accuracy`, issue 28 item 4): the stops against a scan of the reference
kinematics, E_acc against its definition, the fit against the linkage a problem was read
off."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.many_poses import KINDS, known_candidate, known_problem
from linkwright.synthesis.design import Design
from linkwright.synthesis.geometry import FloatArray, transform_points
from linkwright.synthesis.kinematics import body_poses, solve
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.synth.accuracy import fit_to_poses
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.problem import ACCURACY_UNITS_PER_D, Problem
from linkwright.synthesis.synth.sampling import Candidates


def _family_and_start(
    design: Design, linkage: Linkage
) -> tuple[Problem, Family, FloatArray, float]:
    """The problem, the family of ``linkage``'s type, its joints in the family's order and
    its guide angle."""
    problem, family, cand = known_candidate(design, linkage)
    return problem, family, cand.xy[0], float(cand.phi[0])


def _misfits(
    problem: Problem, family: Family, xy: FloatArray, phi: float, crank_rad: FloatArray, n: int
) -> FloatArray:
    """``(A,)`` E_acc's terms summed at pose n with the crank at each of ``crank_rad (A,)``,
    by the reference kinematics: the moving joints' and the outline's vertices' squared
    distance / d^2 from where input pose n puts them (one body)."""
    direction = np.array([np.cos(phi), np.sin(phi)]) if family.has_slider else None
    conf = solve(family.plan, xy, crank_rad, direction)
    assert conf.valid.all()
    poses = problem.poses[0]
    got = body_poses(family.plan, conf.joints, poses[:1], xy)[0, :, 0]  # (A, 3)
    outline = problem.scene.bodies.xy
    there = np.stack([transform_points(p, outline) for p in got])
    wanted = transform_points(poses[n], outline)
    moving = family.arrays.moving
    c, s = np.cos(poses[0, 2]), np.sin(poses[0, 2])
    local = (xy[moving] - poses[0, :2]) @ np.array([[c, -s], [s, c]])
    joints_wanted = transform_points(poses[n], local)
    d = problem.d_mm[0]
    total = np.sum((there - wanted) ** 2, axis=(1, 2))
    total += np.sum((conf.joints[0][:, moving] - joints_wanted) ** 2, axis=(1, 2))
    return np.asarray(total / d**2)


def _carried_angles(problem: Problem, family: Family, xy: FloatArray) -> FloatArray:
    """The crank angle at each pose where the crank tip is carried by the input poses."""
    ground, tip = family.arrays.crank
    poses = problem.poses[0]
    c, s = np.cos(poses[0, 2]), np.sin(poses[0, 2])
    local = (xy[tip] - poses[0, :2]) @ np.array([[c, -s], [s, c]])
    at = np.array([transform_points(p, local[None])[0] for p in poses]) - xy[ground]
    return np.unwrap(np.arctan2(at[:, 1], at[:, 0]))


@pytest.mark.parametrize("kind", KINDS)
def test_each_pose_angle_is_where_the_linkage_meets_that_pose_best(kind: str) -> None:
    """A linkage a millimetre from a five-pose problem's answer stops at each pose where a
    fine scan with the reference kinematics finds it nearest that pose by E_acc's measure,
    not where its crank tip is carried (which leaves it farther); E_acc is the mean of
    those misfits."""
    design, linkage = known_problem(kind, 1, 5)
    problem, family, xy, phi = _family_and_start(design, linkage)
    xy = xy + np.random.default_rng(5).normal(size=xy.shape)
    targets = np.ascontiguousarray(problem.poses[None])
    checks = problem.checks(design.search, design.weights)
    ev = evaluate(problem, family, Candidates(xy[None], targets, np.array([phi])), checks, 1)
    assert ev.valid[0]
    chosen = ev.pose_angles_rad[0]
    carried = _carried_angles(problem, family, xy)
    at_chosen, at_carried = [0.0], [0.0]
    for n in range(1, problem.n_poses):
        grid = chosen[n] + np.linspace(-0.05, 0.05, 2001)
        scan = _misfits(problem, family, xy, phi, grid, n)
        here = _misfits(problem, family, xy, phi, chosen[n : n + 1], n)[0]
        assert abs(chosen[n] - grid[np.argmin(scan)]) < 1e-4
        assert here <= scan.min() * (1 + 1e-6) + 1e-15
        at_chosen.append(here)
        at_carried.append(_misfits(problem, family, xy, phi, carried[n : n + 1], n)[0])
    # Where the crank tip is carried the linkage stops elsewhere and meets the poses worse.
    assert np.max(np.abs(chosen - carried)) > 1e-3
    assert np.all(np.array(at_chosen) <= np.array(at_carried))
    assert sum(at_carried) > 1.02 * sum(at_chosen)
    count = problem.n_poses * (family.arrays.moving.size + len(problem.scene.bodies.xy))
    expected = np.sum(at_chosen) / count * ACCURACY_UNITS_PER_D**2
    np.testing.assert_allclose(ev.costs[0, 0], expected, rtol=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_the_fit_to_the_poses_finds_the_linkage_they_were_read_off(kind: str) -> None:
    """Six poses read off a linkage (its answer isolated): fitted by E_acc's measure from
    joints 1.5 mm off it, the fit's path ends on that linkage, and a linkage that meets its
    poses has no path."""
    design, linkage = known_problem(kind, 2, 6)
    problem, family, exact, phi = _family_and_start(design, linkage)
    xy = exact + 1.5 * np.random.default_rng(6).normal(size=exact.shape)
    start_phi = phi + (0.01 if family.has_slider else 0.0)
    targets = np.ascontiguousarray(problem.poses[None])
    checks = problem.checks(design.search, design.weights)
    ev = evaluate(problem, family, Candidates(xy[None], targets, np.array([start_phi])), checks, 1)
    angles = ev.pose_angles_rad
    path_xy, path_phi, started = fit_to_poses(
        problem.scene, family.arrays, xy[None], np.array([start_phi]), angles, 1
    )
    assert len(path_xy) >= 2 and np.all(started == 0)
    np.testing.assert_allclose(path_xy[-1], exact, atol=1e-3)
    if family.has_slider:
        assert abs(path_phi[-1] - phi) < 1e-6
    misfit = [
        evaluate(problem, family, Candidates(p[None], targets, np.array([f])), checks, 1).costs[
            0, 0
        ]
        for p, f in zip(path_xy, path_phi, strict=True)
    ]
    assert misfit[-1] < 1e-9 < ev.costs[0, 0]
    met = evaluate(problem, family, Candidates(exact[None], targets, np.array([phi])), checks, 1)
    none, _, _ = fit_to_poses(
        problem.scene, family.arrays, exact[None], np.array([phi]), met.pose_angles_rad, 1
    )
    assert len(none) == 0
