"""A verified mechanism as what a servo horn drives: ``OUT/model.xml`` stepped by MuJoCo.

The virtual servo (`rig.virtual_servo`) puts its motor torque on the crank joint and
reads the crank back, so that a host driving it through the unmodified SDK meets the
mechanism's real load: its inertia and gravity, and a jam where parts collide.
"""

from __future__ import annotations

from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np

from linkwright.synthesis.errors import InputError


class MechanismPlant:
    """``model.xml`` (written by ``linkwright verify``) with its servo actuator switched off:
    `step` applies a torque to the crank and advances the physics by one timestep.

    The crank's angle is measured from where the model starts (its first pose), which is
    where a host homes the servo; the servo's rotor inertia is already the crank joint's
    armature in the model.
    """

    def __init__(self, model_xml: str | Path, timestep_s: float) -> None:
        path = Path(model_xml)
        if not path.is_file():
            raise InputError(
                str(path), None, "not found: run `linkwright verify` on the folder first"
            )
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:
            raise InputError(str(path), None, f"MuJoCo cannot load it: {exc}") from exc
        try:
            servo = model.actuator("servo")
        except KeyError:
            raise InputError(str(path), None, "no actuator 'servo' on the crank") from None
        # The servo is ours now: the model's position actuator gives no force.
        model.actuator_gainprm[servo.id, :] = 0.0
        model.actuator_biasprm[servo.id, :] = 0.0
        model.opt.timestep = timestep_s
        joint = int(servo.trnid[0])
        self.model = model
        self.data = mujoco.MjData(model)
        self._qadr = int(model.jnt_qposadr[joint])
        self._dof = int(model.jnt_dofadr[joint])
        mujoco.mj_forward(model, self.data)
        self._start = float(self.data.qpos[self._qadr])
        self.contacts = 0  # steps that ended with a contact between parts

    @property
    def crank_rad(self) -> float:
        """The crank's angle from its start [rad]."""
        return float(self.data.qpos[self._qadr]) - self._start

    @property
    def crank_rad_s(self) -> float:
        return float(self.data.qvel[self._dof])

    def step(self, torque_nm: float) -> tuple[float, float]:
        """Apply ``torque_nm`` to the crank for one timestep; the crank's (angle, velocity)."""
        self.data.qfrc_applied[self._dof] = torque_nm
        mujoco.mj_step(self.model, self.data)
        if self.data.ncon:
            self.contacts += 1
        if not np.isfinite(self.data.qpos[self._qadr]):
            raise RuntimeError("the mechanism's physics diverged")
        return self.crank_rad, self.crank_rad_s
