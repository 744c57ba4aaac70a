"""The checks at the key poses alone, before any sweep (the multi-pose paper, Sec. 5.1-5.3):
joints carried to the poses, the crank's order over them, and each mechanism type's circuit
and branch test; compiled, shared by the fit (which redraws a piece that fails them) and the
kinematic pass.
"""

from __future__ import annotations

import math

import numpy as np

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.jit import leaf
from linkwright.synthesis.synth.mechanisms.base import DEFECT_CHAIN, FamilyArrays
from linkwright.synthesis.synth.mechanisms.chain import chain_defect
from linkwright.synthesis.synth.mechanisms.slider_crank import slider_crank_defect

NONE, CIRCUIT, BRANCH = 0, 1, 2


@leaf
def carry(xy: FloatArray, poses: FloatArray, joint_body: np.ndarray, out: FloatArray) -> None:
    """Joints ``xy (J, 2)`` carried by their bodies to every pose of ``poses (K, N, 3)``:
    ``out (N, J, 2)``; a joint of body k goes to T_k^i (T_k^1)^-1 xy (Eq. 3's map)."""
    for n in range(poses.shape[1]):
        for j in range(xy.shape[0]):
            b = joint_body[j]
            if b < 0:
                out[n, j, 0], out[n, j, 1] = xy[j, 0], xy[j, 1]
                continue
            x1, y1, t1 = poses[b, 0, 0], poses[b, 0, 1], poses[b, 0, 2]
            c, s = math.cos(poses[b, n, 2] - t1), math.sin(poses[b, n, 2] - t1)
            px, py = xy[j, 0] - x1, xy[j, 1] - y1
            out[n, j, 0] = poses[b, n, 0] + c * px - s * py
            out[n, j, 1] = poses[b, n, 1] + s * px + c * py


@leaf
def pose_angles(carried: FloatArray, crank: np.ndarray, out: FloatArray) -> None:
    """Unwrapped crank angles ``out (N,)`` at the carried poses: the shorter way round from
    one pose to the next (the crank turns less than half a turn between key poses)."""
    g, t = crank[0], crank[1]
    prev = 0.0
    for n in range(carried.shape[0]):
        a = math.atan2(carried[n, t, 1] - carried[n, g, 1], carried[n, t, 0] - carried[n, g, 0])
        if n > 0:
            a = prev + (a - prev + math.pi) % (2.0 * math.pi) - math.pi
        out[n] = a
        prev = a


@leaf
def order_ok(angles: FloatArray, min_step: float) -> bool:
    """Sec. 5.1: the crank angles at the poses strictly monotonic, steps above min_step."""
    up = down = True
    for n in range(1, angles.size):
        step = angles[n] - angles[n - 1]
        up = up and step > min_step
        down = down and step < -min_step
    return up or down


@leaf
def loop_defect(
    carried: FloatArray, fam: FamilyArrays, loop_lo: int, loop_hi: int, ux: float, uy: float
) -> int:
    """`NONE`, `CIRCUIT` or `BRANCH` for the loops ``fam.loops[loop_lo:loop_hi]``, by the
    mechanism type's own test; (ux, uy) the slider guide's direction."""
    if fam.defect_kind == DEFECT_CHAIN:
        return chain_defect(carried, fam.loops[loop_lo:loop_hi])
    return slider_crank_defect(carried, fam.loops[loop_lo:loop_hi], ux, uy)
