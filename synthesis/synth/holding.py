"""The search's hold rule: candidates whose servo cannot hold their key poses are rejected,
and the collision sweep past the end poses reaches as far as the servo sags there.

A candidate that survives the collision sweep is weighed (`synthesis.hold`): where the
servo's position loop would stand short of a key pose by more than ``HOLD_TOL`` of the
crank's turn to the nearest other pose, the candidate fails `HOLD`, as verify would fail it.
One that holds its poses but sags farther than `END_MARGIN_DEG` at its first or last pose
is swept again that far past both (`synthesis.hold.end_margin_deg`, which the depth
ordering sweeps too), so that a contact of the linkage at rest, short of or past its end
pose, is the search's to see (the wall bed's seed 2: verify's crank 0.95 deg past its last
pose, where the servo sags 0.94 deg).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from linkwright.synthesis import hold
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.hold import END_MARGIN_DEG, UNWEIGHED
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.problem import Checks, Problem
from linkwright.synthesis.synth.sweep import CONSTRAINTS, collision_batch

# The verdicts of `synthesis.synth.evaluate`: the kernels' constraints, then the hold rule,
# the last a candidate meets.
VERDICTS = (*CONSTRAINTS, "hold")
HOLD = len(CONSTRAINTS)


def candidate_hold(
    problem: Problem, family: Family, xy: FloatArray, phi: FloatArray, angles: FloatArray
) -> hold.Hold:
    """The `Hold` of S candidates of ``family`` (joints ``xy (S, J, 2)``, slider angles
    ``phi (S,)``, pose angles ``angles (S, N)`` [rad]) at their torque raised by
    `UNWEIGHED`."""
    direction = np.stack([np.cos(phi), np.sin(phi)], axis=-1) if family.has_slider else None
    torque = hold.static_torque_nm(
        problem.design, family.template, family.plan, xy, angles, direction
    )
    return hold.held_short(np.degrees(angles), UNWEIGHED * torque, hold.POSITION_GAIN_NM_PER_RAD)


def hold_verdicts(
    problem: Problem,
    family: Family,
    xy: FloatArray,
    phi: FloatArray,
    angles: FloatArray,
    checks: Checks,
) -> tuple[np.ndarray, FloatArray]:
    """For S candidates that passed the collision sweep: ``(S,)`` verdicts (-1, `HOLD`, or
    what their sweep past the end poses by the servo's sag found) and ``(S,)`` the worst
    pose's shortfall as a fraction of its turn (`synthesis.hold.Hold.fraction`)."""
    held = candidate_hold(problem, family, xy, phi, angles)
    verdict = np.where(held.failing.any(axis=-1), HOLD, -1).astype(np.int64)
    past = hold.end_margin_deg(held)
    for i in np.flatnonzero((verdict == -1) & (past > END_MARGIN_DEG)):
        margin = checks._replace(end_margin_rad=math.radians(float(past[i])))
        out = np.full(1, -1, dtype=np.int64)
        collision_batch(
            xy[i : i + 1],
            phi[i : i + 1],
            angles[i : i + 1],
            family.arrays,
            problem.scene,
            margin,
            out,
        )
        verdict[i] = out[0]
    return verdict, held.fraction()


def describe_hold(record: dict[str, Any]) -> str | None:
    """The terminal's line on what the hold rule removed (``synthesis.json``'s ``hold``),
    or None where it removed nothing."""
    held = record["hold"]
    removed = held["elites_rejected"] + held["rejected"] + held["pfo_rejected"]
    if not removed:
        return None
    again = held["searched_again"]
    searched = (
        f"; {' and '.join(again)} searched again with the rule on every candidate, which "
        f"removed {held['rejected']} samples and {held['pfo_rejected']} particle filter "
        "proposals"
        if again
        else ""
    )
    return (
        f"the hold rule removed {held['elites_rejected']} elite linkages{searched}: the "
        f"servo's position loop ({held['gain_Nm_per_rad']:g} N m/rad) would stand short of a "
        f"key pose by more than {100 * held['tolerance']:g}% of the crank's turn to the "
        "nearest other pose, or let the linkage sag into a collision past an end pose"
    )
