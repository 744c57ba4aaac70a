"""Synthesis's verdict on a given linkage (`synthesis.assess`): the bundled examples'
linkages, which synth made, are met where synth met them; a bound raised above a linkage's
worst transmission angle fails it and still sweeps it for collisions; a joint moved so far
that a loop cannot close is an assembly failure that our kinematics confirms."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from linkwright.synthesis.assess import assess, family_of
from linkwright.synthesis.design import load_design
from linkwright.synthesis.errors import LinkageError
from linkwright.synthesis.kinematics import compile_plan, solve
from linkwright.synthesis.linkage import load_linkage
from linkwright.synthesis.motion import simulate_motion
from tests.linkwright.studio import EXAMPLES

# Bundled examples whose linkage.json synth wrote for a design it meets: a four-bar, a
# slider-crank and a Watt-I six-bar.
MET = ["garbage-truck", "bulldozer", "wall-bed"]


@pytest.mark.parametrize("name", MET)
def test_a_linkage_synth_made_meets_its_poses_at_synths_angles(name: str) -> None:
    design = load_design(EXAMPLES / name / "design.json")
    linkage = load_linkage(EXAMPLES / name / "linkage.json")
    verdict = assess(design, linkage)
    assert verdict.failed is None, verdict.checks
    assert set(verdict.checks.values()) == {"ok"}
    assert verdict.matched is not None and verdict.motion is not None
    assert np.allclose(verdict.matched.pose_angles_deg, linkage.pose_angles_deg, atol=1e-6)
    for body, poses in linkage.achieved_poses.items():
        got = verdict.matched.achieved_poses[body]
        assert np.allclose([p.as_array() for p in got], [p.as_array() for p in poses], atol=1e-6)
    # The worst transmission angle is our kinematics' over synth's own motion.
    motion = simulate_motion(design, linkage, design.search.step_deg)
    assert verdict.min_transmission_deg == pytest.approx(float(np.min(motion.transmission_deg)))
    assert verdict.cost is not None and verdict.cost["total"] > 0


def test_a_bound_above_the_worst_transmission_fails_it_and_still_checks_collisions() -> None:
    design = load_design(EXAMPLES / "garbage-truck" / "design.json")
    linkage = load_linkage(EXAMPLES / "garbage-truck" / "linkage.json")
    worst = assess(design, linkage).min_transmission_deg
    assert worst is not None
    strict = replace(design, search=replace(design.search, min_transmission_deg=worst + 1.0))
    verdict = assess(strict, linkage)
    assert verdict.failed == "transmission"
    assert verdict.checks["transmission"] == "failed"
    assert verdict.checks["collision"] == "ok"  # swept on below the bound
    assert verdict.cost is None
    assert verdict.matched is not None  # it still moves through the poses


def test_a_joint_moved_until_a_loop_opens_is_an_assembly_failure() -> None:
    design = load_design(EXAMPLES / "wall-bed" / "design.json")
    linkage = load_linkage(EXAMPLES / "wall-bed" / "linkage.json")
    xy = linkage.xy.copy()
    xy[linkage.joint_index("q0"), 0] += 1000.0
    moved = replace(linkage.with_xy(xy), pose_angles_deg=np.zeros(0), achieved_poses={})
    verdict = assess(design, moved)
    assert verdict.failed == "assembly"
    assert verdict.matched is None and verdict.motion is None
    assert verdict.checks["reach"] == "unchecked"
    # Our kinematics: with the crank's ground pivot a metre away, the crank cannot turn the
    # coupler anywhere off its first angle.
    turns = np.radians(moved.first_crank_angle_deg + np.array([5.0, -5.0]))
    assert not solve(compile_plan(moved), moved.xy, turns).valid.any()


def test_a_linkage_of_another_type_is_named_as_such() -> None:
    truck = load_design(EXAMPLES / "garbage-truck" / "design.json")
    assert family_of(truck, load_linkage(EXAMPLES / "garbage-truck" / "linkage.json")).name == (
        "multibar"
    )
    # The bulldozer's slider-crank carries its own blade, not the truck's container.
    with pytest.raises(LinkageError, match="none of the mechanism types"):
        family_of(truck, load_linkage(EXAMPLES / "bulldozer" / "linkage.json"))
