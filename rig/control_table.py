"""Control tables and motor data of the Dynamixel X-series servos the rig supports.

One `ServoModel` per model (XM430-W350, XL430-W250): its Protocol 2.0 control table
as data (address, size, access, EEPROM/RAM area, unit, range, factory default) from
the ROBOTIS e-manual, and the motor figures the driver and the virtual servo need.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from typing import Literal

from linkwright.sim.servo import SERVOS, ServoRating

Access = Literal["R", "RW"]
Area = Literal["EEPROM", "RAM"]

# Units shared by every X-series model (ROBOTIS e-manual, "Control Table of RAM Area").
PULSES_PER_REV = 4096  # Present/Goal Position: 0.088 deg per pulse
VELOCITY_RPM_PER_UNIT = 0.229  # Present/Goal/Profile Velocity, Velocity Limit, Moving Threshold
ACCEL_REV_PER_MIN2_PER_UNIT = 214.577  # Profile Acceleration (velocity-based profile)
VOLTAGE_V_PER_UNIT = 0.1  # Present Input Voltage, Min/Max Voltage Limit
PWM_UNITS_FULL_SCALE = 885  # 885 = 100 % duty (PWM Limit, Goal/Present PWM)
BUS_WATCHDOG_MS_PER_UNIT = 20
RETURN_DELAY_US_PER_UNIT = 2

# Baud Rate (8): register value -> bits per second.
BAUD_RATES_BPS: dict[int, int] = {
    0: 9600,
    1: 57600,
    2: 115200,
    3: 1_000_000,
    4: 2_000_000,
    5: 3_000_000,
    6: 4_000_000,
    7: 4_500_000,
}

# Operating Mode (11) values.
MODE_CURRENT = 0
MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4
MODE_CURRENT_BASED_POSITION = 5
MODE_PWM = 16

# Hardware Error Status (70) and Shutdown (63) bits.
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_MOTOR_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20
HARDWARE_ERROR_NAMES: dict[int, str] = {
    HW_INPUT_VOLTAGE: "input voltage error",
    HW_OVERHEATING: "overheating error",
    HW_MOTOR_ENCODER: "motor encoder error",
    HW_ELECTRICAL_SHOCK: "electrical shock error",
    HW_OVERLOAD: "overload error",
}


def describe_hardware_error(status: int) -> str:
    """Names of the bits set in a Hardware Error Status value, e.g. ``'overload error'``."""
    names = [name for bit, name in HARDWARE_ERROR_NAMES.items() if status & bit]
    return ", ".join(names) if names else "no error"


@dataclass(frozen=True, slots=True)
class ControlItem:
    """One control-table entry.

    ``minimum``/``maximum`` are the static range a write must respect (Data Range
    Error otherwise); ``allowed`` narrows it to a set of values where the manual
    lists them (Operating Mode). Values are raw register units: see ``unit``.
    """

    name: str
    address: int
    size_bytes: Literal[1, 2, 4]
    access: Access
    area: Area
    unit: str
    minimum: int
    maximum: int
    default: int
    signed: bool = False
    allowed: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.size_bytes not in (1, 2, 4):
            raise ValueError(f"{self.name}: size must be 1, 2 or 4 bytes, got {self.size_bytes}")
        if not self.minimum <= self.default <= self.maximum and self.access == "RW":
            raise ValueError(f"{self.name}: default {self.default} outside its range")

    @property
    def end(self) -> int:
        """First address after this item."""
        return self.address + self.size_bytes

    def encode(self, value: int) -> bytes:
        """Little-endian register bytes of ``value`` (two's complement when signed)."""
        return int(value).to_bytes(self.size_bytes, "little", signed=self.signed and value < 0)

    def decode(self, data: bytes | bytearray | list[int]) -> int:
        """The value held in ``size_bytes`` little-endian register bytes."""
        return int.from_bytes(bytes(data[: self.size_bytes]), "little", signed=self.signed)

    def accepts(self, value: int) -> bool:
        """Whether ``value`` is inside the item's static range (and allowed set)."""
        if self.allowed is not None:
            return value in self.allowed
        return self.minimum <= value <= self.maximum


@dataclass(frozen=True, slots=True)
class ServoModel:
    """A servo model: its control table, and its ratings from the one table of them
    (`sim.servo.SERVOS`, which the physics reads too).

    ``stall_torque_nm``, ``stall_current_a`` and ``no_load_rpm`` are the datasheet
    figures at ``nominal_supply_v``; ``torque_constant_nm_per_a`` follows from them.
    ``rotor_inertia_kg_m2`` is the rotor's inertia reflected through the gearbox.
    """

    model_number: int
    items: tuple[ControlItem, ...]
    rating: ServoRating
    table_size_bytes: int = 662  # X-series tables end with Indirect Data 56 at 661
    by_name: dict[str, ControlItem] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "by_name", {item.name: item for item in self.items})
        ordered = sorted(self.items, key=lambda item: item.address)
        for before, after in pairwise(ordered):
            if before.end > after.address:
                raise ValueError(f"{self.name}: {before.name} overlaps {after.name}")

    def __getitem__(self, name: str) -> ControlItem:
        try:
            return self.by_name[name]
        except KeyError:
            known = ", ".join(sorted(self.by_name))
            raise KeyError(
                f"{self.name} has no control-table item {name!r}; known: {known}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.by_name

    @property
    def name(self) -> str:
        return self.rating.name

    @property
    def nominal_supply_v(self) -> float:
        return self.rating.voltage_v

    @property
    def stall_torque_nm(self) -> float:
        return self.rating.stall_torque_nm

    @property
    def stall_current_a(self) -> float:
        return self.rating.stall_current_a

    @property
    def no_load_rpm(self) -> float:
        return self.rating.no_load_rpm

    @property
    def gear_ratio(self) -> float:
        return self.rating.gear_ratio

    @property
    def rotor_inertia_kg_m2(self) -> float:
        return self.rating.rotor_inertia_kg_m2

    @property
    def has_current_sensor(self) -> bool:
        """XM430 reports Present Current; XL430 reports a computed Present Load instead."""
        return "present_current" in self.by_name

    @property
    def torque_constant_nm_per_a(self) -> float:
        """Output torque per ampere: stall torque over stall current (datasheet, nominal supply).

        An approximation: it ignores the no-load current and the gearbox efficiency
        falling at low load, so measured torques below ~20 % of stall read high.
        """
        return self.stall_torque_nm / self.stall_current_a


def _item(
    name: str,
    address: int,
    size: Literal[1, 2, 4],
    access: Access,
    area: Area,
    unit: str,
    minimum: int,
    maximum: int,
    default: int = 0,
    *,
    signed: bool = False,
    allowed: tuple[int, ...] | None = None,
) -> ControlItem:
    return ControlItem(
        name, address, size, access, area, unit, minimum, maximum, default, signed, allowed
    )


def _x_series_items(
    *,
    model_number: int,
    modes: tuple[int, ...],
    temperature_limit_c: int,
    voltage_range: tuple[int, int],
    velocity_limit: int,
    velocity_i_gain: int,
    position_d_gain: int,
    position_p_gain: int,
    current_limit: int | None,
) -> tuple[ControlItem, ...]:
    """The X-series control table (firmware v42+), with the per-model differences as arguments."""
    vmin, vmax = voltage_range
    eeprom: list[ControlItem] = [
        _item("model_number", 0, 2, "R", "EEPROM", "-", 0, 65535, model_number),
        _item("model_information", 2, 4, "R", "EEPROM", "-", 0, 2**32 - 1),
        _item("firmware_version", 6, 1, "R", "EEPROM", "-", 0, 255, 48),
        _item("id", 7, 1, "RW", "EEPROM", "-", 0, 252, 1),
        _item("baud_rate", 8, 1, "RW", "EEPROM", "see BAUD_RATES_BPS", 0, 7, 1),
        _item("return_delay_time", 9, 1, "RW", "EEPROM", "2 us", 0, 254, 250),
        # bit 0 reverse direction, bit 2 time-based profile, bit 3 torque on by goal update
        _item("drive_mode", 10, 1, "RW", "EEPROM", "bits", 0, 13, 0),
        _item("operating_mode", 11, 1, "RW", "EEPROM", "-", 0, 16, 3, allowed=modes),
        _item("secondary_id", 12, 1, "RW", "EEPROM", "-", 0, 255, 255),
        _item("protocol_type", 13, 1, "RW", "EEPROM", "-", 1, 2, 2, allowed=(1, 2)),
        _item(
            "homing_offset", 20, 4, "RW", "EEPROM", "pulse", -1_044_479, 1_044_479, 0, signed=True
        ),
        _item("moving_threshold", 24, 4, "RW", "EEPROM", "0.229 rpm", 0, 1023, 10),
        _item("temperature_limit", 31, 1, "RW", "EEPROM", "1 degC", 0, 100, temperature_limit_c),
        _item("max_voltage_limit", 32, 2, "RW", "EEPROM", "0.1 V", vmin, vmax, vmax),
        _item("min_voltage_limit", 34, 2, "RW", "EEPROM", "0.1 V", vmin, vmax, vmin),
        _item("pwm_limit", 36, 2, "RW", "EEPROM", "0.113 %", 0, 885, 885),
    ]
    if current_limit is not None:
        eeprom.append(
            _item(
                "current_limit", 38, 2, "RW", "EEPROM", "2.69 mA", 0, current_limit, current_limit
            )
        )
    eeprom += [
        _item("velocity_limit", 44, 4, "RW", "EEPROM", "0.229 rpm", 0, 1023, velocity_limit),
        _item("max_position_limit", 48, 4, "RW", "EEPROM", "pulse", 0, 4095, 4095),
        _item("min_position_limit", 52, 4, "RW", "EEPROM", "pulse", 0, 4095, 0),
        _item("shutdown", 63, 1, "RW", "EEPROM", "bits", 0, 255, 0x34),
    ]
    ram: list[ControlItem] = [
        _item("torque_enable", 64, 1, "RW", "RAM", "-", 0, 1, 0),
        _item("led", 65, 1, "RW", "RAM", "-", 0, 1, 0),
        _item("status_return_level", 68, 1, "RW", "RAM", "-", 0, 2, 2),
        _item("registered_instruction", 69, 1, "R", "RAM", "-", 0, 1),
        _item("hardware_error_status", 70, 1, "R", "RAM", "bits", 0, 255),
        _item("velocity_i_gain", 76, 2, "RW", "RAM", "-", 0, 16383, velocity_i_gain),
        _item("velocity_p_gain", 78, 2, "RW", "RAM", "-", 0, 16383, 100),
        _item("position_d_gain", 80, 2, "RW", "RAM", "-", 0, 16383, position_d_gain),
        _item("position_i_gain", 82, 2, "RW", "RAM", "-", 0, 16383, 0),
        _item("position_p_gain", 84, 2, "RW", "RAM", "-", 0, 16383, position_p_gain),
        _item("feedforward_2nd_gain", 88, 2, "RW", "RAM", "-", 0, 16383, 0),
        _item("feedforward_1st_gain", 90, 2, "RW", "RAM", "-", 0, 16383, 0),
        # -1 reads back after the watchdog fired; writes accept 0 (off / clear) to 127
        _item("bus_watchdog", 98, 1, "RW", "RAM", "20 ms", 0, 127, 0, signed=True),
        _item("goal_pwm", 100, 2, "RW", "RAM", "0.113 %", -885, 885, 0, signed=True),
    ]
    if current_limit is not None:
        ram.append(
            _item(
                "goal_current",
                102,
                2,
                "RW",
                "RAM",
                "2.69 mA",
                -current_limit,
                current_limit,
                0,
                signed=True,
            )
        )
    ram += [
        _item("goal_velocity", 104, 4, "RW", "RAM", "0.229 rpm", -1023, 1023, 0, signed=True),
        _item("profile_acceleration", 108, 4, "RW", "RAM", "214.577 rev/min^2", 0, 32767, 0),
        _item("profile_velocity", 112, 4, "RW", "RAM", "0.229 rpm", 0, 32767, 0),
        _item("goal_position", 116, 4, "RW", "RAM", "pulse", -1_048_575, 1_048_575, 0, signed=True),
        _item("realtime_tick", 120, 2, "R", "RAM", "1 ms", 0, 32767),
        _item("moving", 122, 1, "R", "RAM", "-", 0, 1),
        _item("moving_status", 123, 1, "R", "RAM", "bits", 0, 255),
        _item("present_pwm", 124, 2, "R", "RAM", "0.113 %", -885, 885, signed=True),
    ]
    if current_limit is not None:
        ram.append(
            _item(
                "present_current",
                126,
                2,
                "R",
                "RAM",
                "2.69 mA",
                -current_limit,
                current_limit,
                signed=True,
            )
        )
    else:
        ram.append(_item("present_load", 126, 2, "R", "RAM", "0.1 %", -1000, 1000, signed=True))
    ram += [
        _item(
            "present_velocity", 128, 4, "R", "RAM", "0.229 rpm", -(2**31), 2**31 - 1, signed=True
        ),
        _item("present_position", 132, 4, "R", "RAM", "pulse", -(2**31), 2**31 - 1, signed=True),
        _item(
            "velocity_trajectory", 136, 4, "R", "RAM", "0.229 rpm", -(2**31), 2**31 - 1, signed=True
        ),
        _item("position_trajectory", 140, 4, "R", "RAM", "pulse", -(2**31), 2**31 - 1, signed=True),
        _item("present_input_voltage", 144, 2, "R", "RAM", "0.1 V", 0, 65535),
        _item("present_temperature", 146, 1, "R", "RAM", "1 degC", 0, 255),
    ]
    return tuple(eeprom + ram)


def _xm_series(name: str, model_number: int, velocity_limit: int, current_limit: int) -> ServoModel:
    """An XM servo (XM430, XM540): every mode, current sensing, and the same factory gains
    and limits but for the velocity and current limits."""
    return ServoModel(
        model_number=model_number,
        items=_x_series_items(
            model_number=model_number,
            modes=(
                MODE_CURRENT,
                MODE_VELOCITY,
                MODE_POSITION,
                MODE_EXTENDED_POSITION,
                MODE_CURRENT_BASED_POSITION,
                MODE_PWM,
            ),
            temperature_limit_c=80,
            voltage_range=(95, 160),
            velocity_limit=velocity_limit,
            velocity_i_gain=1920,
            position_d_gain=0,
            position_p_gain=800,
            current_limit=current_limit,
        ),
        rating=SERVOS[name],
    )


XM430_W350 = _xm_series("xm430-w350", 1020, velocity_limit=200, current_limit=1193)

XL430_W250 = ServoModel(
    model_number=1060,
    items=_x_series_items(
        model_number=1060,
        modes=(MODE_VELOCITY, MODE_POSITION, MODE_EXTENDED_POSITION, MODE_PWM),
        temperature_limit_c=72,
        voltage_range=(60, 140),
        velocity_limit=265,
        velocity_i_gain=1000,
        position_d_gain=4000,
        position_p_gain=640,
        current_limit=None,
    ),
    rating=SERVOS["xl430-w250"],
)

# The e-manual's XM540-W270 table: the XM430's, with a current limit of 2047 x 2.69 mA = 5.5 A.
XM540_W270 = _xm_series("xm540-w270", 1120, velocity_limit=128, current_limit=2047)

_MODELS = (XM430_W350, XL430_W250, XM540_W270)
MODELS_BY_NAME: dict[str, ServoModel] = {m.name: m for m in _MODELS}
MODELS_BY_NUMBER: dict[int, ServoModel] = {m.model_number: m for m in _MODELS}
