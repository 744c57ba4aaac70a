"""The RRRP slider-crank of the multi-pose paper's Sec. 4.3: crank q0-p1, the body on the
coupler p1-q1, q1 sliding on a ground guide; its topology and defect test (Eq. 7, 9).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from linkwright.synthesis.geometry import FloatArray, Pose
from linkwright.synthesis.linkage import Linkage, slider_crank_linkage
from linkwright.synthesis.synth.jit import leaf
from linkwright.synthesis.synth.mechanisms.base import DEFECT_SLIDER_CRANK, Family, Mechanism


def _template(body_names: Sequence[str]) -> Linkage:
    (body,) = body_names
    return slider_crank_linkage([100.0, 0.0], [0.0, 0.0], [200.0, 50.0], [1.0, 0.0], body)


def _body_of(joint: str) -> int:
    return -1 if joint == "q0" else 0


def _loops(body_names: Sequence[str]) -> list[tuple[str, ...]]:
    del body_names
    return [("q0", "p1", "q1", "q1")]  # the crank, the coupler and the sliding joint


def _build(
    family: Family,
    xy: FloatArray,
    phi_rad: float,
    stroke_mm: tuple[float, float],
    pose_angles_deg: FloatArray,
    achieved: dict[str, tuple[Pose, ...]],
) -> Linkage:
    index = {n: i for i, n in enumerate(family.joint_names)}
    (body,) = [link.body for link in family.template.links if link.body is not None]
    direction = np.array([np.cos(phi_rad), np.sin(phi_rad)])
    return slider_crank_linkage(
        xy[index["p1"]],
        xy[index["q0"]],
        xy[index["q1"]],
        direction,
        body,
        stroke_mm,
        pose_angles_deg,
        achieved,
    )


SLIDER_CRANK = Mechanism(
    name="slider_crank",
    topology="slider-crank",
    seed_code=1,
    max_bodies=1,
    template=_template,
    body_of=_body_of,
    loops=_loops,
    defect_kind=DEFECT_SLIDER_CRANK,
    build=_build,
    line_joint="q1",
)


@leaf
def slider_crank_defect(carried: FloatArray, loops: np.ndarray, ux: float, uy: float) -> int:
    """0, or 1 for a circuit defect, 2 for a branch defect; carried ``(N, J, 2)``, the guide
    direction (ux, uy).

    Eq. 7 (Grashof) and Eq. 9 (a crank that turns fully) with L the offset of the crank's
    pivot from the guide; the sign watched is the coupler's component along the guide,
    which vanishes at a dead centre.
    """
    q0, p1, q1 = loops[0, 0], loops[0, 1], loops[0, 2]
    crank = np.hypot(carried[0, p1, 0] - carried[0, q0, 0], carried[0, p1, 1] - carried[0, q0, 1])
    coupler = np.hypot(carried[0, q1, 0] - carried[0, p1, 0], carried[0, q1, 1] - carried[0, p1, 1])
    wx, wy = carried[0, q1, 0] - carried[0, q0, 0], carried[0, q1, 1] - carried[0, q0, 1]
    offset = abs(wx * uy - wy * ux)
    grashof = min(crank, coupler) + offset <= max(crank, coupler)
    rotatable = grashof and crank < coupler - offset
    first = 0.0
    flips = False
    for n in range(carried.shape[0]):
        along = (carried[n, q1, 0] - carried[n, p1, 0]) * ux + (
            carried[n, q1, 1] - carried[n, p1, 1]
        ) * uy
        if n == 0:
            first = along
            flips = first == 0.0
        elif along * first <= 0.0:
            flips = True
    if grashof and flips:
        return 1
    if not grashof and not rotatable and flips:
        return 2
    return 0
