"""The crank sweep, motion.json and the animated SVG, on hand-made four-bars."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable

import numpy as np
import pytest

from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import AssemblyError, LinkageError
from linkwright.synthesis.linkage import Linkage, chain_linkage
from linkwright.synthesis.motion import crank_sweep_deg, simulate_motion
from linkwright.synthesis.render import motion_svg

SVG = "{http://www.w3.org/2000/svg}"
Problem = Callable[[list[float]], tuple[Design, Linkage]]


def test_sweep_includes_every_pose_angle_in_order(four_bar_problem: Problem) -> None:
    _, linkage = four_bar_problem([100.0, 171.3])
    sweep = crank_sweep_deg(linkage, 7.0)
    assert sweep[0] == linkage.pose_angles_deg[0] and sweep[-1] == 171.3
    assert np.all(np.diff(sweep) > 0) and np.max(np.diff(sweep)) <= 7.0 + 1e-9
    assert set(linkage.pose_angles_deg) <= set(sweep)


def test_sweep_runs_backwards_when_the_crank_turns_clockwise(four_bar_problem: Problem) -> None:
    _, linkage = four_bar_problem([20.0, -30.0])
    sweep = crank_sweep_deg(linkage, 1.0)
    assert sweep[0] == linkage.pose_angles_deg[0] and sweep[-1] == -30.0
    assert np.all(np.diff(sweep) < 0)


def test_motion_passes_through_the_poses_it_was_built_from(four_bar_problem: Problem) -> None:
    design, linkage = four_bar_problem([100.0, 171.3])
    motion = simulate_motion(design, linkage, 1.0)
    for angle, pose in zip(linkage.pose_angles_deg, design.moving_bodies[0].poses, strict=True):
        a = int(np.flatnonzero(motion.crank_deg == angle)[0])
        np.testing.assert_allclose(motion.bodies[a, 0], pose.as_array(), atol=1e-9)
    record = motion.to_json()
    assert set(record) == {"crank_deg", "joints", "bodies", "transmission_deg"}
    assert len(record["joints"]["q1"]) == motion.crank_deg.size
    assert 0.0 < min(record["transmission_deg"]) <= 90.0


def test_a_sweep_past_the_dead_centre_is_refused_with_the_angle(
    four_bar_problem: Problem,
) -> None:
    # A Grashof double rocker (its coupler is the shortest link) cannot turn fully.
    design, _ = four_bar_problem([100.0, 171.3])
    longer = chain_linkage(
        {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [48.0, 64.0], "q1": [110.0, 90.0]},
        ["plate"],
        [53.13010235415598, 200.0, 400.0],
    )
    with pytest.raises(AssemblyError, match=r"cannot be assembled at crank angle \d+"):
        simulate_motion(design, longer, 1.0)


def test_a_linkage_for_another_design_is_refused(four_bar_problem: Problem) -> None:
    design, _ = four_bar_problem([100.0, 171.3])
    other = chain_linkage(
        {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]},
        ["bed"],
        [53.13010235415598, 100.0, 171.3],
    )
    with pytest.raises(LinkageError, match="'plate' is carried by no link"):
        simulate_motion(design, other, 1.0)


def test_animation_is_svg_with_one_animated_shape_per_part(four_bar_problem: Problem) -> None:
    design, linkage = four_bar_problem([100.0, 171.3])
    motion = simulate_motion(design, linkage, 2.0)
    root = ET.fromstring(motion_svg(design, linkage, motion))
    animations = root.findall(f".//{SVG}animate")
    # One per body and per link (points), two per joint (cx, cy).
    expected = len(motion.body_names) + len(linkage.links) + 2 * len(linkage.joints)
    assert len(animations) == expected
    n_frames = motion.crank_deg.size
    for animation in animations:
        values = animation.get("values", "").split(";")
        assert len(values) == 2 * n_frames - 2  # there and back, ends not repeated
    still = ET.fromstring(motion_svg(design, linkage, motion, frame=3))
    assert not still.findall(f".//{SVG}animate")
