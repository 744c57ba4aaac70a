"""Motion synthesis (issues 3, 11): E_rigid's Jacobians, the hard constraints one by one,
problems with a known answer re-checked by the tests' own Newton solver and met to 0.5 mm
and 0.5 deg, determinism, the CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from numpy.typing import NDArray

from benchmarks.exact_six_bars import motions, rocker, ternaries
from benchmarks.many_poses import known_problem
from linkwright.cli import main
from linkwright.synthesis.design import Design, Weights, load_design, parse_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.layering import layering_problem, violations
from linkwright.synthesis.linkage import Linkage, chain_linkage, load_linkage, series_linkage
from linkwright.synthesis.stack import load_stack
from linkwright.synthesis.synth import run
from linkwright.synthesis.synth.defects import carry
from linkwright.synthesis.synth.evaluate import UNSWEPT, Evaluation, evaluate
from linkwright.synthesis.synth.fit import piece_residuals, rigidity_residuals
from linkwright.synthesis.synth.geom import CLEAR, at_least, at_most
from linkwright.synthesis.synth.mechanisms import MECHANISMS, Family
from linkwright.synthesis.synth.mechanisms.base import FamilyArrays
from linkwright.synthesis.synth.pfo import ELITE, Scored
from linkwright.synthesis.synth.problem import Checks, Problem, make_problem
from linkwright.synthesis.synth.run import (
    DISTINCT_D,
    _elites_by_cost,
    _pick_layerable,
    build_linkage,
    distinct,
    families_for,
    synthesize,
)
from linkwright.synthesis.synth.sampling import Candidates, fit, sample_candidates
from linkwright.synthesis.synth.sweep import CONSTRAINTS
from tests.signals import STOP_BOUND_S, STOPS, stop_after
from tests.synthesis.newton import NewtonSolver, continuation, slider_crank

SQUARE = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]  # d = 10 mm


def _box(points: np.ndarray, pad: float) -> list[list[float]]:
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    return [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]


def _design_from(
    linkage: Linkage,
    crank_deg: np.ndarray,
    fixed: list[dict[str, Any]] | None = None,
    search: dict[str, Any] | None = None,
    weights: dict[str, Any] | None = None,
    region_pad: float = 15.0,
    avoid: list[list[list[float]]] | None = None,
    own_avoid: dict[str, list[list[list[float]]]] | None = None,
) -> Design:
    """A design whose poses are read off ``linkage`` at ``crank_deg``: an exact answer exists.

    Each body is a 10 mm square centred on its link's joints at the first pose; body k's
    region is a box around its joints (and the ground joints, for body 1).
    """
    plan = compile_plan(linkage)
    names = list(plan.bodies)
    xy = linkage.xy
    index = {n: i for i, n in enumerate(linkage.joint_names)}
    links = linkage.body_links()
    first = np.array([[*xy[[index[j] for j in links[b].joints]].mean(axis=0), 0.0] for b in names])
    conf = solve(plan, xy, np.radians(crank_deg), slider_direction(linkage))
    assert conf.valid.all()
    poses = body_poses(plan, conf.joints, first, xy)[0]  # (N, K, 3)
    bodies = []
    for k, name in enumerate(names):
        own = [index[j] for j in links[name].joints]
        # A ground pivot anchors body 1's loop (q0, r0) or, four-bars in series, body
        # k + 1's (r_k): it is drawn in that body's region.
        own += [index[j.name] for j in linkage.joints if j.ground and _anchored(j.name) == k]
        bodies.append(
            {
                "name": name,
                "polygon": SQUARE,
                "poses": [
                    {"x": p[0], "y": p[1], "theta_deg": float(np.degrees(p[2]))}
                    for p in poses[:, k]
                ],
                "linkage_region": _box(xy[own], region_pad),
                "avoid_regions": (own_avoid or {}).get(name, []),
            }
        )
    data: dict[str, Any] = {
        "format": "linkwright/design@1",
        "name": "generated",
        "fixed_bodies": fixed or [],
        "moving_bodies": bodies,
        "avoid_regions": avoid or [],
        "mechanism": linkage.mechanism,
        "search": {
            "sigma": 0.0,
            "samples": 2048,
            "particles": 20,
            "iterations": 3,
            **(search or {}),
        },
        "weights": {"accuracy": 100.0, **(weights or {})},
    }
    return parse_design(data, "generated")


def _bodies_overlap(design: Design, poses: np.ndarray) -> bool:
    """Independent collision test with shapely: poses ``(A, K, 3)``."""
    for step in poses:
        shapes = [
            shapely.polygons(transform(p, b.polygon))
            for p, b in zip(step, design.moving_bodies, strict=True)
        ]
        fixed = [shapely.polygons(f.polygon) for f in design.fixed_bodies]
        for i, a in enumerate(shapes):
            for b in shapes[:i] + fixed:
                if a.intersection(b).area > 1e-6:
                    return True
    return False


def transform(pose: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return polygon @ np.array([[c, s], [-s, c]]) + pose[:2]


def _recheck(design: Design, linkage: Linkage, rms_d: float = 0.02) -> np.ndarray:
    """The answer, followed with the generic Newton solver: rigid, in order, accurate to
    ``rms_d`` (RMS joint error over d), free of collisions. Returns each body's error at
    each pose ``(K, N, 2)``: its frame origin [mm] and angle [deg] against the input."""
    angles = linkage.pose_angles_deg
    steps = np.diff(angles)
    assert np.all(steps > 0) or np.all(steps < 0)
    sweep = np.radians(np.unique(np.concatenate([np.linspace(angles[0], angles[-1], 90), angles])))
    sweep = sweep[:: 1 if angles[-1] > angles[0] else -1]
    solver = NewtonSolver(linkage)
    path, residual = continuation(solver, sweep)
    assert len(path) == len(sweep), "the Newton solver could not follow the whole sweep"
    assert residual.max() < 1e-7  # every link rigid
    at = [int(np.argmin(np.abs(sweep - np.radians(a)))) for a in angles]
    index = {n: i for i, n in enumerate(linkage.joint_names)}
    errors = []
    for body in design.moving_bodies:
        link = linkage.body_links()[body.name]
        start = body.poses[0]
        for n_pose, a in enumerate(at):
            for j in link.joints:
                # Where the input pose puts the joint, and where the linkage has it.
                local = _to_body(start, path[0, index[j]])
                wanted = body.poses[n_pose].apply(local[None])[0]
                errors.append(np.sum((path[a, index[j]] - wanted) ** 2) / 100.0)  # d = 10
    assert np.sqrt(np.mean(errors)) < rms_d
    # Collisions along the Newton path: body poses from their links' first two joints.
    poses = np.empty((len(sweep), len(design.moving_bodies), 3))
    for k, body in enumerate(design.moving_bodies):
        link = linkage.body_links()[body.name]
        i0, i1 = index[link.joints[0]], index[link.joints[1]]
        v0 = path[0, i1] - path[0, i0]
        v = path[:, i1] - path[:, i0]
        turn = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(v0[1], v0[0])
        rel = np.array([body.poses[0].x_mm, body.poses[0].y_mm]) - path[0, i0]
        c, s = np.cos(turn), np.sin(turn)
        poses[:, k, 0] = path[:, i0, 0] + c * rel[0] - s * rel[1]
        poses[:, k, 1] = path[:, i0, 1] + s * rel[0] + c * rel[1]
        poses[:, k, 2] = body.poses[0].theta_rad + turn
    assert not _bodies_overlap(design, poses)
    out = np.empty((len(design.moving_bodies), len(at), 2))
    for k, body in enumerate(design.moving_bodies):
        for n_pose, a in enumerate(at):
            want = body.poses[n_pose]
            out[k, n_pose, 0] = np.hypot(poses[a, k, 0] - want.x_mm, poses[a, k, 1] - want.y_mm)
            turn = (poses[a, k, 2] - want.theta_rad + np.pi) % (2 * np.pi) - np.pi
            out[k, n_pose, 1] = abs(np.degrees(turn))
    return out


def _to_body(pose: Any, point: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose.theta_rad), np.sin(pose.theta_rad)
    d = point - np.array([pose.x_mm, pose.y_mm])
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


def _anchored(ground_joint: str) -> int:
    return 0 if ground_joint in ("q0", "r0") else int(ground_joint[1:])


def _random_chain(
    seed: int, k_bodies: int, span_deg: float, make: Any = chain_linkage
) -> tuple[Linkage, np.ndarray]:
    """A K-body chain (or, ``make=series_linkage``, four-bars in series) that moves freely
    over ``span_deg`` of crank with good transmission."""
    rng = np.random.default_rng(seed)
    names = [f"body{k}" for k in range(1, k_bodies + 1)]
    for _ in range(2000):
        xy = rng.uniform(0.0, 120.0, (3 * k_bodies + 1, 2))
        bars = [np.hypot(*(xy[a] - xy[b])) for a in range(len(xy)) for b in range(a)]
        if min(bars) <= 15.0:  # (also keeps chain_linkage's least joint spacing)
            continue
        linkage = make(xy, names)
        start = linkage.first_crank_angle_deg
        crank = start + np.linspace(0.0, span_deg, 60)
        plan = compile_plan(linkage)
        conf = solve(plan, linkage.xy, np.radians(crank))
        if conf.valid.all() and np.degrees(conf.worst_transmission_rad()).min() > 30.0:
            poses_deg = start + np.linspace(0.0, span_deg, 3)
            return linkage, poses_deg
    raise AssertionError("no such chain")


# E_rigid's Jacobian ---------------------------------------------------------


def _random_pieces(
    mechanism: str, k_bodies: int
) -> tuple[np.random.Generator, FamilyArrays, FloatArray, FloatArray]:
    """A family's arrays with random poses ``(K, 4, 3)`` and joints ``(J, 2)`` [mm], and the
    generator that drew them (seeded by ``k_bodies``)."""
    rng = np.random.default_rng(k_bodies)
    family = MECHANISMS[mechanism].family([f"body{k}" for k in range(k_bodies)])
    targets = np.zeros((k_bodies, 4, 3))
    targets[..., :2] = rng.uniform(0.0, 100.0, (k_bodies, 4, 2))
    targets[..., 2] = rng.uniform(-1.0, 1.0, (k_bodies, 4))
    xy = rng.uniform(0.0, 100.0, (family.n_joints, 2))
    return rng, family.arrays, targets, xy


@pytest.mark.parametrize(
    ("mechanism", "k_bodies"),
    [("chain", 1), ("chain", 2), ("chain", 3), ("series", 2), ("series", 3), ("slider-crank", 1)],
)
def test_rigidity_jacobian_matches_finite_differences(mechanism: str, k_bodies: int) -> None:
    """Every piece of E_rigid the Levenberg-Marquardt fits, its keep-out rows included."""
    rng, arrays, targets, xy = _random_pieces(mechanism, k_bodies)
    # Keep-out points near enough (and a spacing wide enough) that their rows are active.
    keep = xy[:3] + rng.uniform(-20.0, 20.0, (3, 2))
    spacing = 80.0
    xs, rows, jacs = rigidity_residuals(xy, 0.3, targets, arrays, 50.0, keep, spacing)
    fitted = [c for c in range(len(arrays.comp_free)) if arrays.comp_free[c] < 0]
    assert len(xs) == len(fitted) == k_bodies + 1  # the crank and a rocker per body
    assert any(np.count_nonzero(r[-3 * len(keep) :]) for r in rows)  # keep-out rows active
    h = 1e-6
    for c, x, jac in zip(fitted, xs, jacs, strict=True):
        numeric = np.empty_like(jac)
        for v in range(x.size):
            up, down = x.copy(), x.copy()
            up[v] += h
            down[v] -= h
            numeric[:, v] = (
                piece_residuals(c, up, xy, targets, arrays, 50.0, keep, spacing)[0]
                - piece_residuals(c, down, xy, targets, arrays, 50.0, keep, spacing)[0]
            ) / (2 * h)
        assert np.abs(jac).max() > 1e-3
        np.testing.assert_allclose(jac, numeric, atol=1e-6 * np.abs(jac).max())


def test_a_squared_distance_past_the_clear_ratio_settles_the_distance_test() -> None:
    """`geom.CLEAR`: where the kernels compare a squared distance with a bound grown (or
    shrunk) by it instead of taking the distance, the distance, however rounded, is on the
    same side of the bound. Distances within a few units in the last place of the bound,
    and far from it, at the scales of a scene (micrometres to metres)."""
    rng = np.random.default_rng(0)
    n = 20_000
    bound = 10.0 ** rng.uniform(-3.0, 3.0, n)
    relative = np.concatenate(
        [
            rng.uniform(-1e-15, 1e-15, n // 2),
            rng.choice([-1.0, 1.0], n // 2) * 10.0 ** rng.uniform(-12, 0, n // 2),
        ]
    )
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    dx, dy = bound * (1.0 + relative) * np.cos(angle), bound * (1.0 + relative) * np.sin(angle)
    squared = dx * dx + dy * dy
    beyond = squared > (CLEAR * bound) ** 2
    within = squared < (bound / CLEAR) ** 2
    assert np.all(np.hypot(dx, dy)[beyond] >= bound[beyond])
    assert np.all(np.hypot(dx, dy)[within] <= bound[within])
    assert beyond.sum() > n // 8 and within.sum() > n // 8  # both sides are exercised
    # The kernels' tests that use it give the exact comparison's verdict everywhere.
    exact = np.hypot(dx, dy)
    some = range(0, n, 7)
    assert [at_least(dx[i], dy[i], bound[i]) for i in some] == [exact[i] >= bound[i] for i in some]
    assert [at_most(dx[i], dy[i], bound[i]) for i in some] == [exact[i] <= bound[i] for i in some]


@pytest.mark.parametrize(("mechanism", "k_bodies"), [("chain", 2), ("slider-crank", 1)])
def test_keep_out_rows_skip_only_the_joints_clear_of_the_spacing(
    mechanism: str, k_bodies: int
) -> None:
    """The keep-out rows of E_rigid, whose distance is taken only where a joint may lie
    within the spacing (`geom.CLEAR`), are max(0, spacing - distance) / d, bit for bit as
    numpy reckons them from the distances: keep-out points at the spacing from a fitted
    joint to within a few units in the last place, either side, and well clear of it."""
    rng, arrays, targets, xy = _random_pieces(mechanism, k_bodies)
    spacing, d = 12.5, 50.0
    fitted = [c for c in range(len(arrays.comp_free)) if arrays.comp_free[c] < 0]
    near = 0
    for c in fitted:
        x = np.empty(2 * int(arrays.comp_vars[c]) + (1 if arrays.comp_line[c] >= 0 else 0))
        x[: 2 * int(arrays.comp_vars[c])] = xy[arrays.comp_joints[c, : arrays.comp_vars[c]]].ravel()
        x[2 * int(arrays.comp_vars[c]) :] = 0.3
        joint = x[:2]
        turn = rng.uniform(0.0, 2.0 * np.pi, 8)
        reach = spacing * (1.0 + np.array([-1e-15, -4e-16, 0.0, 4e-16, 1e-15, 2e-9, -0.3, 0.7]))
        keep = joint + reach[:, None] * np.stack([np.cos(turn), np.sin(turn)], axis=1)
        res, _ = piece_residuals(c, x, xy, targets, arrays, d, keep, spacing)
        n_vars = int(arrays.comp_vars[c])
        rows = res[res.size - n_vars * len(keep) - n_vars * (n_vars - 1) // 2 :]
        fitted_xy = x[: 2 * n_vars].reshape(n_vars, 2)
        others = [
            [*keep, *fitted_xy[lj + 1 :]] for lj in range(n_vars)
        ]  # each fitted joint against the keep-out points, then the later fitted joints
        expected = np.concatenate(
            [
                np.maximum(
                    0.0, spacing - np.maximum(np.hypot(*(np.array(o) - fitted_xy[lj]).T), 1e-12)
                )
                / d
                for lj, o in enumerate(others)
            ]
        )
        np.testing.assert_array_equal(rows, expected)
        near += int(np.count_nonzero(rows[: len(keep)]))
    assert near > 0  # rows within the spacing are active, the rest zero


@pytest.mark.parametrize("n_poses", [3, 5])
def test_attachment_rides_the_rocker(n_poses: int) -> None:
    """A ternary's top joint, fitted to its rocker in closed form: through a known six-bar's
    own poses it lands on the six-bar's joint and leaves the poses alone; through perturbed
    intermediate poses it keeps its bars rigid, and the first and last poses stay."""
    linkage, _ = _random_chain(4, 2, 70.0)
    angles = linkage.first_crank_angle_deg + np.linspace(0.0, 70.0, n_poses)
    design = _design_from(linkage, angles)
    problem = make_problem(design)
    family = MECHANISMS["chain"].family(problem.body_names)
    names = family.joint_names
    truth = np.array([linkage.xy[linkage.joint_index(n)] for n in names])
    top = names.index("p2")
    start = truth.copy()
    start[top] += 30.0  # where sampling drew it: the fit does not read it
    cand = Candidates(start[None], np.ascontiguousarray(problem.poses[None]), np.zeros(1))
    got, cost = fit(problem, family, cand, 1)
    np.testing.assert_allclose(got.xy[0, top], truth[top], atol=1e-6)
    np.testing.assert_allclose(got.targets[0], problem.poses, atol=1e-9)
    assert cost[0] < 1e-16

    # Body 2's intermediate poses moved: its rocker (on body 1) still fits exactly.
    rng = np.random.default_rng(0)
    moved = problem.poses.copy()
    moved[1, 1:-1, :2] += rng.normal(0.0, 2.0, moved[1, 1:-1, :2].shape)
    moved[1, 1:-1, 2] += rng.normal(0.0, 0.03, n_poses - 2)
    cand = Candidates(start[None], np.ascontiguousarray(moved[None]), np.zeros(1))
    got, _ = fit(problem, family, cand, 1)
    np.testing.assert_array_equal(got.targets[0][:, [0, -1]], moved[:, [0, -1]])
    np.testing.assert_array_equal(got.targets[0][0], moved[0])  # body 1 is no attachment's
    assert np.abs(got.targets[0][1] - moved[1]).max() > 1e-3  # body 2 rides the rocker
    carried = np.empty((n_poses, len(names), 2))
    carry(got.xy[0], got.targets[0], family.arrays.joint_body, carried)
    for a, b in (("p2", "q1"), ("p2", "r0"), ("q1", "r0")):
        length = np.hypot(*(carried[:, names.index(a)] - carried[:, names.index(b)]).T)
        np.testing.assert_allclose(length, length[0], rtol=1e-9)


# Hard constraints, one at a time --------------------------------------------

GRASHOF = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]}
# Longest + shortest > the other two: a triple rocker.
NON_GRASHOF = {"q0": [0.0, 0.0], "r0": [60.0, 0.0], "p1": [40.0, 30.0], "q1": [75.0, 45.0]}


def _judge(design: Design, linkage: Linkage, poses_override: np.ndarray | None = None) -> str:
    """The first constraint the exact candidate ``linkage`` fails, or "kept"."""
    problem = make_problem(design)
    family = MECHANISMS["chain"].family(problem.body_names)
    targets = problem.poses[None] if poses_override is None else poses_override[None]
    cand = Candidates(linkage.xy[None], np.ascontiguousarray(targets), np.zeros(1))
    ev = evaluate(problem, family, cand, problem.checks(design.search, design.weights), 1)
    return "kept" if ev.valid[0] else CONSTRAINTS[ev.failed[0]]


def _mirrored_pose(linkage: Linkage, crank_deg: float, first: np.ndarray) -> np.ndarray:
    """The coupler's pose at ``crank_deg`` on the other assembly (q1 mirrored over p1-r0)."""
    q0, r0, p1_0, q1_0 = (linkage.xy[linkage.joint_index(n)] for n in ("q0", "r0", "p1", "q1"))
    t = np.radians(crank_deg)
    p1 = q0 + np.hypot(*(p1_0 - q0)) * np.array([np.cos(t), np.sin(t)])
    a, b = np.hypot(*(q1_0 - p1_0)), np.hypot(*(q1_0 - r0))
    d = np.hypot(*(r0 - p1))
    e = (r0 - p1) / d
    along = (a * a - b * b + d * d) / (2 * d)
    u, w = r0 - p1_0, q1_0 - p1_0
    side = np.sign(u[0] * w[1] - u[1] * w[0])
    q1 = p1 + along * e - side * np.sqrt(a * a - along * along) * np.array([-e[1], e[0]])
    v0, v = q1_0 - p1_0, q1 - p1
    turn = np.arctan2(v[1], v[0]) - np.arctan2(v0[1], v0[0])
    c, s = np.cos(turn), np.sin(turn)
    rel = first[:2] - p1_0
    moved = p1 + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
    return np.array([moved[0], moved[1], first[2] + turn])


def test_a_valid_four_bar_is_kept() -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 60.0, 120.0, 200.0]))
    assert _judge(design, linkage) == "kept"


def test_order_defect_is_rejected() -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 100.0, 50.0, 150.0]))
    assert _judge(design, linkage) == "order"


@pytest.mark.parametrize(("joints", "expected"), [(GRASHOF, "circuit"), (NON_GRASHOF, "branch")])
def test_poses_on_the_other_assembly_are_a_circuit_or_branch_defect(
    joints: dict[str, list[float]], expected: str
) -> None:
    linkage = chain_linkage(joints, ["body1"])
    start = linkage.first_crank_angle_deg
    angles = start + np.array([0.0, 10.0, 20.0])
    design = _design_from(linkage, angles)
    assert _judge(design, linkage) == "kept"
    problem = make_problem(design)
    poses = problem.poses.copy()
    poses[0, 2] = _mirrored_pose(linkage, float(angles[2]), poses[0, 0])
    assert _judge(design, linkage, poses) == expected


def test_poor_transmission_is_rejected() -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    angles = start + np.array([0.0, 60.0, 120.0])
    conf = solve(
        compile_plan(linkage),
        linkage.xy,
        np.radians(np.linspace(float(angles[0]), float(angles[2]), 200)),
    )
    worst = float(np.degrees(conf.worst_transmission_rad()).min())
    below = _design_from(linkage, angles, search={"min_transmission_deg": worst - 1.0})
    above = _design_from(linkage, angles, search={"min_transmission_deg": worst + 1.0})
    assert _judge(below, linkage) == "kept"
    assert _judge(above, linkage) == "transmission"


def test_a_bodys_own_avoid_regions_hold_only_the_links_on_that_body() -> None:
    """As the original tool's per-body linkage_avoidance (and as verify models them): the
    crank (the ground and body1) keeps out of body1's regions, the ternary rocker1 (body1
    and body2) only out of the shared ones."""
    linkage, angles = _random_chain(4, 2, 70.0)
    mid = np.radians(np.mean(angles[[0, -1]]))
    at = solve(compile_plan(linkage), linkage.xy, np.array([mid])).joints[0, 0]

    def square_on(a: str, b: str) -> list[list[float]]:
        pa, pb = at[linkage.joint_index(a)], at[linkage.joint_index(b)]
        centre = pa + 0.1 * (pb - pa)
        return _box(centre[None], 2.0)

    crank, rocker = square_on("q0", "p1"), square_on("r0", "q1")
    family = MECHANISMS["chain"].family(["body1", "body2"])
    owner = dict(zip(map(tuple, family.arrays.link_pairs), family.arrays.bar_owner, strict=True))
    index = {n: i for i, n in enumerate(family.joint_names)}
    assert owner[(index["q0"], index["p1"])] == 0 and owner[(index["r0"], index["q1"])] == -2

    def judge(shared: list[Any], own: dict[str, Any]) -> str:
        return _judge(_design_from(linkage, angles, avoid=shared, own_avoid=own), linkage)

    assert judge([], {}) == "kept"
    assert judge([], {"body1": [crank]}) == "collision"
    assert judge([], {"body2": [crank]}) == "kept"
    assert judge([rocker], {}) == "collision"
    assert judge([], {"body1": [rocker], "body2": [rocker]}) == "kept"


def test_collision_with_a_fixed_body_and_an_avoid_region_is_rejected() -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    angles = start + np.array([0.0, 60.0, 120.0])
    plan = compile_plan(linkage)
    conf = solve(plan, linkage.xy, np.radians([start + 30.0]))
    free = _design_from(linkage, angles)
    mid = body_poses(plan, conf.joints, free.moving_bodies[0].pose_array()[:1], linkage.xy)
    centre = mid[0, 0, 0, :2]  # the square's centre halfway between poses 1 and 2
    block = {"name": "block", "polygon": _box(centre[None], 2.0)}
    assert _judge(_design_from(linkage, angles, fixed=[block]), linkage) == "collision"
    crank_mid = conf.joints[0, 0, linkage.joint_index("p1")] / 2  # middle of the crank
    avoid = [_box(crank_mid[None], 1.0)]
    assert _judge(_design_from(linkage, angles, avoid=avoid), linkage) == "collision"
    assert _judge(free, linkage) == "kept"


# Known answers ---------------------------------------------------------------


@pytest.mark.parametrize(("seed", "k_bodies"), [(3, 1), (4, 2), (5, 3)])
def test_generated_chain_problems_are_solved(seed: int, k_bodies: int) -> None:
    linkage, angles = _random_chain(seed, k_bodies, 70.0)
    design = _design_from(linkage, angles)
    result = synthesize(design, jobs=1)
    assert result.record["mechanism"] == "multibar"
    _recheck(design, result.linkage)


def _chain_samples(n: int) -> tuple[Problem, Family, Checks, Candidates]:
    """A two-body chain's design with an exact answer, and n of its sampled candidates."""
    linkage, angles = _random_chain(4, 2, 70.0)
    design = _design_from(linkage, angles)
    problem = make_problem(design)
    family = MECHANISMS["chain"].family(problem.body_names)
    checks = problem.checks(design.search, design.weights)
    cand, _, _ = sample_candidates(
        problem, family, np.random.default_rng(1), n, design.search.sigma, 2, checks
    )
    return problem, family, checks, cand


def test_each_distinct_candidate_evaluated_once_ranks_as_all_of_them() -> None:
    """`distinct` keeps the first of each set of candidates alike bit for bit (what the
    polish evaluates of its refits); the cheapest distinct valid linkages of a batch with
    repeats are the same whether every candidate is evaluated or only those it keeps."""
    problem, family, checks, cand = _chain_samples(600)
    rng = np.random.default_rng(2)
    order = rng.integers(0, len(cand), 1500)  # repeats, in no order
    batch = cand.take(order)
    kept = distinct(batch)
    _, first = np.unique(order, return_index=True)
    assert np.array_equal(kept, np.sort(first))
    ev = evaluate(problem, family, batch, checks, 2)
    every = Scored.from_evaluation(batch, ev).ranked(ELITE)
    once = batch.take(kept)
    some = Scored.from_evaluation(once, evaluate(problem, family, once, checks, 2)).ranked(ELITE)
    assert len(every) >= 10
    assert np.array_equal(every.total, some.total)
    assert np.array_equal(every.cand.xy, some.cand.xy)
    assert np.array_equal(every.pose_angles_rad, some.pose_angles_rad)


def test_the_polish_sweeps_only_the_refits_cheap_enough_to_be_kept(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """`_polish` sweeps for collisions only the refits that cost less than its elite's
    `ELITE`-th entry (`_entry_cost`). From an elite of 2 * ELITE distinct valid samples of
    a two-body chain it keeps the same linkages, bit for bit, as when every refit is swept;
    and the bound left some refits unswept, so the two runs differ in what they swept."""
    problem, family, checks, cand = _chain_samples(4000)
    elite = Scored.from_evaluation(cand, evaluate(problem, family, cand, checks, 2))
    elite = elite.ranked(2 * ELITE)
    assert len(elite) == 2 * ELITE
    bound = run._entry_cost(elite)
    assert bound == elite.total[ELITE - 1]
    full = run.evaluate
    unswept: list[int] = []

    def counted(*args: Any, **kwargs: Any) -> Evaluation:
        ev = full(*args, **kwargs)
        unswept.append(int(np.sum(ev.failed == UNSWEPT)))
        return ev

    monkeypatch.setattr(run, "evaluate", counted)
    bounded = run._polish(problem, family, elite, checks, 2)
    monkeypatch.setattr(
        run, "evaluate", lambda *args, below=math.inf: counted(*args, below=math.inf)
    )
    every = run._polish(problem, family, elite, checks, 2)
    assert unswept[0] > 0 and unswept[1] == 0
    assert len(bounded) == ELITE
    for name in ("total", "costs", "pose_angles_rad", "pose_error", "min_transmission_rad"):
        assert np.array_equal(getattr(bounded, name), getattr(every, name)), name
    for name in ("xy", "targets", "phi"):
        assert np.array_equal(getattr(bounded.cand, name), getattr(every.cand, name)), name


def test_candidates_are_the_winner_then_cheaper_distinct_answers_each_checked() -> None:
    """What the studio shows to choose from: the winner first, then distinct linkages in
    cost order, each re-checked by the Newton solver, each its own synthesis record."""
    linkage, angles = _random_chain(3, 1, 70.0)
    design = _design_from(linkage, angles)
    result = synthesize(design, jobs=2, candidates=4)
    assert result.candidates[0].linkage is result.linkage
    assert len(result.candidates) >= 2
    costs = [c.record["cost"]["total"] for c in result.candidates]
    assert costs == sorted(costs)
    assert costs[0] == result.record["cost"]["total"]
    for i, c in enumerate(result.candidates):
        _recheck(design, c.linkage)
        for other in result.candidates[:i]:
            assert _joints_apart_d(design, c.linkage, other.linkage) >= DISTINCT_D
        record = result.for_candidate(i).record
        assert record["cost"] == c.record["cost"]
        assert record["layerable"] == (c.stack is not None)
    assert synthesize(design, jobs=2).candidates == ()


def _joints_apart_d(design: Design, a: Linkage, b: Linkage) -> float:
    """How far apart two linkages are in units of d (the least d of the design's bodies):
    the largest distance between same-named joints at the first pose; infinite for
    linkages of different joints."""
    if a.joint_names != b.joint_names:
        return math.inf
    d_mm = float(np.min(make_problem(design).d_mm))
    return float(np.max(np.linalg.norm(a.xy - b.xy, axis=-1))) / d_mm


def test_the_wall_beds_candidates_are_distinct_linkages_not_one_four_times() -> None:
    """The wall bed's elite clusters round its winner: before `DISTINCT_D` its four
    candidates were one linkage (0.07 apart in cost, 0.1 mm in link length). Now each
    topology that meets the poses is shown, and no two candidates of one topology stand
    less than a tenth of d apart in every joint, though the elite holds such pairs."""
    design = load_design(Path(__file__).parents[2] / "examples" / "wall-bed" / "design.json")
    result = synthesize(design, samples=20_000, jobs=2, candidates=5)
    shown = result.candidates
    assert len(shown) == 5
    for i, c in enumerate(shown):
        _recheck(design, c.linkage)
        for other in shown[:i]:
            assert _joints_apart_d(design, c.linkage, other.linkage) >= DISTINCT_D
    # Every topology whose elite holds a linkage that meets the poses is among them.
    assert {c.record["topology"] for c in shown} == {"chain", "series"}
    # The test can fail: the elite does hold pairs of near-duplicates (more than 0.1 mm
    # apart, the old rule, and less than a tenth of d) that only this rule keeps apart.
    problem = make_problem(design)
    families = {f.topology: f for f in families_for(design)}
    elite = [
        build_linkage(problem, families[run.topology], pick)
        for run, pick in _elites_by_cost(result.runs)[:16]
        if run.topology == "chain"
    ]
    old_rule = 0.1 / float(np.min(problem.d_mm))
    apart = [_joints_apart_d(design, a, b) for i, a in enumerate(elite) for b in elite[:i]]
    assert any(old_rule < x < DISTINCT_D for x in apart), apart


@pytest.mark.parametrize(("seed", "k_bodies"), [(3, 2), (6, 3)])
def test_four_bars_in_series_keep_their_exact_answer(seed: int, k_bodies: int) -> None:
    """The series family's loops, plan and defect test accept the linkage a problem was
    read off, at its own poses, with no pose error; and the chain topology's arrays do not
    (its bodies carry joints the series linkage puts on the ground)."""
    linkage, angles = _random_chain(seed, k_bodies, 70.0, make=series_linkage)
    design = _design_from(linkage, angles)
    problem = make_problem(design)
    family = MECHANISMS["series"].family(problem.body_names)
    assert family.joint_names == linkage.joint_names
    cand = Candidates(linkage.xy[None], np.ascontiguousarray(problem.poses[None]), np.zeros(1))
    ev = evaluate(problem, family, cand, problem.checks(design.search, design.weights), 1)
    assert ev.valid[0], CONSTRAINTS[ev.failed[0]]
    assert ev.pose_error[0].max() < 1e-6
    assert family.topology == "series" and family.name == "multibar"
    ground = {j.name for j in linkage.joints if j.ground}
    assert ground == {"q0", *(f"r{k}" for k in range(k_bodies))}


@pytest.mark.parametrize("seed", [3, 11])
def test_problems_read_off_four_bars_in_series_are_solved(seed: int) -> None:
    """Poses read off a Watt-II six-bar: the series family's own best meets them, and so
    does the winner, whichever topology it is (seed 3: the chain's, 11: the series')."""
    linkage, angles = _random_chain(seed, 2, 70.0, make=series_linkage)
    design = _design_from(linkage, angles)
    result = synthesize(design, jobs=2)
    _recheck(design, result.linkage)
    problem = make_problem(design)
    families = {f.topology: f for f in families_for(design)}
    assert set(families) == {"chain", "series"}
    (series,) = [r for r in result.runs if r.topology == "series"]
    assert series.best is not None
    _recheck(design, build_linkage(problem, families["series"], series.best))


@pytest.mark.parametrize(("make", "seed"), [(chain_linkage, 5), (series_linkage, 6)])
def test_a_three_body_chains_rockers_are_exact_rockers_of_its_poses(make: Any, seed: int) -> None:
    """Three poses read off a known K = 3 chain (four-bars in series): each of its ternary
    rockers, on the frame of its loop (the chain's second on body 1), solves the exact
    rocker's equations of `benchmarks/exact_six_bars.py` at its own q, and they give back
    its pivot and p; a q moved by 1 mm does not."""
    linkage, angles = _random_chain(seed, 3, 70.0, make=make)
    design = _design_from(linkage, angles)
    poses = [np.array([p.as_array() for p in b.poses]) for b in design.moving_bodies]
    index = {n: i for i, n in enumerate(linkage.joint_names)}
    rockers = ternaries("chain" if make is chain_linkage else "series", 3)
    assert len(rockers) == 2
    for k, (pivot, q, p, frame) in enumerate(rockers):
        seen = poses[frame] if frame >= 0 else None
        moves_b, moves_c = motions(poses[k], seen), motions(poses[k + 1], seen)
        miss, at_pivot, at_p = rocker(linkage.xy[index[q]], moves_b, moves_c)
        assert np.abs(miss).max() < 1e-6, (q, miss)
        np.testing.assert_allclose(at_pivot, linkage.xy[index[pivot]], atol=1e-6)
        np.testing.assert_allclose(at_p, linkage.xy[index[p]], atol=1e-6)
        moved = rocker(linkage.xy[index[q]] + np.array([1.0, 0.0]), moves_b, moves_c)[0]
        assert np.abs(moved).max() > 1e-3, (q, moved)


ACCURACY_ONLY = {"accuracy": 1.0, "smoothness": 0.0, "location": 0.0, "size": 0.0}


# The paper's settings are 100,000 samples; these problems get 2,048, and 20,000 where a
# ternary rocker is isolated (K = 3, or K = 2 through four poses): at 2,048 the winner of
# those misses by 0.6-1.2 mm and up to 1.7 deg (seeds 5, 6, 10), at 20,000 by nothing.
# Before issue 28's item 4, seed 14's five poses were missed by 1.8 mm / 6.1 deg, and for
# seed 11's six no valid linkage was found.
@pytest.mark.parametrize(
    ("seed", "k_bodies", "n_poses", "samples"),
    [
        (3, 1, 4, 2048),
        (8, 1, 5, 2048),
        (14, 1, 5, 2048),
        (11, 1, 6, 2048),
        (4, 2, 3, 2048),
        (9, 2, 3, 2048),
        (10, 2, 4, 20000),
        (5, 3, 3, 20000),
    ],
)
def test_accuracy_only_meets_every_pose_of_an_exact_problem(
    seed: int, k_bodies: int, n_poses: int, samples: int
) -> None:
    """The paper's Fig. 11a weights, poses read off a known chain, the default pose noise:
    every pose within 0.5 mm and 0.5 deg, as the Newton solver finds the answer."""
    linkage, _ = _random_chain(seed, k_bodies, 70.0)
    start = linkage.first_crank_angle_deg
    angles = start + np.linspace(0.0, 70.0, n_poses)
    search = {"sigma": 0.5, "samples": samples}
    if samples > 2048:
        search |= {"particles": 100, "iterations": 10}
    design = _design_from(linkage, angles, search=search, weights=ACCURACY_ONLY)
    result = synthesize(design, jobs=2)
    errors = _recheck(design, result.linkage)
    assert errors[..., 0].max() < 0.5 and errors[..., 1].max() < 0.5, errors
    reported = result.record["pose_errors"]
    for k, body in enumerate(design.moving_bodies):
        got = np.array([[e["position_mm"], e["angle_deg"]] for e in reported[body.name]])
        np.testing.assert_allclose(got, errors[k], atol=0.05)


# Poses read off a 4R four-bar or an RRRP slider-crank that carries a 80-140 mm body, four
# to six of them (benchmarks/many_poses.py's exact set, fewer samples): before issue 28's
# item 4 the six-pose four-bar's winner missed by 0.62 mm / 0.32 deg.
@pytest.mark.parametrize("kind", ["fourbar", "slider_crank"])
@pytest.mark.parametrize("n_poses", [4, 5, 6])
def test_accuracy_only_meets_more_poses_than_three_of_a_known_mechanism(
    kind: str, n_poses: int
) -> None:
    """A problem with an exact answer, four to six poses, the paper's Fig. 11a weights:
    every pose within 0.5 mm and 0.5 deg, as the Newton solver finds the answer."""
    design, _ = known_problem(kind, 0, n_poses)
    search = replace(design.search, samples=4096, iterations=5, particles=50)
    design = replace(design, search=search, weights=Weights(**ACCURACY_ONLY))
    result = synthesize(design, jobs=2)
    errors = _recheck(design, result.linkage)
    assert errors[..., 0].max() < 0.5 and errors[..., 1].max() < 0.5, errors


def test_a_linkage_that_misses_a_key_pose_is_no_answer() -> None:
    """Valid elites of a known problem meet its poses; judged against the same problem with
    one intermediate pose moved by the body's extent, none does, and the error says which."""
    linkage, angles = _random_chain(4, 2, 70.0)
    design = _design_from(linkage, angles)
    result = synthesize(design, jobs=1)
    problem = make_problem(design)
    families = families_for(design)
    run, _, _ = _pick_layerable(design, problem, families, result.runs, None)
    assert run.best is not None
    data = design.to_json()
    moved = data["moving_bodies"][1]["poses"][1]
    moved["x"] += float(problem.scene.extent[1])
    shifted = parse_design(data, "shifted")
    with pytest.raises(NoSolutionError, match=r"leaves 'body2' \d+ mm .* from its pose 2"):
        _pick_layerable(shifted, make_problem(shifted), families, result.runs, None)


def test_generated_slider_crank_problem_is_solved() -> None:
    rng = np.random.default_rng(7)
    linkage, _ = slider_crank(rng, 30.0, 80.0, 10.0, 0.4, True)
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 40.0, 80.0]))
    result = synthesize(design, jobs=1)
    assert result.linkage.slider is not None
    _recheck(design, result.linkage)


# Determinism, the command line -------------------------------------------


def test_same_seed_same_linkage_for_any_jobs() -> None:
    """Three sampling blocks: on two jobs the second and third are drawn ahead, on a thread
    of their own, beside the kernels of the block before; every count of the search is the
    same as on one job, where each is drawn in turn."""
    linkage, angles = _random_chain(4, 2, 70.0)
    design = _design_from(linkage, angles, search={"sigma": 0.5, "samples": 4200})
    one, two = synthesize(design, jobs=1), synthesize(design, jobs=2)
    other = synthesize(design, seed=11, jobs=2).linkage.to_json()
    assert json.dumps(one.linkage.to_json()) == json.dumps(two.linkage.to_json())
    assert json.dumps(one.linkage.to_json()) != json.dumps(other)
    for key in ("counts", "rejected", "cost"):
        assert one.record[key] == two.record[key], key


def _three_pose_design_file(tmp_path: Path) -> tuple[Design, Path]:
    """The Grashof four-bar's body at 0, 60 and 120 deg of crank, as ``tmp_path/design.json``."""
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 60.0, 120.0]), search={"sigma": 0.5})
    src = tmp_path / "design.json"
    src.write_text(json.dumps(design.to_json()))
    return design, src


def test_cli_writes_the_whole_folder(tmp_path: Path) -> None:
    _, src = _three_pose_design_file(tmp_path)
    out = tmp_path / "out"
    assert main(["synth", str(src), "-o", str(out), "--samples", "1000", "--jobs", "1"]) == 0
    names = {
        "design.json",
        "linkage.json",
        "stack.json",
        "synthesis.json",
        "preview.svg",
        "motion.json",
        "animation.svg",
    }
    assert {p.name for p in out.iterdir()} == names
    record = json.loads((out / "synthesis.json").read_text())
    # The stack is the winner's, solved once: verify and fabricate read it as it is.
    stack = load_stack(out / "stack.json", load_linkage(out / "linkage.json"))
    assert record["stack"] == {"layers": stack.n_layers, "servo_hub": stack.servo_hub}
    settings = stack.params.layering_settings()
    if not stack.servo_hub:
        settings = replace(settings, hub_radius_mm=0.0)
    problem = layering_problem(load_design(src), load_linkage(out / "linkage.json"), settings)
    assert violations(problem.constraints, stack.levels) == []
    assert set(stack.levels) == set(problem.names)
    assert set(record["times_s"]) == {"sampling", "defects", "collision", "pfo", "total"}
    assert record["counts"]["samples"] == 1000
    assert record["min_transmission_deg"] >= 10.0
    result = load_linkage(out / "linkage.json")
    assert load_design(out / "design.json") == load_design(src)
    assert len(result.pose_angles_deg) == 3


def test_a_design_edited_during_the_run_is_not_what_is_stored(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """OUT/design.json is the design the linkage was made for, read once at the start,
    even when the user saves an edited design.json while synth runs."""
    import linkwright.synthesis.synth.run as run

    design, src = _three_pose_design_file(tmp_path)
    original = load_design(src)
    edited = design.to_json()
    edited["name"] = "edited meanwhile"
    edited["moving_bodies"][0]["poses"][1]["x"] += 50.0
    real = run.synthesize

    def edit_then_synthesize(*args: Any, **kwargs: Any) -> Any:
        src.write_text(json.dumps(edited))
        return real(*args, **kwargs)

    monkeypatch.setattr(run, "synthesize", edit_then_synthesize)
    out = tmp_path / "out"
    assert main(["synth", str(src), "-o", str(out), "--samples", "1000", "--jobs", "1"]) == 0
    assert load_design(out / "design.json") == original
    assert load_design(src).name == "edited meanwhile"


@pytest.mark.parametrize(
    ("command", "option", "reason"),
    [
        ("synth", ["--seed", "-1"], "--seed: must be in [0, 9.22337e+18], got -1"),
        ("synth", ["--samples", str(10**12)], "--samples: must be in [1, 1e+07]"),
        ("synth", ["--jobs", "0"], "--jobs: must be in [1, 256], got 0"),
        ("design", ["--samples", str(10**12)], "--samples: must be in [1, 1e+07]"),
        ("design", ["--seed", "-1"], "--seed: must be in [0, 9.22337e+18], got -1"),
    ],
)
def test_synth_options_out_of_range_are_exit_2_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    command: str,
    option: list[str],
    reason: str,
) -> None:
    """`--seed -1` was a traceback; `--samples` on the command line skipped the design's
    bound on samples, and `design` had no upper bounds at all."""
    example = Path(__file__).parents[2] / "examples" / "garbage-truck" / "design.json"
    out = tmp_path / "out"
    assert main([command, str(example), "-o", str(out), *option]) == 2
    assert reason in capsys.readouterr().err
    assert not out.exists()


def test_a_rerun_replaces_only_synths_files(tmp_path: Path) -> None:
    """A second synth into the same folder replaces its own files and keeps the rest: the
    user's notes, a later stage's verify.json and parts/, the bench's rig/ logs."""
    _, src = _three_pose_design_file(tmp_path)
    out = tmp_path / "out"
    args = ["synth", str(src), "-o", str(out), "--samples", "1000", "--jobs", "1"]
    assert main([*args, "--seed", "1"]) == 0
    first = (out / "linkage.json").read_text()
    keep = {"notes.txt": "mine", "verify.json": "{}", "parts/a.stl": "solid", "rig/run.csv": "t"}
    for name, text in keep.items():
        (out / name).parent.mkdir(exist_ok=True)
        (out / name).write_text(text)
    assert main([*args, "--seed", "2"]) == 0
    assert (out / "linkage.json").read_text() != first
    for name, text in keep.items():
        assert (out / name).read_text() == text, name
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left


@pytest.mark.parametrize("target", ["file", "cwd", "parent"])
def test_cli_refuses_an_output_that_is_a_file_or_holds_the_working_folder(
    tmp_path: Path,
    target: str,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    design = _design_from(linkage, linkage.first_crank_angle_deg + np.array([0.0, 60.0]))
    src = tmp_path / "design.json"
    src.write_text(json.dumps(design.to_json()))
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("mine")
    monkeypatch.chdir(work)
    out = {"file": str(src), "cwd": ".", "parent": ".."}[target]
    assert main(["synth", str(src), "-o", out, "--samples", "300", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "-o" in err and ("is a file" in err if target == "file" else "working folder" in err)
    assert json.loads(src.read_text())["name"] == "generated"  # the design is untouched
    assert sorted(p.name for p in work.iterdir()) == ["mine.txt"]


def test_cli_exits_1_with_counts_when_nothing_survives(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 60.0, 120.0]))
    data = design.to_json()
    # A long thin wall between the first and the second pose, clear of the body at every
    # pose: the body must cross it to get from one to the other.
    first, second = (design.moving_bodies[0].poses[i] for i in (0, 1))
    a, b = np.array([first.x_mm, first.y_mm]), np.array([second.x_mm, second.y_mm])
    n = (b - a) / np.linalg.norm(b - a)
    t = np.array([-n[1], n[0]])
    mid = 0.5 * (a + b)
    wall = [mid - 2000 * t - n, mid + 2000 * t - n, mid + 2000 * t + n, mid - 2000 * t + n]
    data["fixed_bodies"] = [{"name": "wall", "polygon": [list(map(float, w)) for w in wall]}]
    src = tmp_path / "design.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["synth", str(src), "-o", str(out), "--samples", "500", "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert "no valid linkage" in err and "--samples" in err
    # Nor in the regions enlarged as the original tools enlarge them.
    assert "nor with the linkage regions enlarged 2x and then 3x about their centres" in err
    # The candidates that got furthest collided with the wall, and the advice says so.
    assert "furthest failed collision" in err and "collision: more room between" in err
    assert not out.exists()


@pytest.mark.parametrize("apart_mm", [-5.0, 0.3])
def test_a_key_pose_nearer_a_fixed_body_than_the_printing_gap_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], apart_mm: float
) -> None:
    """A wall under the second pose, overlapping the body or 0.3 mm below it:
    printed parts must keep 0.4 mm apart along the motion, so no linkage can get there, and
    synth says which pose and which bodies at once, before any sampling."""
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 60.0, 120.0]))
    body = design.moving_bodies[0]
    outline = body.poses[1].apply(body.polygon)
    low = float(outline[:, 1].min())
    x0, x1 = float(outline[:, 0].min()), float(outline[:, 0].max())
    data = design.to_json()
    data["fixed_bodies"] = [
        {"name": "wall", "polygon": [[x0, low - 10], [x1, low - 10], [x1, low - apart_mm],
                                      [x0, low - apart_mm]]}
    ]  # fmt: skip
    src = tmp_path / "design.json"
    src.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["synth", str(src), "-o", str(out), "--samples", "500", "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert "moving_bodies[0].poses[1]" in err and "wall" in err and "printing gap" in err
    assert ("overlaps" in err) == (apart_mm < 0.0)
    assert not out.exists()


@pytest.mark.parametrize(
    ("signum", "status", "word"),
    STOPS,
)
def test_ctrl_c_and_sigterm_stop_a_threaded_synth_at_once(
    tmp_path: Path, signum: int, status: int, word: str
) -> None:
    """SIGINT (or SIGTERM) in the middle of sampling on two threads: exit 130 (143) at once,
    one line, no traceback, nothing written (issue 15's "has not exited after 150 s", and
    SIGTERM "reported as Ctrl-C")."""
    # The kernels compiled (and cached on disk) first: a Ctrl-C during the first-run
    # compile is also heard (`synthesis.synth.threads`), but may take longer than 2 s.
    linkage, angles = _random_chain(5, 3, 70.0)
    synthesize(_design_from(linkage, angles, search={"samples": 300}), jobs=2)
    out = tmp_path / "out"
    example = Path(__file__).parents[2] / "examples" / "power-shovel" / "design.json"
    argv = ["synth", str(example), "-o", str(out), "--jobs", "2"]
    # 1 s after it holds OUT: the kernels loaded, sampling under way (a run takes ~15 s)
    returncode, err, took = stop_after(argv, signum, 1.0, working_in=out)
    assert returncode == status, err
    assert took < STOP_BOUND_S, took
    assert "Traceback" not in err and err.strip().endswith(word), err
    assert list(out.iterdir()) == []


def _after_first_loop_unit(arrays: FamilyArrays) -> NDArray[np.bool_]:
    """The joints fitted after the first unit of pieces that completes a loop (the units
    of `fit.fit_candidate`): ``(J,)``."""
    n_pieces = arrays.comp_joints.shape[0]
    first, checked, loops = 0, False, False
    for c in range(n_pieces):
        checked = checked or c == arrays.order_ready or c in arrays.loop_ready
        loops = loops or c in arrays.loop_ready
        attached_next = c + 1 < n_pieces and arrays.comp_free[c + 1] >= 0
        if c < n_pieces - 1 and (not checked or attached_next):
            continue
        if loops:
            return np.asarray(arrays.comp_of) > c
        first, checked = c + 1, False
    raise AssertionError(f"no unit completes a loop (from piece {first})")


def test_the_units_after_one_that_failed_every_try_are_fitted_from_their_first_start() -> None:
    """A unit whose checks fail at every start dooms the candidate, so the units after it
    take no other start: with a transmission bound no loop meets, their redraws (NaN
    here) are never read. With the design's own bound they are, so the test can fail."""
    linkage, angles = _random_chain(4, 2, 70.0)
    design = _design_from(linkage, angles)
    problem = make_problem(design)
    family = MECHANISMS["chain"].family(problem.body_names)
    checks = problem.checks(design.search, design.weights)
    later = _after_first_loop_unit(family.arrays)
    assert later.any()
    n, starts = 300, int(np.max(family.arrays.comp_tries)) - 1
    rng = np.random.default_rng(5)
    first, _, _ = sample_candidates(problem, family, rng, n, design.search.sigma, 2, checks)
    redraws = Candidates(
        first.xy[rng.integers(0, n, (n, starts))], first.targets, np.zeros((n, starts))
    )
    blind = Candidates(redraws.xy.copy(), first.targets, redraws.phi)
    blind.xy[:, :, later] = np.nan
    unmeetable = checks._replace(min_transmission_rad=math.pi)
    a, cost_a = fit(problem, family, first, 2, redraws, unmeetable)
    b, cost_b = fit(problem, family, first, 2, blind, unmeetable)
    assert np.isfinite(b.xy).all() and np.isfinite(cost_b).all()
    assert np.array_equal(a.xy, b.xy) and np.array_equal(cost_a, cost_b)
    meetable, _ = fit(problem, family, first, 2, blind, checks)
    assert not np.isfinite(meetable.xy).all()  # a unit that passed some try went on redrawing
