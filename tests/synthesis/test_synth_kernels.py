"""The compiled kernels of synthesis against independent references (issue 11): the stepper
against `synthesis.kinematics`, the distance field and the collision tests against shapely,
the compiled depth-ordering condition against the SCIP model."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely

from linkwright.synthesis.design import load_design
from linkwright.synthesis.geometry import Pose
from linkwright.synthesis.hold import END_MARGIN_DEG
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.layering import is_layerable
from linkwright.synthesis.linkage import Linkage, chain_linkage, series_linkage
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.geom import (
    distance_field,
    field_lower_bound,
    field_upper_bound,
    pack_polygons,
)
from linkwright.synthesis.synth.jit import STALE_CACHE_S, prune_stale_caches
from linkwright.synthesis.synth.layers import layering_conflict
from linkwright.synthesis.synth.mechanisms import MECHANISMS
from linkwright.synthesis.synth.polygons import inner_point
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.sampling import Candidates, sample_candidates
from linkwright.synthesis.synth.stepper import place, prepare
from linkwright.synthesis.synth.sweep import (
    COLLISION,
    LAYERING,
    _first_look,
    _place_at,
    collision_pass,
    poses_collide,
    sweep_angles,
)
from tests.synthesis.newton import slider_crank
from tests.synthesis.test_synth import _design_from, _random_chain, transform

EXAMPLES = Path(__file__).parents[2] / "examples"


@pytest.mark.parametrize(
    ("topology", "seed", "k_bodies"),
    [("chain", 3, 1), ("chain", 4, 2), ("chain", 5, 3), ("series", 3, 2), ("series", 6, 3)],
)
def test_stepper_places_chains_as_the_reference_kinematics(
    topology: str, seed: int, k_bodies: int
) -> None:
    make = series_linkage if topology == "series" else chain_linkage
    linkage, _ = _random_chain(seed, k_bodies, 70.0, make=make)
    family = MECHANISMS[topology].family([f"body{k}" for k in range(1, k_bodies + 1)])
    assert family.joint_names == linkage.joint_names
    crank = np.radians(linkage.first_crank_angle_deg + np.linspace(0.0, 70.0, 15))
    conf = solve(compile_plan(linkage), linkage.xy, crank)
    consts = prepare(family.arrays.steps, linkage.xy, 1.0, 0.0)
    for a, theta in enumerate(crank):
        joints = linkage.xy.copy()
        ok, worst = place(family.arrays.steps, consts, float(theta), joints, True)
        assert ok
        np.testing.assert_allclose(joints, conf.joints[0, a], atol=1e-9)
        np.testing.assert_allclose(worst, conf.worst_transmission_rad()[0, a], atol=1e-9)


def test_stepper_places_a_slider_crank_as_the_reference_kinematics() -> None:
    linkage, _ = slider_crank(np.random.default_rng(7), 30.0, 80.0, 10.0, 0.4, True)
    family = MECHANISMS["slider-crank"].family(list(linkage.body_links()))
    names = family.joint_names
    xy = np.array([linkage.xy[linkage.joint_index(n)] for n in names])
    u = np.asarray(slider_direction(linkage), dtype=float).reshape(-1)
    crank = np.radians(linkage.first_crank_angle_deg + np.linspace(0.0, 80.0, 9))
    conf = solve(compile_plan(linkage), linkage.xy, crank, slider_direction(linkage))
    consts = prepare(family.arrays.steps, xy, float(u[0]), float(u[1]))
    for a, theta in enumerate(crank):
        joints = xy.copy()
        ok, _ = place(family.arrays.steps, consts, float(theta), joints, False)
        assert ok
        for j, name in enumerate(names):
            np.testing.assert_allclose(
                joints[j], conf.joints[0, a, linkage.joint_index(name)], atol=1e-9
            )


def _random_polygons(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Star-shaped (often not convex) polygons, counter-clockwise."""
    out = []
    for _ in range(n):
        k = int(rng.integers(4, 9))
        angle = np.sort(rng.uniform(0.0, 2.0 * np.pi, k))
        radius = rng.uniform(5.0, 30.0, k)
        centre = rng.uniform(-60.0, 60.0, 2)
        out.append(centre + radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return out


def test_distance_field_bounds_bracket_the_signed_distance() -> None:
    rng = np.random.default_rng(0)
    polygons = _random_polygons(rng, 3)
    packed = pack_polygons(polygons, [inner_point(p) for p in polygons])
    field = distance_field(packed, np.array([-100.0, -100.0, 100.0, 100.0]))
    union = shapely.union_all([shapely.polygons(p) for p in polygons])
    points = rng.uniform(-150.0, 150.0, (3000, 2))
    inside = shapely.contains_xy(union, points[:, 0], points[:, 1])
    boundary = shapely.distance(union.boundary, shapely.points(points))
    signed = np.where(inside, -boundary, boundary)
    lower = np.array([field_lower_bound(field, x, y) for x, y in points])
    upper = np.array([field_upper_bound(field, x, y) for x, y in points])
    # The lower bound is of the distance (0 inside): below the signed one outside, <= 0 in.
    assert np.all(lower <= np.maximum(signed, 0.0) + 1e-9)
    assert np.all(upper >= signed - 1e-9)
    near = np.abs(signed) < 50.0
    assert np.median((upper - lower)[near]) < 4.0 * field.h  # tight where it matters


def test_poses_collide_agrees_with_shapely() -> None:
    """A body at random poses among two fixed bodies, each pose also judged by shapely: it
    collides when nearer a fixed body than the printing gap."""
    rng = np.random.default_rng(1)
    linkage = chain_linkage(
        {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]},
        ["body1"],
    )
    start = linkage.first_crank_angle_deg
    fixed_polygons = _random_polygons(rng, 2)
    fixed = [{"name": f"f{i}", "polygon": p.tolist()} for i, p in enumerate(fixed_polygons)]
    design = _design_from(linkage, start + np.array([0.0, 30.0, 60.0]), fixed=fixed)
    scene = make_problem(design).scene
    body = design.moving_bodies[0].polygon
    fixed_union = shapely.union_all([shapely.polygons(p) for p in fixed_polygons])
    gap = scene.layer_margin_mm  # the printing gap: nearer than that collides
    assert gap == pytest.approx(0.4)
    agree = hits = judged = 0
    for _ in range(400):
        pose = np.array([*rng.uniform(-80.0, 80.0, 2), rng.uniform(-np.pi, np.pi)])
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = body @ np.array([[c, s], [-s, c]]) + pose[:2]
        apart = shapely.polygons(world).distance(fixed_union)
        if abs(apart - gap) < 1e-6:
            continue
        truth = bool(apart < gap)
        got = poses_collide(pose[None, None, :], scene)
        agree += got == truth
        hits += truth
        judged += 1
    assert agree == judged >= 395 and 20 < hits < 380


def _swept_four_bar() -> tuple[Linkage, np.ndarray, Any]:
    """A Grashof four-bar, its three pose angles (deg) and the body it carries."""
    linkage = chain_linkage(
        {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]},
        ["body1"],
    )
    angles = linkage.first_crank_angle_deg + np.array([0.0, 60.0, 120.0])
    return linkage, angles, _design_from(linkage, angles).moving_bodies[0]


def test_continuous_collision_finds_what_a_dense_shapely_sweep_finds() -> None:
    """Small fixed blocks near a four-bar body's path, at random places: the kernel's sweep
    (1 deg steps, continuous in between, 0.5 deg past either end pose) reports a collision
    exactly when shapely, at 0.01 deg steps over the same range, finds the body nearer the
    block than the printing gap (0.4 mm) between the end poses, or touching it past them
    (all but the cases within 0.02 mm of the gap, or grazes)."""
    linkage, angles, body = _swept_four_bar()
    plan = compile_plan(linkage)
    margin = float(END_MARGIN_DEG)
    fine = np.radians(np.linspace(angles[0] - margin, angles[-1] + margin, 12101))
    conf = solve(plan, linkage.xy, fine)
    poses = body_poses(plan, conf.joints, body.poses[0].as_array()[None], linkage.xy)[0, :, 0]
    outlines = [transform(p, body.polygon) for p in poses]  # (A) world outlines
    # Between the first and the last pose the printing gap holds; past them (the servo's
    # error at an end pose) only a contact counts.
    inside = (fine >= np.radians(angles[0]) - 1e-12) & (fine <= np.radians(angles[-1]) + 1e-12)
    family = MECHANISMS["chain"].family(["body1"])
    rng = np.random.default_rng(2)
    outcomes = []
    for _ in range(24):
        centre = poses[int(rng.integers(0, fine.size)), :2] + rng.normal(0.0, 6.0, 2)
        block = centre + np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])
        design = _design_from(linkage, angles, fixed=[{"name": "b", "polygon": block.tolist()}])
        problem = make_problem(design)
        checks = problem.checks(design.search, design.weights)
        verdict = collision_pass(
            linkage.xy, 0.0, np.radians(angles), family.arrays, problem.scene, checks
        )
        shape = shapely.polygons(block)
        gap = problem.scene.layer_margin_mm
        apart = min(
            shapely.polygons(w).distance(shape) for w, i in zip(outlines, inside, strict=True) if i
        )
        overlap = max(
            shapely.polygons(w).intersection(shape).area
            for w, i in zip(outlines, inside, strict=True)
            if not i
        )
        # Within 0.02 mm of the printing gap, or a graze (< 0.5 mm2) past an end, either
        # may call.
        if abs(apart - gap) > 0.02 and (overlap == 0.0 or overlap > 0.5):
            outcomes.append((verdict == COLLISION, apart < gap or overlap > 0.0))
    assert len(outcomes) >= 16
    assert all(got == truth for got, truth in outcomes), outcomes
    assert 3 <= sum(truth for _, truth in outcomes) <= len(outcomes) - 3


@pytest.mark.parametrize(("beyond_mm", "collides"), [(0.5, False), (0.3, True)])
def test_the_printing_gap_holds_between_the_end_poses_and_a_contact_past_them(
    beyond_mm: float, collides: bool
) -> None:
    """A block ahead of the body's leading vertex, its face ``beyond_mm`` from the vertex at
    the last pose. The 0.5 deg margin past the last pose (the servo's overshoot) brings the
    vertex 0.2 mm nearer: from 0.5 mm to 0.3 mm, nearer than the 0.4 mm gap but no contact,
    which is all that counts there; 0.3 mm at the last pose itself is nearer than the gap."""
    linkage, angles, body = _swept_four_bar()
    plan = compile_plan(linkage)
    ends = np.radians([angles[-1] - 1.0, angles[-1], angles[-1] + float(END_MARGIN_DEG)])
    conf = solve(plan, linkage.xy, ends)
    poses = body_poses(plan, conf.joints, body.poses[0].as_array()[None], linkage.xy)[0, :, 0]
    before, last, end = (transform(p, body.polygon) for p in poses)
    u = end.mean(axis=0) - last.mean(axis=0)
    u /= np.linalg.norm(u)
    lead = int(np.argmax(end @ u))
    travel = float(np.linalg.norm(end[lead] - last[lead]))
    assert 0.15 < travel < 0.3  # the margin brings it within the gap, not to the block
    face = last[lead] + beyond_mm * u
    t = np.array([-u[1], u[0]])
    block = np.array(
        [face - 1.5 * t, face + 1.5 * t, face + 1.5 * t + 3 * u, face - 1.5 * t + 3 * u]
    )
    # The body heads for the block, and clears it by more than the gap a degree before.
    assert shapely.polygons(before).distance(shapely.polygons(block)) > 0.6
    design = _design_from(linkage, angles, fixed=[{"name": "b", "polygon": block.tolist()}])
    problem = make_problem(design)
    checks = problem.checks(design.search, design.weights)
    family = MECHANISMS["chain"].family(["body1"])
    verdict = collision_pass(
        linkage.xy, 0.0, np.radians(angles), family.arrays, problem.scene, checks
    )
    assert (verdict == COLLISION) == collides


def test_the_compiled_layering_condition_never_rejects_an_orderable_linkage() -> None:
    """Wall-bed candidates the compiled condition rejects (`LAYERING`), judged again by the
    SCIP model of the depth ordering: none has an ordering. And it rejects most of those
    that have none: of the candidates it lets through, most are orderable."""
    design = load_design(EXAMPLES / "wall-bed" / "design.json")
    problem = make_problem(design)
    family = MECHANISMS["chain"].family(problem.body_names)
    checks = problem.checks(design.search, design.weights)
    cand, _, _ = sample_candidates(
        problem, family, np.random.default_rng(3), 3000, design.search.sigma, 2, checks
    )
    ev = evaluate(problem, family, cand, checks, 2)
    rejected = np.flatnonzero(ev.failed == LAYERING)
    passed = np.flatnonzero(ev.failed < 0)
    assert rejected.size >= 5 and passed.size >= 5
    for i in rejected[:20]:
        assert not is_layerable(design, _linkage(problem, family, cand, ev, int(i)))
    orderable = [
        is_layerable(design, _linkage(problem, family, cand, ev, int(i))) for i in passed[:20]
    ]
    assert sum(orderable) >= 0.8 * len(orderable)


@pytest.mark.parametrize(
    ("example", "mechanism"), [("wall-bed", "chain"), ("folding-table", "slider-crank")]
)
def test_the_layering_condition_skips_only_tests_that_cannot_pass(
    example: str, mechanism: str
) -> None:
    """The compiled layering condition leaves a test out at a step where the slack it had
    at an earlier one is more than the point and the plate have moved since. On sampled
    candidates that reach it (it rejects some), it decides as when every test is made at
    every step of the sweep."""
    design = load_design(EXAMPLES / example / "design.json")
    problem = make_problem(design)
    family = MECHANISMS[mechanism].family(problem.body_names)
    checks = problem.checks(design.search, design.weights)
    cand, _, _ = sample_candidates(
        problem, family, np.random.default_rng(5), 2000, design.search.sigma, 2, checks
    )
    ev = evaluate(problem, family, cand, checks, 2)
    reached = np.flatnonzero((ev.failed < 0) | (ev.failed == LAYERING))[:60]
    assert reached.size >= 10
    first = problem.scene.poses[:, 0]
    verdicts = []
    for i in reached:
        xy, phi = cand.xy[i], float(cand.phi[i])
        ux, uy = np.cos(phi), np.sin(phi)
        theta = sweep_angles(ev.pose_angles_rad[i], checks.step_rad)
        consts = prepare(family.arrays.steps, xy, ux, uy)
        joints = np.empty((theta.size, *xy.shape))
        frames = np.empty((theta.size, problem.n_bodies, 4))
        for a in range(theta.size):
            assert _place_at(theta[a], xy, consts, family.arrays, first, joints[a], frames[a])
        skipping, every = (
            layering_conflict(xy, ux, uy, joints, frames, family.arrays, problem.scene, full)
            for full in (False, True)
        )
        verdicts.append((skipping, every))
    assert all(skipping == every for skipping, every in verdicts), verdicts
    if mechanism == "chain":
        assert sum(every for _, every in verdicts) >= 3


def test_the_first_look_is_every_16th_step_farthest_from_the_poses_first() -> None:
    """`_first_look`: the steps a sweep measures first (every 16th, and those next to the
    end margins), each once, in order of their distance from the nearest pose step,
    farthest first."""
    angles = np.radians([0.0, 70.0, 100.0])
    step = np.radians(1.0)
    n_steps = 100 + 2  # 70 and 30 steps between the poses, one step of margin either end
    picked = _first_look(angles, step, 1, n_steps)
    expected = {a for a in range(n_steps) if a % 16 == 0} | {1, n_steps - 2}
    assert sorted(picked.tolist()) == sorted(expected)
    away = [min(abs(int(a) - p) for p in (1, 71, 101)) for a in picked]
    assert away == sorted(away, reverse=True)
    assert int(picked[0]) == 32 and int(picked[-1]) in (0, 1, n_steps - 2)


def _linkage(problem: Any, family: Any, cand: Candidates, ev: Any, i: int) -> Linkage:
    """Candidate i as a `Linkage`, as synthesis writes a winner."""
    xy, angles = cand.xy[i], ev.pose_angles_rad[i]
    conf = solve(family.plan, xy, angles)
    achieved = body_poses(family.plan, conf.joints, problem.poses[:, 0], xy)[0]
    poses = {
        name: tuple(Pose.from_array(achieved[n, k]) for n in range(achieved.shape[0]))
        for k, name in enumerate(problem.body_names)
    }
    return family.linkage(xy, 0.0, (0.0, 0.0), np.degrees(angles), poses)


def test_stale_kernel_caches_of_other_versions_are_pruned(tmp_path: Path) -> None:
    """Another version's cache unused for longer than the limit goes; a recent one, the
    current one and anything that is not a kernel cache stay."""
    current, recent, stale, marked_stale = (
        tmp_path / f"numba-{n}" for n in ("now", "recent", "old", "oldmark")
    )
    other = tmp_path / "not-a-cache"
    for folder in (recent, stale, marked_stale, other):
        folder.mkdir()
        (folder / "kernel.nbi").write_text("x")
    old = time.time() - STALE_CACHE_S - 3600.0
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    (marked_stale / ".last-used").touch()
    os.utime(marked_stale / ".last-used", (old, old))
    removed = prune_stale_caches(current)
    assert sorted(removed) == sorted([stale, marked_stale])
    assert {p.name for p in tmp_path.iterdir()} == {"numba-now", "numba-recent", "not-a-cache"}
    assert (current / ".last-used").exists()
