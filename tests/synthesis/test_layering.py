"""Depth ordering (synthesis/layering.py): constraints from the sweep, the SCIP program."""

from __future__ import annotations

import importlib.util
import itertools
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from linkwright.synthesis.layering import (
    Below,
    Component,
    Differ,
    LayeringProblem,
    LayeringSettings,
    NoLayeringError,
    Outside,
    Pin,
    Segment,
    connector_attachment,
    is_layerable,
    layering_problem,
    minimal_conflict,
    solve_layering,
    violations,
)


def _cases() -> ModuleType:
    path = Path(__file__).parents[1] / "fabrication" / "cases.py"
    spec = importlib.util.spec_from_file_location("fabrication_cases", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


cases = _cases()


def _problem(
    names: list[str], constraints: list, pins: dict[str, tuple[str, ...]] | None = None
) -> LayeringProblem:
    dot = (Segment(np.zeros(2), np.zeros(2), 1.0),)
    comps = tuple(Component(n, "link", None, None, (), dot) for n in names)
    pin_list = tuple(Pin(k, (k,), v, False) for k, v in (pins or {}).items())
    return LayeringProblem(comps, pin_list, tuple(constraints))


def test_fewest_layers_first() -> None:
    # A triangle of "different layer" pairs needs 3 layers; a chain of Below needs its length.
    tri = _problem(
        ["a", "b", "c"], [Differ(x, y, "t") for x, y in itertools.combinations("abc", 2)]
    )
    assert solve_layering(tri).n_layers == 3
    chain = _problem(
        ["a", "b", "c", "d"], [Below("a", "b", "t"), Below("b", "c", "t"), Below("c", "d", "t")]
    )
    result = solve_layering(chain)
    assert result.n_layers == 4
    assert [result.levels[n] for n in "abcd"] == [1, 2, 3, 4]


@pytest.mark.parametrize(("pinned_to", "expected"), [("a", 1), ("c", 3)])
def test_then_shortest_pins(pinned_to: str, expected: int) -> None:
    # a < b < c fixes three layers; d only has to avoid b's layer, so it can go to 1 or 3:
    # the pin joining it to a (or to c) decides, and the layer count stays 3.
    p = _problem(
        ["a", "b", "c", "d"],
        [Below("a", "b", "t"), Below("b", "c", "t"), Differ("d", "b", "t")],
        pins={"j": (pinned_to, "d")},
    )
    result = solve_layering(p)
    assert result.n_layers == 3
    assert result.levels["d"] == expected
    assert result.pin_span_levels == 0
    assert violations(p.constraints, result.levels) == []


def test_outside_is_a_disjunction() -> None:
    # x must clear the stack {a, b}; with x above b it fits in 3 layers, and the solver
    # must not put it between.
    p = _problem(
        ["a", "b", "x"],
        [Below("a", "b", "t"), Outside("x", ("a", "b"), "j", "t"), Below("a", "x", "t")],
    )
    result = solve_layering(p)
    assert result.levels["x"] > result.levels["b"]
    assert violations(p.constraints, result.levels) == []
    # holds() itself can fail: x between a and b.
    assert not Outside("x", ("a", "b"), "j", "t").holds({"a": 1, "x": 2, "b": 3})


def test_no_ordering_is_reported_with_the_conflicting_parts() -> None:
    # Eq. 16 and Eq. 17 contradict: l lies over c's attachment (c below l), l passes over
    # pin j whose stack is {c, m}, and m passes under the hub (m below l) -> l must be
    # below c or above m, c < l; so l > m; but a Below(l, m) from another overlap closes it.
    constraints = [
        Below("c", "l", "l passes over c's attachment"),
        Outside("l", ("c", "m"), "j", "l passes over pin j"),
        Below("l", "m", "m passes over l's attachment"),
        Differ("u", "v", "irrelevant"),
    ]
    p = _problem(["c", "l", "m", "u", "v"], constraints)
    with pytest.raises(NoLayeringError) as info:
        solve_layering(p)
    err = info.value
    assert set(err.parts) == {"c", "l", "m"}  # the irrelevant pair is not blamed
    assert len(err.conflicts) == 3
    assert "c" in str(err) and "pin j" in str(err)
    assert minimal_conflict(p.names, constraints[3:]) == ()


def test_connector_attachment_is_inset_closest_point() -> None:
    square = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
    inside = connector_attachment(square, np.array([20.0, 20.0]), 5.0)
    assert np.allclose(inside, [20.0, 20.0])
    outside = connector_attachment(square, np.array([60.0, 10.0]), 5.0)
    assert np.allclose(outside, [35.0, 10.0], atol=1e-6)
    near_edge = connector_attachment(square, np.array([38.0, 20.0]), 5.0)
    assert np.allclose(near_edge, [35.0, 20.0], atol=1e-6)


@pytest.mark.parametrize("name", ["four_bar", "slider_crank"])
def test_solution_satisfies_every_constraint(name: str) -> None:
    design, linkage = getattr(cases, name)()
    problem = layering_problem(design, linkage, LayeringSettings(hub_radius_mm=11.25))
    assert problem.constraints, "the sweep recorded nothing: it cannot have looked"
    result = solve_layering(problem)
    assert violations(problem.constraints, result.levels) == []
    # Every plate sharing a pin is on its own layer, and each connector is lowest on its pin.
    for pin in problem.pins:
        levels = [result.levels[c] for c in pin.components]
        assert len(set(levels)) == len(levels)
        for c in pin.components:
            if c.startswith("connector:"):
                assert result.levels[c] == min(levels)
    assert is_layerable(design, linkage)


def test_sweep_records_links_that_cross() -> None:
    # The four-bar's crank and rocker sweep past each other's pins; a longer sweep of the
    # slider-crank carries its body's connector over the crank's ground connector.
    design, linkage = cases.four_bar()
    problem = layering_problem(design, linkage)
    kinds = {type(c) for c in problem.constraints}
    assert Below in kinds
    design, linkage = cases.slider_crank(sweep_deg=150.0)
    problem = layering_problem(design, linkage)
    assert any(isinstance(c, Outside) for c in problem.constraints)
    assert not is_layerable(design, linkage)
    with pytest.raises(NoLayeringError) as info:
        solve_layering(problem)
    assert "connector:base@q0" in info.value.parts


def test_coincident_ground_joints_share_a_pin() -> None:
    design, linkage = cases.four_bar()
    xy = linkage.xy.copy()
    xy[linkage.joint_index("r0")] = xy[linkage.joint_index("q0")] + 1e-4
    merged = linkage.with_xy(xy)
    problem = layering_problem(design, merged)
    assert [p.name for p in problem.pins if p.ground] == ["q0+r0"]


def test_the_carriage_keeps_the_guide_above_the_columns_it_passes_over() -> None:
    """The crank's ground pin is held by a connector on a column that rises from the base;
    the carriage slides in the guide (fused to the base) over that column. The guide must
    sit above the connector, and the printed parts then do not meet (fabrication's own 3D
    check)."""
    from linkwright.fabrication.pipeline import check_angles_deg, collisions, plan_assembly
    from linkwright.synthesis.design import FixedBody
    from linkwright.synthesis.geometry import Pose
    from linkwright.synthesis.linkage import slider_crank_linkage
    from linkwright.synthesis.stack import FabParams

    # Crank 20 mm from 40 to 100 deg, coupler 28 mm, the guide 4 mm below the crank's pin,
    # the base's top edge 8 mm below it. (Without the rule, this ordering puts the guide
    # under the pin's connector and the carriage cuts 12.7 mm3 out of the base's column.)
    q0 = np.array([0.0, 0.0])
    p1 = 20.0 * np.array([np.cos(np.radians(40.0)), np.sin(np.radians(40.0))])
    q1 = np.array([p1[0] + np.sqrt(28.0**2 - (p1[1] + 4.0) ** 2), -4.0])
    linkage = slider_crank_linkage(p1, q0, q1, [1.0, 0.0], "block")
    base = FixedBody("base", np.array([[-40.0, -40.0], [90.0, -40.0], [90.0, -8.0], [-40.0, -8.0]]))
    block = np.array([[0.0, 30.0], [30.0, 30.0], [30.0, 45.0], [0.0, 45.0]])
    design, linkage = cases._design(
        "carriage", linkage, [base], {"block": block}, {"block": Pose(0.0, 0.0, 0.0)}, 60.0
    )
    params = FabParams(servo_hub=False).snapped()  # (a hub over q0 leaves no ordering here)
    settings = params.layering_settings()
    problem = layering_problem(design, linkage, settings)
    rule = [
        c
        for c in problem.constraints
        if isinstance(c, Below) and (c.lower, c.upper) == ("connector:base@q0", "guide")
    ]
    assert rule and "carriage" in rule[0].reason
    levels = solve_layering(problem).levels
    assert levels["guide"] > levels["connector:base@q0"]
    assembly, _ = plan_assembly(design, linkage, params)
    hits = collisions(assembly, check_angles_deg(linkage, 9))
    assert [h for h in hits if "carriage" in h[1:3]] == []


def test_a_gap_that_dips_below_the_margin_between_two_samples_is_caught() -> None:
    """A 50 mm link (5 mm half-width) turning about the origin past a disc of 4.8 mm at
    (60, 0): at the samples, 2.5 deg either side, they are 0.48 mm apart (above the
    0.4 mm margin); at 0 deg, between them, 0.2 mm (what verify measures in the continuous
    motion). The same disc 5 mm further is clear there and is not flagged."""
    from linkwright.synthesis.layering import _clearance, _disc, _near

    angles = np.radians([-2.5, 2.5])
    tips = 50.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    link = (np.stack([np.zeros_like(tips), tips], axis=1)[:, None], np.array([5.0]))
    for centre, caught in (((60.0, 0.0), True), ((65.0, 0.0), False)):
        disc = _disc(np.repeat(np.array([centre]), 2, axis=0), 4.8)
        sampled = _clearance(link, disc)
        assert np.all(sampled > 0.4), sampled
        dense = np.radians(np.linspace(-2.5, 2.5, 501))
        ends = 50.0 * np.stack([np.cos(dense), np.sin(dense)], axis=1)
        swept = (np.stack([np.zeros_like(ends), ends], axis=1)[:, None], np.array([5.0]))
        truth = _clearance(swept, _disc(np.repeat(np.array([centre]), 501, axis=0), 4.8))
        assert (truth.min() < 0.4) == caught, truth.min()
        assert bool(np.any(_near(link, disc, 0.4))) == caught


def _numpy_gaps(
    ends_a: np.ndarray, r_a: np.ndarray, ends_b: np.ndarray, r_b: np.ndarray
) -> np.ndarray:
    """The footprints' gaps by whole-array numpy, as the sweep measured them before its
    compiled kernel: the reference that kernel is held to bit for bit."""

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    def point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        (px, py), (ax, ay), (bx, by) = ((e[..., 0], e[..., 1]) for e in (p, a, b))
        abx, aby = bx - ax, by - ay
        n2 = abx * abx + aby * aby
        t = ((px - ax) * abx + (py - ay) * aby) / np.where(n2 > 0.0, n2, 1.0)
        t = np.clip(np.where(n2 > 0.0, t, 0.0), 0.0, 1.0)
        return np.hypot(px - (ax + t * abx), py - (ay + t * aby))

    a1, b1 = ends_a[:, :, None, 0], ends_a[:, :, None, 1]
    a2, b2 = ends_b[:, None, :, 0], ends_b[:, None, :, 1]
    d = np.minimum(
        np.minimum(point_segment(a1, a2, b2), point_segment(b1, a2, b2)),
        np.minimum(point_segment(a2, a1, b1), point_segment(b2, a1, b1)),
    )
    s1 = cross(b2 - a2, a1 - a2) * cross(b2 - a2, b1 - a2)
    s2 = cross(b1 - a1, a2 - a1) * cross(b1 - a1, b2 - a1)
    gap = np.where((s1 < 0.0) & (s2 < 0.0), 0.0, d) - r_a[:, None] - r_b[None, :]
    return np.min(gap.reshape(gap.shape[0], -1), axis=1)


def test_the_compiled_footprint_gaps_are_numpys_bit_for_bit_and_shapelys_to_a_nanometre() -> None:
    """Random capsules, some crossing, some overlapping, some discs (both ends at one point):
    the kernel's gaps equal the whole-array numpy form's bit for bit, and GEOS's distances
    between the segments, less the radii, to a nanometre."""
    from shapely.geometry import LineString

    from linkwright.synthesis.layering import _clearance

    rng = np.random.default_rng(3)
    for sa, sb in ((1, 1), (3, 2), (4, 5)):
        ends_a = rng.uniform(-100.0, 100.0, (200, sa, 2, 2))
        ends_b = rng.uniform(-100.0, 100.0, (200, sb, 2, 2))
        ends_b[::7, :, 1] = ends_b[::7, :, 0]  # discs
        r_a, r_b = rng.uniform(0.0, 8.0, sa), rng.uniform(0.0, 8.0, sb)
        gaps = _clearance((ends_a, r_a), (ends_b, r_b))
        assert np.array_equal(
            gaps.view(np.int64), _numpy_gaps(ends_a, r_a, ends_b, r_b).view(np.int64)
        )
        assert np.any(gaps < 0.0) and np.any(gaps > 0.0)  # overlaps and clear pairs both
        for s in range(0, 200, 9):
            geos = min(
                LineString(ends_a[s, i]).distance(LineString(ends_b[s, j])) - r_a[i] - r_b[j]
                for i in range(sa)
                for j in range(sb)
            )
            assert abs(gaps[s] - geos) < 1e-9, (s, gaps[s], geos)


def _four_bar_gap_mm(sweep_deg: float, crank_deg: float) -> float:
    """How far the four-bar's ground connector at q0 (its arm, from its column to the pin)
    stands from the panel's column at p1 at ``crank_deg``, both a link width across, by
    shapely on our kinematics: the pair of plates that meet first as the crank turns on."""
    import shapely

    from linkwright.synthesis.kinematics import compile_plan, solve

    design, linkage = cases.four_bar(sweep_deg)
    half = 0.5 * LayeringSettings().link_width_mm
    inset = LayeringSettings().connector_inset_mm
    xy = {j.name: j.xy for j in linkage.joints}
    panel = design.moving_body("panel")
    outline = panel.poses[0].apply(panel.polygon)
    column = connector_attachment(outline, xy["p1"], inset)
    arm = shapely.LineString(
        [connector_attachment(design.fixed_bodies[0].polygon, xy["q0"], inset), xy["q0"]]
    )
    conf = solve(compile_plan(linkage), linkage.xy, np.radians([crank_deg]), None)
    moved = conf.joints[0, 0]
    p1, q1 = moved[linkage.joint_index("p1")], moved[linkage.joint_index("q1")]
    turn = np.arctan2(*(q1 - p1)[::-1]) - np.arctan2(*(xy["q1"] - xy["p1"])[::-1])
    c, s = np.cos(turn), np.sin(turn)
    centre = p1 + np.array([[c, -s], [s, c]]) @ (column - xy["p1"])
    return float(arm.distance(shapely.Point(centre))) - 2 * half


def test_plates_that_meet_only_just_past_the_last_pose_get_different_layers() -> None:
    """verify's servo turns the crank past the end poses (it overshoots, it sags under the
    load), and the search's collision sweep checks the motion that far (`END_MARGIN_DEG`):
    so does the depth ordering. The four-bar's last pose is put 0.25 deg short of where the
    panel's column at p1 comes within the printing margin of the ground connector's arm at
    q0, so that the two stay apart between the poses and meet only past the last one. The
    sweep must record that the panel's connector lies below the ground connector (Eq. 16),
    and the solved stack honour it; a sweep that ends at the last pose records nothing of
    the two."""
    from linkwright.synthesis.hold import END_MARGIN_DEG, linkage_end_margin_deg

    margin = LayeringSettings().margin_mm
    lo, hi = 100.0, 120.0  # the gap is above the margin at 190 deg, below it at 210
    assert _four_bar_gap_mm(120.0, 90.0 + lo) > margin > _four_bar_gap_mm(120.0, 90.0 + hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _four_bar_gap_mm(120.0, 90.0 + mid) > margin else (lo, mid)
    sweep = lo - 0.25
    design, linkage = cases.four_bar(sweep)
    assert linkage_end_margin_deg(design, linkage) == END_MARGIN_DEG  # the panel sags less
    assert _four_bar_gap_mm(sweep, 90.0 + sweep) > margin  # clear at the last pose
    assert _four_bar_gap_mm(sweep, 90.0 + sweep + END_MARGIN_DEG) < margin  # not past it

    problem = layering_problem(design, linkage)
    assert problem.crank_deg[-1] == pytest.approx(90.0 + sweep + END_MARGIN_DEG)
    below = [
        c
        for c in problem.constraints
        if isinstance(c, Below) and c.parts == ("connector:panel@p1", "connector:base@q0")
    ]
    assert below and "past the last pose" in below[0].reason
    levels = solve_layering(problem).levels
    assert levels["connector:panel@p1"] < levels["connector:base@q0"]
