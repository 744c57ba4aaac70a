"""Hand-made mechanisms for the fabrication tests: small, well-conditioned, fabricable.

Each returns a (Design, Linkage) pair whose body poses come from the linkage's own
kinematics, so the two agree exactly.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.design import Design, FixedBody, MovingBody, SearchSettings, Weights
from linkwright.synthesis.geometry import Pose
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage, chain_linkage, slider_crank_linkage


def _circle_intersection(
    a: np.ndarray, ra: float, b: np.ndarray, rb: float, side: float
) -> np.ndarray:
    d = float(np.hypot(*(b - a)))
    along = (ra * ra - rb * rb + d * d) / (2 * d)
    h = math.sqrt(ra * ra - along * along)
    u = (b - a) / d
    return a + along * u + side * h * np.array([-u[1], u[0]])


def _design(
    name: str,
    linkage: Linkage,
    fixed: list[FixedBody],
    bodies: dict[str, np.ndarray],
    first_poses: dict[str, Pose],
    sweep_deg: float,
) -> tuple[Design, Linkage]:
    """Poses at the start and end of the sweep, from the kinematics; the design around them."""
    a0 = linkage.first_crank_angle_deg
    angles = np.array([a0, a0 + sweep_deg])
    plan = compile_plan(linkage)
    conf = solve(plan, linkage.xy, np.radians(angles), slider_direction(linkage))
    assert conf.valid.all()
    first = np.stack([first_poses[b].as_array() for b in plan.bodies])
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0]
    moving = []
    achieved = {}
    for k, b in enumerate(plan.bodies):
        pose_list = tuple(Pose.from_array(poses[i, k]) for i in range(len(angles)))
        achieved[b] = pose_list
        region = np.array([[-500.0, -500.0], [500.0, -500.0], [500.0, 500.0], [-500.0, 500.0]])
        moving.append(MovingBody(b, bodies[b], pose_list, region))
    design = Design(
        name, "mm", tuple(fixed), tuple(moving), (), linkage.mechanism, Weights(), SearchSettings()
    )
    linked = Linkage(
        linkage.mechanism,
        linkage.joints,
        linkage.links,
        linkage.crank,
        linkage.slider,
        angles,
        achieved,
    )
    linked.validate("case")
    return design, linked


def four_bar(sweep_deg: float = 120.0) -> tuple[Design, Linkage]:
    """A crank-rocker (crank 22, coupler 70, rocker 50, ground 60 mm) lifting a panel, its
    crank from 90 deg to 90 + ``sweep_deg``."""
    q0, r0 = np.array([0.0, 0.0]), np.array([60.0, 0.0])
    p1 = q0 + 22.0 * np.array([0.0, 1.0])
    q1 = _circle_intersection(p1, 70.0, r0, 50.0, -1.0)
    linkage = chain_linkage({"q0": q0, "r0": r0, "p1": p1, "q1": q1}, ["panel"])
    base = FixedBody(
        "base", np.array([[-30.0, -90.0], [90.0, -90.0], [90.0, -60.0], [-30.0, -60.0]])
    )
    panel = np.array([[0.0, 14.0], [60.0, 14.0], [60.0, 40.0], [0.0, 40.0]])
    angle = math.atan2(q1[1] - p1[1], q1[0] - p1[0])
    return _design(
        "four-bar",
        linkage,
        [base],
        {"panel": panel},
        {"panel": Pose(float(p1[0]), float(p1[1]), angle)},
        sweep_deg,
    )


def slider_crank(sweep_deg: float = 80.0) -> tuple[Design, Linkage]:
    """An offset slider-crank (crank 20, coupler 75 mm) pushing a block along a base."""
    q0 = np.array([0.0, 0.0])
    p1 = np.array([0.0, 20.0])
    x = math.sqrt(75.0**2 - (20.0 + 8.0) ** 2)
    q1 = np.array([x, -8.0])
    linkage = slider_crank_linkage(p1, q0, q1, [1.0, 0.0], "block")
    base = FixedBody(
        "base", np.array([[-30.0, -60.0], [130.0, -60.0], [130.0, -40.0], [-30.0, -40.0]])
    )
    block = np.array([[10.0, 12.0], [50.0, 12.0], [50.0, 36.0], [10.0, 36.0]])
    angle = math.atan2(q1[1] - p1[1], q1[0] - p1[0])
    return _design(
        "slider-crank",
        linkage,
        [base],
        {"block": block},
        {"block": Pose(float(p1[0]), float(p1[1]), angle)},
        sweep_deg,
    )
