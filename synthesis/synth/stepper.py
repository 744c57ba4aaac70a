"""Compiled kinematics of one candidate at one crank angle: the plan of
`synthesis.kinematics` (crank, rigid placement, circle-circle dyad, circle-line slider),
step for step, with the same branch rule; `synthesis.kinematics` stays the reference the
tests hold this to.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.jit import jit, leaf

CRANK, RIGID, DYAD, SLIDER = 0, 1, 2, 3
N_CONSTS = 6  # per-step constants from the first pose


@jit
def prepare(steps: np.ndarray, xy0: FloatArray, ux: float, uy: float) -> FloatArray:
    """``(S, N_CONSTS)`` per-step constants of one candidate: link lengths and branch signs
    at the first pose ``xy0 (J, 2)``; (ux, uy) the slider guide's direction."""
    out = np.empty((steps.shape[0], N_CONSTS))
    prepare_into(steps, xy0, ux, uy, out)
    return out


@leaf
def prepare_into(steps: np.ndarray, xy0: FloatArray, ux: float, uy: float, out: FloatArray) -> None:
    """`prepare` into ``out (>= S, N_CONSTS)``, for a kernel that allocates nothing."""
    for k in range(steps.shape[0]):
        for c in range(N_CONSTS):
            out[k, c] = 0.0
        kind, j, a, b = steps[k, 0], steps[k, 1], steps[k, 2], steps[k, 3]
        jx, jy = xy0[j, 0] - xy0[a, 0], xy0[j, 1] - xy0[a, 1]
        if kind == CRANK:
            out[k, 0] = math.sqrt(jx * jx + jy * jy)
        elif kind == RIGID:
            vx, vy = xy0[b, 0] - xy0[a, 0], xy0[b, 1] - xy0[a, 1]
            out[k, 0], out[k, 1], out[k, 2] = vx, vy, vx * vx + vy * vy
            out[k, 3], out[k, 4] = jx, jy
        elif kind == DYAD:
            bx, by = xy0[j, 0] - xy0[b, 0], xy0[j, 1] - xy0[b, 1]
            out[k, 0] = jx * jx + jy * jy
            out[k, 1] = bx * bx + by * by
            ex, ey = xy0[b, 0] - xy0[a, 0], xy0[b, 1] - xy0[a, 1]
            out[k, 2] = 1.0 if ex * jy - ey * jx >= 0.0 else -1.0
        else:  # the guide passes through j's first position, along (ux, uy)
            out[k, 0], out[k, 1] = xy0[j, 0], xy0[j, 1]
            out[k, 2] = jx * jx + jy * jy
            t_a0 = -jx * ux - jy * uy  # a's foot on the line, from j
            out[k, 3] = 1.0 if t_a0 <= 0.0 else -1.0
            out[k, 4], out[k, 5] = ux, uy


@leaf
def place(
    steps: np.ndarray, consts: FloatArray, theta: float, joints: FloatArray, transmission: bool
) -> tuple[bool, float]:
    """Put every solved joint of ``joints (J, 2)`` at crank angle ``theta`` [rad].

    Ground joints are left as they are (the caller fills them once). Returns whether every
    loop closes and, with ``transmission``, the worst transmission angle [rad] (the least
    distance of a loop's angle from a dead centre, pi/2 at best; pi/2 without).
    """
    worst = 0.5 * math.pi
    for k in range(steps.shape[0]):
        kind, j, a, b = steps[k, 0], steps[k, 1], steps[k, 2], steps[k, 3]
        if kind == CRANK:
            joints[j, 0] = joints[a, 0] + consts[k, 0] * math.cos(theta)
            joints[j, 1] = joints[a, 1] + consts[k, 0] * math.sin(theta)
        elif kind == RIGID:
            vx, vy = joints[b, 0] - joints[a, 0], joints[b, 1] - joints[a, 1]
            n2 = consts[k, 2]
            c = (consts[k, 0] * vx + consts[k, 1] * vy) / n2
            s = (consts[k, 0] * vy - consts[k, 1] * vx) / n2
            wx, wy = consts[k, 3], consts[k, 4]
            joints[j, 0] = joints[a, 0] + c * wx - s * wy
            joints[j, 1] = joints[a, 1] + s * wx + c * wy
        elif kind == DYAD:
            ra2, rb2 = consts[k, 0], consts[k, 1]
            dx, dy = joints[b, 0] - joints[a, 0], joints[b, 1] - joints[a, 1]
            d2 = dx * dx + dy * dy
            if not d2 > 0.0:
                return False, 0.0
            along = 0.5 * (ra2 - rb2) / d2 + 0.5
            h2 = ra2 / d2 - along * along
            if h2 < 0.0:
                return False, 0.0
            h = math.sqrt(h2) * consts[k, 2]
            joints[j, 0] = joints[a, 0] + along * dx - h * dy
            joints[j, 1] = joints[a, 1] + along * dy + h * dx
            if transmission:
                cos_mu = (ra2 + rb2 - d2) * 0.5 / math.sqrt(ra2 * rb2)
                mu = math.acos(min(1.0, max(-1.0, cos_mu)))
                worst = min(worst, mu, math.pi - mu)
        else:
            ox, oy, ra2 = consts[k, 0], consts[k, 1], consts[k, 2]
            ux, uy = consts[k, 4], consts[k, 5]
            px, py = joints[a, 0] - ox, joints[a, 1] - oy
            w = ux * py - uy * px  # signed distance of a from the guide
            h2 = ra2 - w * w
            if h2 < 0.0:
                return False, 0.0
            t = px * ux + py * uy + consts[k, 3] * math.sqrt(h2)
            joints[j, 0] = ox + t * ux
            joints[j, 1] = oy + t * uy
            if transmission:
                mu = math.acos(min(1.0, max(-1.0, w / math.sqrt(ra2))))
                worst = min(worst, mu, math.pi - mu)
    return True, worst


@leaf
def body_rotation(joints: FloatArray, xy0: FloatArray, i0: int, i1: int) -> tuple[float, float]:
    """cos and sin of the turn of the link through joints i0, i1 since the first pose."""
    ux, uy = xy0[i1, 0] - xy0[i0, 0], xy0[i1, 1] - xy0[i0, 1]
    vx, vy = joints[i1, 0] - joints[i0, 0], joints[i1, 1] - joints[i0, 1]
    norm = math.sqrt((ux * ux + uy * uy) * (vx * vx + vy * vy))
    return (ux * vx + uy * vy) / norm, (ux * vy - uy * vx) / norm


@leaf
def body_poses(
    joints: FloatArray, xy0: FloatArray, body_ref: np.ndarray, first: FloatArray, out: FloatArray
) -> None:
    """Each body's pose ``out (K, 4)`` as (x, y, cos, sin) [mm]: carried by its link from its
    first pose ``first (K, 3)``; the angle is first[k, 2] + atan2(sin, cos)."""
    for k in range(body_ref.shape[0]):
        i0, i1 = body_ref[k, 0], body_ref[k, 1]
        c, s = body_rotation(joints, xy0, i0, i1)
        rx, ry = first[k, 0] - xy0[i0, 0], first[k, 1] - xy0[i0, 1]
        out[k, 0] = joints[i0, 0] + c * rx - s * ry
        out[k, 1] = joints[i0, 1] + s * rx + c * ry
        cf, sf = math.cos(first[k, 2]), math.sin(first[k, 2])
        out[k, 2] = c * cf - s * sf
        out[k, 3] = s * cf + c * sf
