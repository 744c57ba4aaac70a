"""The hold rule: the static torque the search weighs a linkage by, the rule on it, and the
search's use of both (rejecting what the servo cannot hold, sweeping as far as it sags)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely

from linkwright.cli import main
from linkwright.synthesis import hold
from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.fab_params import FabParams
from linkwright.synthesis.hold import END_MARGIN_DEG
from linkwright.synthesis.kinematics import body_poses, compile_plan, solve
from linkwright.synthesis.linkage import Linkage, chain_linkage
from linkwright.synthesis.synth import run
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.holding import VERDICTS, hold_verdicts
from linkwright.synthesis.synth.mechanisms import MECHANISMS
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.run import synthesize
from linkwright.synthesis.synth.sampling import Candidates
from tests.synthesis.test_synth import GRASHOF, SQUARE, _design_from

# A parallelogram four-bar: crank q0-p1 and rocker r0-q1 both 40 mm, the coupler p1-q1 as
# long as the ground (80 mm), so the coupler and its bed translate on a 40 mm circle.
# Drawn at crank 50 deg.
_TIP = 40.0 * np.array([math.cos(math.radians(50.0)), math.sin(math.radians(50.0))])
PARALLELOGRAM = {
    "q0": [0.0, 0.0],
    "r0": [80.0, 0.0],
    "p1": _TIP,
    "q1": _TIP + np.array([80.0, 0.0]),
}
BED = [[-20.0, 0.0], [100.0, 0.0], [100.0, 30.0], [-20.0, 30.0]]


def _parallelogram_design(angles_deg: list[float]) -> tuple[Design, Linkage]:
    linkage = chain_linkage(PARALLELOGRAM, ["bed"], pose_angles_deg=angles_deg)
    plan = compile_plan(linkage)
    conf = solve(plan, linkage.xy, np.radians(angles_deg))
    first = np.array([[*_TIP, 0.0]])
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0, :, 0]
    data = {
        "format": "linkwright/design@1",
        "name": "parallelogram",
        "fixed_bodies": [],
        "moving_bodies": [
            {
                "name": "bed",
                "polygon": BED,
                "poses": [
                    {"x": float(x), "y": float(y), "theta_deg": float(np.degrees(t))}
                    for x, y, t in poses
                ],
                "linkage_region": [[-50, -50], [150, -50], [150, 150], [-50, 150]],
            }
        ],
        "mechanism": "multibar",
    }
    return parse_design(data, "parallelogram"), linkage


def test_a_parallelograms_holding_torque_is_its_translating_weight_times_the_crank() -> None:
    """The coupler of a parallelogram translates with the crank tip, so its bed's and its
    plate's weight act at the crank's radius, and the crank's and the rocker's plates at
    half of it: tau = g r cos(theta) (m_bed + m_coupler + (m_crank + m_rocker) / 2), in
    closed form, against the search's finite differences of the potential."""
    angles = [50.0, 75.0, 120.0]
    design, linkage = _parallelogram_design(angles)
    params = FabParams()
    kg_per_mm3 = hold.PLA_DENSITY_KG_M3 * 1e-9
    m_bed = shapely.area(shapely.polygons(BED)) * params.body_height_mm * kg_per_mm3
    plate = params.link_width_mm * params.link_height_mm * kg_per_mm3  # kg per mm
    m_coupler, m_crank, m_rocker = 80.0 * plate, 40.0 * plate, 40.0 * plate
    r_m = 0.040
    expected = (
        hold.GRAVITY_M_S2
        * r_m
        * np.cos(np.radians(angles))
        * (m_bed + m_coupler + 0.5 * (m_crank + m_rocker))
    )
    held = hold.linkage_hold(design, linkage, hold.POSITION_GAIN_NM_PER_RAD)
    assert held.torque_nm[0] == pytest.approx(expected, rel=1e-6)
    assert held.sag_deg[0] == pytest.approx(
        np.degrees(np.abs(expected) / hold.POSITION_GAIN_NM_PER_RAD), rel=1e-6
    )


def test_the_rule_measures_each_pose_against_the_turn_to_its_nearest_pose() -> None:
    """Pose 2 of 0, 10, 40 deg is judged on its 10 deg to pose 1, not 30 to pose 3; a
    pose with no torque (the linkage not assembled there) never fails."""
    gain = hold.POSITION_GAIN_NM_PER_RAD
    sag_deg = np.array([[0.5, 1.1, 3.9], [0.9, math.nan, 0.0]])
    held = hold.held_short(
        np.array([[0.0, 10.0, 40.0], [0.0, 10.0, 40.0]]), np.radians(sag_deg) * gain, gain
    )
    assert held.turn_deg[0].tolist() == [10.0, 10.0, 30.0]
    assert held.failing.tolist() == [[False, True, True], [False, False, False]]
    assert held.fraction() == pytest.approx([0.13, 0.09])


def test_the_search_rejects_what_its_servo_cannot_hold_and_says_how_many(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A four-bar problem with an exact answer: at the servo's gain the rule removes none
    and the winner holds its poses; with a ten-thousandth of that gain no elite linkage
    holds, the search again with the rule on every candidate finds none either, and the
    search fails naming the rule, its numbers and what to change."""
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(linkage, start + np.array([0.0, 60.0, 120.0]))
    result = synthesize(design, jobs=1)
    held = result.record["hold"]
    assert held["elites_rejected"] == held["rejected"] == result.record["rejected"]["hold"] == 0
    assert held["searched_again"] == []
    assert not hold.linkage_hold(
        design, result.linkage, hold.POSITION_GAIN_NM_PER_RAD
    ).failing.any()

    monkeypatch.setattr(hold, "POSITION_GAIN_NM_PER_RAD", hold.POSITION_GAIN_NM_PER_RAD * 1e-4)
    src = tmp_path / "design.json"
    src.write_text(json.dumps(design.to_json()))
    assert main(["synth", str(src), "-o", str(tmp_path / "out"), "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert "the hold rule removed" in err and "0.00211 N m/rad" in err
    assert "more than 10% of the crank's turn to the nearest other pose" in err
    assert "hold: key poses farther apart along the motion" in err
    with pytest.raises(NoSolutionError, match=r"the closest by \d+%"):
        synthesize(design, jobs=1)


def test_the_collision_sweep_past_the_last_pose_reaches_as_far_as_the_servo_sags() -> None:
    """A fixed pin just past where the four-bar's body ends its motion: 2 deg of crank past
    the last pose, beyond the sweep's `END_MARGIN_DEG`. At the servo's gain the body sags
    far less than that and the candidate is kept; with a gain that leaves it 4 deg short at
    its last pose (with the search's 15% for what it does not weigh, 8% of its 60 deg turn,
    which the rule allows) the sweep reaches the pin."""
    start = chain_linkage(GRASHOF, ["body1"]).first_crank_angle_deg
    angles = start + np.array([0.0, 60.0, 120.0])
    linkage = chain_linkage(GRASHOF, ["body1"], pose_angles_deg=angles)
    last = float(angles[-1])
    design = _design_from(linkage, angles)
    plan = compile_plan(linkage)

    def outline(crank_deg: float) -> np.ndarray:
        conf = solve(plan, linkage.xy, np.radians([crank_deg]))
        pose = body_poses(plan, conf.joints, design.moving_bodies[0].pose_array()[:1], linkage.xy)
        x, y, t = pose[0, 0, 0]
        c, s = math.cos(t), math.sin(t)
        return np.array([[x + c * px - s * py, y + s * px + c * py] for px, py in SQUARE])

    # The corner that leaves the body's outline at the margin farthest behind.
    margin = shapely.polygons(outline(last + END_MARGIN_DEG))
    corners = outline(last + 2.0)
    corner = max(corners, key=lambda p: shapely.distance(margin, shapely.points(p)))
    assert shapely.distance(margin, shapely.points(corner)) > 0.5
    data = design.to_json()
    pin = [
        [corner[0] + dx, corner[1] + dy]
        for dx, dy in ((-0.1, -0.1), (0.1, -0.1), (0.1, 0.1), (-0.1, 0.1))
    ]
    # The ground pivots stand on a base: a fixed body in the scene must carry them.
    base = [[-12.0, -12.0], [112.0, -12.0], [112.0, 12.0], [-12.0, 12.0]]
    data["fixed_bodies"] = [{"name": "base", "polygon": base}, {"name": "pin", "polygon": pin}]
    pinned = parse_design(data, "pinned")

    def verdict() -> str:
        problem = replace(make_problem(pinned), hold_rule=True)
        family = MECHANISMS["chain"].family(problem.body_names)
        cand = Candidates(linkage.xy[None], np.ascontiguousarray(problem.poses[None]), np.zeros(1))
        ev = evaluate(problem, family, cand, problem.checks(pinned.search, pinned.weights), 1)
        return "kept" if ev.valid[0] else VERDICTS[ev.failed[0]]

    assert verdict() == "kept"
    full = hold.linkage_hold(pinned, linkage, hold.POSITION_GAIN_NM_PER_RAD)
    assert full.sag_deg[0, -1] < END_MARGIN_DEG
    gain = abs(full.torque_nm[0, -1]) / math.radians(4.0)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(hold, "POSITION_GAIN_NM_PER_RAD", gain)
        assert verdict() == "collision"


def test_the_search_again_starts_from_the_samples_that_sampling_with_the_rule_keeps() -> None:
    """Where the rule removes the whole elite, the family is searched again with the rule on
    every candidate, from the first search's valid samples with the rule applied to them
    (`run._held_samples`) instead of sampling again. At a gain that removes some samples
    but not all, those are the samples, counts and closest shortfall that sampling with the
    rule on finds: the same joints row for row, the same removals by constraint."""
    linkage = chain_linkage(GRASHOF, ["body1"])
    start = linkage.first_crank_angle_deg
    design = _design_from(
        linkage, start + np.array([0.0, 60.0, 120.0]), search={"samples": 3000, "seed": 4}
    )
    problem = make_problem(design)
    ruled = replace(problem, hold_rule=True)
    family = MECHANISMS["chain"].family(problem.body_names)
    checks = problem.checks(design.search, design.weights)
    first = run._sample(problem, family, 1, None)
    assert first.removed["hold"] == 0 and math.isnan(first.closest_hold)
    # The gain at which the median valid sample's worst pose is held short by the rule's
    # tolerance: about half of them fail.
    s = first.scored
    fraction = hold_verdicts(problem, family, s.cand.xy, s.cand.phi, s.pose_angles_rad, checks)[1]
    assert fraction.size == len(s) > 20
    gain = hold.POSITION_GAIN_NM_PER_RAD * float(np.median(fraction)) / hold.HOLD_TOL
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(hold, "POSITION_GAIN_NM_PER_RAD", gain)
        held = run._held_samples(ruled, family, first, checks)
        again = run._sample(ruled, family, 1, None)
    assert 0 < len(held.scored) < len(s)
    assert held.removed == again.removed and held.removed["hold"] > 0
    assert held.closest_hold == again.closest_hold > hold.HOLD_TOL
    np.testing.assert_array_equal(held.scored.cand.xy, again.scored.cand.xy)
    np.testing.assert_array_equal(held.scored.total, again.scored.total)
