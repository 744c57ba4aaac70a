"""Sweeping a linkage's crank through its motion: the data behind `linkwright simulate`.

A `Motion` is the linkage at every crank step from the first to the last pose
angle: joints, body poses and the worst transmission angle, as written to
``motion.json``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import AssemblyError, LinkageError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.kinematics import body_poses, compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage


@dataclass(frozen=True)
class Motion:
    """The linkage at A crank steps.

    crank_deg: ``(A,)``; joints: ``(A, J, 2)`` mm in ``joint_names`` order;
    bodies: ``(A, B, 3)`` poses (x mm, y mm, theta rad) in ``body_names`` order;
    transmission_deg: ``(A,)`` the worst loop's transmission angle, as its
    distance from a dead centre (90 is ideal, 0 is a dead centre).
    """

    crank_deg: FloatArray
    joint_names: tuple[str, ...]
    joints: FloatArray
    body_names: tuple[str, ...]
    bodies: FloatArray
    transmission_deg: FloatArray

    def to_json(self) -> dict[str, Any]:
        """The ``motion.json`` record of DESIGN.md."""
        return {
            "crank_deg": _rounded(self.crank_deg),
            "joints": {
                name: _rounded(self.joints[:, j]) for j, name in enumerate(self.joint_names)
            },
            "bodies": {
                name: [
                    {
                        "x": round(float(x), 6),
                        "y": round(float(y), 6),
                        "theta_deg": round(float(np.degrees(t)), 6),
                    }
                    for x, y, t in self.bodies[:, b]
                ]
                for b, name in enumerate(self.body_names)
            },
            "transmission_deg": _rounded(self.transmission_deg),
        }


def _rounded(values: FloatArray) -> Any:
    # Micrometres and micro-degrees: far below anything printed or measured.
    return np.round(values, 6).tolist()


def crank_sweep_deg(linkage: Linkage, step_deg: float) -> FloatArray:
    """``(A,)`` crank angles from the first to the last pose angle, ``step_deg`` apart.

    Every pose angle is included, so the motion passes exactly through the
    configurations at which the input poses are reached.
    """
    angles = linkage.pose_angles_deg
    if angles.size < 2:
        raise LinkageError("linkage", "pose_angles_deg", "needs at least 2 pose angles to sweep")
    if not step_deg > 0:
        raise ValueError(f"step_deg must be positive, got {step_deg}")
    first, last = float(angles[0]), float(angles[-1])
    n_steps = max(1, int(np.ceil(abs(last - first) / step_deg - 1e-9)))
    sweep = np.linspace(first, last, n_steps + 1)
    # Sorted, each angle once: what np.unique gives, whose first call imports numpy.ma
    # (20-60 ms of every synth, which needs nothing else of it).
    crank_deg = np.sort(np.concatenate([sweep, angles]))
    crank_deg = crank_deg[np.concatenate([[True], crank_deg[1:] != crank_deg[:-1]])]
    return crank_deg[:: 1 if last >= first else -1]


def simulate_motion(design: Design, linkage: Linkage, step_deg: float = 1.0) -> Motion:
    """Sweep ``linkage`` over its motion, with the bodies of ``design``.

    Raises `LinkageError` when the linkage does not match the design and
    `AssemblyError` when a loop fails to close somewhere in the sweep.
    """
    body_names = tuple(b.name for b in design.moving_bodies)
    linkage.check_against_design(body_names)
    if linkage.pose_angles_deg.size != design.n_poses:
        raise LinkageError(
            "linkage",
            "pose_angles_deg",
            f"has {linkage.pose_angles_deg.size} angles but the design has {design.n_poses} poses",
        )
    plan = compile_plan(linkage)
    crank_deg = crank_sweep_deg(linkage, step_deg)
    conf = solve(plan, linkage.xy, np.radians(crank_deg), slider_direction(linkage))
    bad = np.flatnonzero(~conf.valid[0])
    if bad.size:
        good = crank_deg[: bad[0]]
        reach = f"; it moves from {good[0]:.1f} to {good[-1]:.1f} deg" if good.size else ""
        raise AssemblyError(
            f"the linkage cannot be assembled at crank angle {crank_deg[bad[0]]:.1f} deg "
            f"(a loop does not close){reach}, short of the last pose at "
            f"{crank_deg[-1]:.1f} deg"
        )
    first = np.stack([design.moving_body(name).poses[0].as_array() for name in plan.bodies])
    poses = body_poses(plan, conf.joints, first, linkage.xy)[0]
    order = [list(plan.bodies).index(name) for name in body_names]
    return Motion(
        crank_deg=crank_deg,
        joint_names=plan.joint_names,
        joints=conf.joints[0],
        body_names=body_names,
        bodies=poses[:, order],
        transmission_deg=np.degrees(conf.worst_transmission_rad()[0]),
    )
