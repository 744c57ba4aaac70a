"""Known linkages and designs for the sim tests: a Grashof four-bar, a slider-crank, a
Watt-I six-bar."""

from __future__ import annotations

from typing import Any

import numpy as np

from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.geometry import Pose
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage, chain_linkage, slider_crank_linkage

# A Grashof crank-rocker (crank 30, coupler 76.2, rocker 60.8, ground 80 mm): the crank
# turns all the way round, so any sweep is reachable.
FOURBAR_XY = {"q0": [0.0, 0.0], "r0": [80.0, 0.0], "p1": [0.0, 30.0], "q1": [70.0, 60.0]}
BED = [[0.0, 0.0], [60.0, 0.0], [60.0, 20.0], [20.0, 20.0], [20.0, 50.0], [0.0, 50.0]]  # an L
BED_POSE = Pose(10.0, 60.0, 0.0)
FLOOR = [[-60.0, -80.0], [160.0, -80.0], [160.0, -60.0], [-60.0, -60.0]]


def square(centre: Any, half_mm: float) -> list[list[float]]:
    x, y = float(centre[0]), float(centre[1])
    h = half_mm
    return [[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]


def design_for(
    linkage: Linkage, body: str, polygon: Any, first: Pose, fixed: dict[str, Any] | None = None
) -> Design:
    """A design whose body sits on ``linkage`` at ``first`` and follows it to the last angle."""
    plan = compile_plan(linkage)
    angles = np.radians(linkage.pose_angles_deg)
    conf = solve(plan, linkage.xy, angles, slider_direction(linkage))
    poses = body_poses(plan, conf.joints, first.as_array()[None], linkage.xy)[0, :, 0]
    data = {
        "format": "linkwright/design@1",
        "name": "test",
        "units": "mm",
        "fixed_bodies": [{"name": n, "polygon": p} for n, p in (fixed or {}).items()],
        "moving_bodies": [
            {
                "name": body,
                "polygon": polygon,
                "poses": [
                    {"x": float(x), "y": float(y), "theta_deg": float(np.degrees(t))}
                    for x, y, t in poses
                ],
                "linkage_region": [[-500, -500], [500, -500], [500, 500], [-500, 500]],
            }
        ],
        "mechanism": linkage.mechanism,
    }
    return parse_design(data, "test-design")


def fourbar(pose_angles_deg: tuple[float, ...] = (90.0, 150.0)) -> Linkage:
    return chain_linkage(FOURBAR_XY, ["bed"], pose_angles_deg=list(pose_angles_deg))


def slider_crank(pose_angles_deg: tuple[float, ...] = (90.0, 200.0)) -> Linkage:
    # Crank 30 mm about q0; the coupler p1-q1 carries the block; q1 slides along x.
    return slider_crank_linkage(
        p1=[0.0, 30.0],
        q0=[0.0, 0.0],
        q1=[85.0, -10.0],
        direction=[1.0, 0.0],
        body_name="block",
        pose_angles_deg=list(pose_angles_deg),
    )


def fourbar_design(linkage: Linkage, fixed: dict[str, Any] | None = None) -> Design:
    return design_for(linkage, "bed", BED, BED_POSE, {"floor": FLOOR, **(fixed or {})})


def slider_design(linkage: Linkage) -> Design:
    block = [[0, 0], [40, 0], [40, 15], [0, 15]]
    return design_for(linkage, "block", block, Pose(20.0, 20.0, 0.2), {"floor": FLOOR})


# A Watt-I six-bar (bodies "top" and "tail") that moves freely over 70 deg of crank: body1
# is p1-q1-r1; rocker1 (r0, q1, p2) is the ternary that joins it to body2 (p2-q2).
SIXBAR_XY = {
    "q0": [60.766, 106.623],
    "r0": [14.821, 69.064],
    "p1": [89.137, 89.049],
    "q1": [38.657, 8.571],
    "r1": [115.927, 111.269],
    "p2": [39.597, 101.923],
    "q2": [19.404, 35.491],
}


def sixbar() -> Linkage:
    q0, p1 = SIXBAR_XY["q0"], SIXBAR_XY["p1"]
    start = float(np.degrees(np.arctan2(p1[1] - q0[1], p1[0] - q0[0])))
    return chain_linkage(SIXBAR_XY, ["top", "tail"], pose_angles_deg=[start, start + 70.0])


def sixbar_design(
    linkage: Linkage,
    shared: list[Any],
    own: dict[str, list[Any]] | None = None,
    polygons: dict[str, Any] | None = None,
) -> Design:
    """10 mm squares on each body's joints (or ``polygons``, in the body's frame there),
    through the linkage's poses; ``shared`` avoid regions, and each body's ``own``."""
    plan = compile_plan(linkage)
    conf = solve(plan, linkage.xy, np.radians(linkage.pose_angles_deg))
    links = linkage.body_links()
    names = list(plan.bodies)
    index = {n: i for i, n in enumerate(linkage.joint_names)}
    first = np.array(
        [[*linkage.xy[[index[j] for j in links[b].joints]].mean(axis=0), 0.0] for b in names]
    )
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0]
    bodies = []
    for k, name in enumerate(names):
        bodies.append(
            {
                "name": name,
                "polygon": (polygons or {}).get(name, square((0.0, 0.0), 5.0)),
                "poses": [
                    {"x": float(p[0]), "y": float(p[1]), "theta_deg": float(np.degrees(p[2]))}
                    for p in poses[:, k]
                ],
                "linkage_region": [[-500, -500], [500, -500], [500, 500], [-500, 500]],
                "avoid_regions": (own or {}).get(name, []),
            }
        )
    data = {
        "format": "linkwright/design@1",
        "name": "sixbar",
        "units": "mm",
        "fixed_bodies": [],
        "moving_bodies": bodies,
        "avoid_regions": shared,
        "mechanism": "multibar",
    }
    return parse_design(data, "sixbar")
