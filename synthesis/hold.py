"""Whether the crank's servo can hold a linkage at its key poses, from our kinematics alone.

A Dynamixel's position loop has no integral term: at rest it stands short of its goal by the
load's static torque over its position gain. A key pose is held where that shortfall is at
most `HOLD_TOL` of the crank's turn to the nearest other pose (`held_short`); verify judges
the simulated model by that rule, and the search rejects the candidates that break it
(`synthesis.synth.evaluate`).

The search has no printed parts to weigh, so `static_torque_nm` weighs what synthesis knows:
each moving body as a prism of its outline (`FabParams.body_height_mm` thick) and each link as
plates `FabParams.link_width_mm` wide and `FabParams.link_height_mm` thick, one from its first
joint to each other joint, all of PLA, in the plane's gravity (verify's default, without
payloads). The torque is gravity's potential V(theta) differenced along the crank, tau =
dV/dtheta (virtual work: the loop forces do no work along the motion). Pins, caps, columns and
the servo hub are left out; `tests/synthesis/test_hold.py` bounds what that leaves out against
verify's figure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from linkwright.synthesis.design import Design
from linkwright.synthesis.fab_params import FabParams
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.hold_rule import GRAVITY_M_S2 as GRAVITY_M_S2
from linkwright.synthesis.hold_rule import HOLD_TOL as HOLD_TOL
from linkwright.synthesis.hold_rule import PLA_DENSITY_KG_M3 as PLA_DENSITY_KG_M3
from linkwright.synthesis.hold_rule import POSITION_GAIN_NM_PER_RAD as POSITION_GAIN_NM_PER_RAD
from linkwright.synthesis.kinematics import (
    Configuration,
    KinematicPlan,
    compile_plan,
    slider_direction,
    solve,
)
from linkwright.synthesis.linkage import Linkage

# The search weighs no pins, caps, columns or servo hub: its torque was up to 13% under verify's
# on the winners of the multi-body design files (benchmarks/RESULTS.md), so it holds a
# candidate to its own torque raised by this factor.
UNWEIGHED = 1.15
# The motion is checked for collisions this far past the first and the last pose angle, by
# the search's collision sweep and by the depth ordering (`end_margin_deg`): a servo holds an
# end pose against the load with a proportional error and overshoots it (verify saw 0.11 deg
# on the wall bed), and a body that ends its motion just clear of the floor must not then
# reach it.
END_MARGIN_DEG = 0.5
# Finite-difference step on the crank for dV/dtheta [rad].
_FD_RAD = 1e-4
_KG_PER_MM3 = PLA_DENSITY_KG_M3 * 1e-9


@dataclass(frozen=True)
class Hold:
    """How far short of each key pose the servo holds the crank, for S linkages.

    torque_nm: the static torque at each pose angle ``(S, N)`` (NaN where a linkage cannot
    be assembled); sag_deg: that over the position gain; turn_deg: the crank's turn to the
    nearest other pose; failing: ``(S, N) bool``, the poses held short by more than
    `HOLD_TOL` of that turn (never where the torque is NaN).
    """

    torque_nm: FloatArray
    sag_deg: FloatArray
    turn_deg: FloatArray
    failing: np.ndarray

    def fraction(self) -> FloatArray:
        """``(S,)``: the worst pose's shortfall as a fraction of its turn (NaN: no torque)."""
        ratio = self.sag_deg / self.turn_deg
        finite = np.isfinite(ratio)
        return np.where(finite.any(axis=-1), np.max(np.where(finite, ratio, 0.0), axis=-1), np.nan)


def held_short(pose_angles_deg: FloatArray, torque_nm: FloatArray, gain_nm_per_rad: float) -> Hold:
    """The `Hold` of S linkages whose static torques at their pose angles ``(S, N)`` are
    ``torque_nm (S, N)``: one rule for verify's simulated torques and the search's own."""
    angles = np.atleast_2d(np.asarray(pose_angles_deg, dtype=np.float64))
    torque = np.atleast_2d(np.asarray(torque_nm, dtype=np.float64))
    sag_deg = np.degrees(np.abs(torque) / gain_nm_per_rad)
    steps = np.abs(np.diff(angles, axis=-1))
    far = np.full((angles.shape[0], 1), np.inf)
    turn_deg = np.minimum(np.concatenate([steps, far], -1), np.concatenate([far, steps], -1))
    with np.errstate(invalid="ignore"):
        failing = sag_deg > HOLD_TOL * turn_deg
    return Hold(torque, sag_deg, turn_deg, failing)


def static_torque_nm(
    design: Design,
    template: Linkage,
    plan: KinematicPlan,
    xy: FloatArray,
    crank_rad: FloatArray,
    direction: FloatArray | None,
) -> FloatArray:
    """``(S, A)``: the crank torque [N m] that holds each of S linkages at rest at its crank
    angles ``crank_rad (S, A)`` against the gravity of its bodies and links (module
    docstring). template: the linkages' topology (its links and ground joints); xy ``(S, J,
    2)``: their joints at the first pose [mm]; direction ``(S, 2)``: slider guides, or None."""
    crank = np.asarray(crank_rad, dtype=np.float64)
    parts = _weighed_parts(design, template, xy)
    low, high = (
        _potential_j(parts, solve(plan, xy, crank + dh, direction)) for dh in (-_FD_RAD, _FD_RAD)
    )
    return (high - low) / (2 * _FD_RAD)


def linkage_hold(
    design: Design, linkage: Linkage, gain_nm_per_rad: float, raised_by: float = 1.0
) -> Hold:
    """The `Hold` (S = 1) of ``linkage`` at its pose angles, by `static_torque_nm` raised by
    ``raised_by`` (`UNWEIGHED`: as the search holds it)."""
    angles = np.asarray(linkage.pose_angles_deg, dtype=np.float64)[None]
    direction = slider_direction(linkage)
    torque = static_torque_nm(
        design, linkage, compile_plan(linkage), linkage.xy[None], np.radians(angles), direction
    )
    return held_short(angles, raised_by * torque, gain_nm_per_rad)


def end_margin_deg(held: Hold) -> FloatArray:
    """``(S,)``: how far past its first and its last pose angle [deg] the motion of each of
    S linkages is checked for collisions, the search's sweep and the depth ordering's alike:
    `END_MARGIN_DEG`, or the servo's sag at either end pose (``held.sag_deg``, at the
    search's raised torque) where that is farther. The servo sags toward one side, which
    the sign of the torque gives, but by the overshoot's margin either way; both sides get
    the larger, as the search sweeps them."""
    sag = held.sag_deg
    return np.fmax(END_MARGIN_DEG, np.fmax(sag[:, 0], sag[:, -1]))


def linkage_end_margin_deg(design: Design, linkage: Linkage) -> float:
    """`end_margin_deg` of ``linkage`` as the search reckons it: its torque raised by
    `UNWEIGHED`, at the servo's position gain. 0 for a linkage without two pose angles,
    whose sweep is a whole turn."""
    if linkage.pose_angles_deg.size < 2:
        return 0.0
    held = linkage_hold(design, linkage, POSITION_GAIN_NM_PER_RAD, UNWEIGHED)
    return float(end_margin_deg(held)[0])


@dataclass(frozen=True)
class _Plate:
    """A link's plate between joints ``i0`` and ``i1``, ``kg (S,)`` for S linkages."""

    i0: int
    i1: int
    kg: FloatArray


@dataclass(frozen=True)
class _Body:
    """A moving body of ``kg`` that moves rigidly with the link on joints ``i0`` and ``i1``:
    its centre at ``rel (S, 2)`` from joint i0, and the direction [rad] ``(S,)`` from i0 to
    i1, at the first pose."""

    i0: int
    i1: int
    kg: float
    rel: FloatArray
    first_rad: FloatArray


def _weighed_parts(design: Design, template: Linkage, xy: FloatArray) -> list[_Plate | _Body]:
    """What `_potential_j` weighs of S linkages ``xy (S, J, 2)`` of ``template``'s topology
    (module docstring), link by link: weighed once for both of `static_torque_nm`'s
    configurations."""
    params = FabParams()
    index = {name: i for i, name in enumerate(template.joint_names)}
    grounded = {j.name for j in template.joints if j.ground}
    bodies = {b.name: b for b in design.moving_bodies}
    plate_kg_per_mm = params.link_width_mm * params.link_height_mm * _KG_PER_MM3
    parts: list[_Plate | _Body] = []
    for link in template.links:
        i0 = index[link.joints[0]]
        for other in link.joints[1:]:
            if link.joints[0] in grounded and other in grounded:
                continue
            i1 = index[other]
            length = np.hypot(*(xy[:, i1] - xy[:, i0]).T)  # (S,)
            parts.append(_Plate(i0, i1, plate_kg_per_mm * length))
        if link.body is None:
            continue
        moving = bodies[link.body]
        outline = shapely.polygons(moving.poses[0].apply(moving.polygon))
        mass = float(shapely.area(outline)) * params.body_height_mm * _KG_PER_MM3
        centre = shapely.get_coordinates(shapely.centroid(outline))[0]
        j1 = index[link.joints[1]]
        v0 = xy[:, j1] - xy[:, i0]  # (S, 2)
        parts.append(_Body(i0, j1, mass, centre - xy[:, i0], np.arctan2(v0[:, 1], v0[:, 0])))
    return parts


def _potential_j(parts: list[_Plate | _Body], conf: Configuration) -> FloatArray:
    """``(S, A)``: gravity's potential [J] of the weighed ``parts`` of S linkages in the
    configurations ``conf`` (NaN where a linkage cannot be assembled)."""
    joints = conf.joints  # (S, A, J, 2)
    moment = np.zeros(joints.shape[:2])  # the sum of mass [kg] x height [mm]
    for part in parts:
        if isinstance(part, _Plate):
            moment += part.kg[:, None] * 0.5 * (joints[..., part.i0, 1] + joints[..., part.i1, 1])
            continue
        # The body's centre moves rigidly with its link, placed by the link's first two joints.
        v = joints[..., part.i1, :] - joints[..., part.i0, :]  # (S, A, 2)
        turn = np.arctan2(v[..., 1], v[..., 0]) - part.first_rad[:, None]
        rel_x, rel_y = part.rel[:, None, 0], part.rel[:, None, 1]
        y = joints[..., part.i0, 1] + np.sin(turn) * rel_x + np.cos(turn) * rel_y
        moment += part.kg * y
    potential = GRAVITY_M_S2 * moment * 1e-3
    return np.where(conf.valid, potential, np.nan)
