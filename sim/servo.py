"""The Dynamixel servos that can drive the crank: their ratings, one table for the physics
and the bench.

Ratings are ROBOTIS' e-manual figures at 12 V. The armature is the rotor's inertia
reflected through the gearbox (J_rotor * ratio^2), the inertia the motor must
accelerate besides the linkage: it is added to the crank joint so both the forward
simulation and the inverse dynamics see it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from linkwright.synthesis.errors import InputError
from linkwright.synthesis.hold_rule import POSITION_GAIN_NM_PER_RAD

# The identified armature of an XM430-W350 at the output shaft: MuJoCo Menagerie's
# ROBOTIS OP3 (robotis_op3/op3.xml, 20 x XM430-W350) fits armature 0.045 kg m^2 and
# position gain kp 21.1 N m/rad by system identification (the gain is
# `synthesis.hold_rule`'s, which the search holds poses by). ROBOTIS publishes no rotor
# inertia, so this measured figure is the best source there is.
_XM430_ARMATURE_KGM2 = 0.045
_XM430_GEAR_RATIO = 353.5
_XL430_GEAR_RATIO = 258.5
_XM540_GEAR_RATIO = 272.5


@dataclass(frozen=True, slots=True)
class ServoRating:
    """What a servo on the crank can do: the one table of ratings that the physics
    (`sim`) and the bench (`rig.control_table`) both read.

    stall_torque_nm, stall_current_a and no_load_rpm: the datasheet's figures at
    ``voltage_v``; rotor_inertia_kg_m2: the rotor's inertia reflected through the gearbox
    (MuJoCo's armature on the crank joint); kp_nm_per_rad: proportional gain of the
    position loop.
    """

    name: str
    voltage_v: float
    stall_torque_nm: float
    stall_current_a: float
    no_load_rpm: float
    gear_ratio: float
    rotor_inertia_kg_m2: float
    kp_nm_per_rad: float = POSITION_GAIN_NM_PER_RAD

    @property
    def no_load_rad_s(self) -> float:
        return self.no_load_rpm * 2.0 * math.pi / 60.0

    def kv_nm_s_per_rad(self, load_inertia_kg_m2: float) -> float:
        """Critical damping of the position loop for the rotor plus ``load_inertia_kg_m2``."""
        return 2.0 * math.sqrt(self.kp_nm_per_rad * (self.rotor_inertia_kg_m2 + load_inertia_kg_m2))

    def to_json(self) -> dict[str, float | str]:
        # verify.json's keys, as they were written before the two tables became one
        return {
            "name": self.name,
            "voltage_V": self.voltage_v,
            "stall_torque_Nm": self.stall_torque_nm,
            "no_load_speed_rpm": self.no_load_rpm,
            "gear_ratio": self.gear_ratio,
            "armature_kgm2": self.rotor_inertia_kg_m2,
            "kp_Nm_per_rad": self.kp_nm_per_rad,
        }


SERVOS: dict[str, ServoRating] = {
    # The e-manual's figures at 12 V: 4.1 N m and 2.3 A at stall, 46 rpm without load.
    "xm430-w350": ServoRating(
        "xm430-w350", 12.0, 4.1, 2.3, 46.0, _XM430_GEAR_RATIO, _XM430_ARMATURE_KGM2
    ),
    # At 12 V: 1.5 N m, 1.4 A, 61 rpm (at its recommended 11.1 V, 1.4 N m and 57 rpm).
    # No identified inertia exists for the XL430-W250: the XM430's, scaled by the square
    # of the gear ratios (a similar rotor behind a 258.5:1 instead of a 353.5:1 train).
    "xl430-w250": ServoRating(
        "xl430-w250",
        12.0,
        1.5,
        1.4,
        61.0,
        _XL430_GEAR_RATIO,
        round(_XM430_ARMATURE_KGM2 * (_XL430_GEAR_RATIO / _XM430_GEAR_RATIO) ** 2, 4),
    ),
    # At 12 V: 10.6 N m, 4.4 A, 30 rpm; the X540 frame (33.5 x 58.5 x 44 mm, 165 g), for
    # cranks an X430 cannot carry. No identified inertia exists for it either: the
    # XM430's, scaled by the square of the gear ratios as for the XL430. Its larger motor
    # likely has the heavier rotor, so this errs light. The position gain is the XM430's
    # identified one (both ship with Position P Gain 800).
    "xm540-w270": ServoRating(
        "xm540-w270",
        12.0,
        10.6,
        4.4,
        30.0,
        _XM540_GEAR_RATIO,
        round(_XM430_ARMATURE_KGM2 * (_XM540_GEAR_RATIO / _XM430_GEAR_RATIO) ** 2, 4),
    ),
}
DEFAULT_SERVO = "xm430-w350"


def get_servo(name: str) -> ServoRating:
    """The servo called ``name`` (case-insensitive); `InputError` lists the known ones."""
    try:
        return SERVOS[name.lower()]
    except KeyError:
        raise InputError(
            "--servo", None, f"unknown servo {name!r}; allowed: {', '.join(SERVOS)}"
        ) from None
