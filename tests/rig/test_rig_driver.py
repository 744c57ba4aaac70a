"""The driver (rig.driver.ServoBus) against the virtual servo: model check, EEPROM rule, homing."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import pytest

from linkwright.rig.driver import ServoBus, latency_timer_warning, scan
from linkwright.rig.errors import CommunicationError, ModelMismatchError, PacketError, ServoError
from linkwright.rig.virtual_servo import VirtualServo

FAST_BPS = 1_000_000


def test_open_checks_the_model(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1, expected_model="xm430-w350") as dxl:
        assert dxl.model.model_number == 1020
        assert dxl.firmware_version == 48
    with pytest.raises(ModelMismatchError, match="is an xm430-w350, expected xl430-w250"):
        ServoBus(servo.port_name, FAST_BPS, 1, expected_model="xl430-w250").open()


def test_a_missing_servo_is_a_communication_error(servo: VirtualServo) -> None:
    with pytest.raises(CommunicationError, match="no valid reply from servo 9"):
        ServoBus(servo.port_name, FAST_BPS, 9).open()


def test_eeprom_writes_need_the_torque_off(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        dxl.set_torque(True)
        with pytest.raises(ServoError, match="turn the torque off"):
            dxl.write("operating_mode", 4)
        assert servo.read_item("operating_mode") == 3
        dxl.write_eeprom({"operating_mode": 4})  # turns the torque off first
        assert servo.read_item("operating_mode") == 4
        assert servo.read_item("torque_enable") == 0


def test_a_refused_write_is_a_packet_error(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        with pytest.raises(PacketError, match="exceeds the limit") as refused:
            dxl.write("goal_velocity", 500)  # above Velocity Limit 200
        assert refused.value.error_byte == 6


def test_home_here_zeroes_the_present_position(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        dxl.write_eeprom({"operating_mode": 4})
        dxl.set_torque(True)
        dxl.write("profile_velocity", 100)
        dxl.write("goal_position", 3000)
        deadline = time.monotonic() + 10.0  # about a second: a loaded machine's margin
        while abs(dxl.read("present_position") - 3000) > 20 or dxl.read("moving"):
            assert time.monotonic() < deadline
        dxl.set_torque(False)
        before = dxl.read("present_position")
        offset = dxl.home_here()
        assert offset == servo.read_item("homing_offset")
        # The zero is where the shaft was when homed. Freed, the horn still coasts (the
        # virtual servo's physics runs in wall time, so how far it gets between two reads
        # depends on the machine's load): the shaft at the home lies between the reading
        # before it and the one after, which the new offset shifts.
        after = dxl.read("present_position") - offset
        assert min(before, after) <= -offset <= max(before, after)
        assert abs(before - after) < 200  # a few degrees at most: the horn had reached 3000


def test_hardware_error_is_cleared_by_reboot(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        servo.fault_overload()
        assert dxl.read_state().alert
        assert dxl.clear_hardware_error() == 0x20
        assert dxl.hardware_error() == 0
        assert not dxl.read_state().alert


def test_bus_watchdog_units(servo: VirtualServo) -> None:
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        dxl.set_bus_watchdog_ms(200)
        assert servo.read_item("bus_watchdog") == 10
        dxl.set_bus_watchdog_ms(0)
        assert servo.read_item("bus_watchdog") == 0


def test_scan_finds_the_servo_at_its_rate() -> None:
    with VirtualServo("xl430-w250", 3, FAST_BPS) as vs:
        found = scan([vs.port_name], baud_rates_bps=[57600, FAST_BPS])
    assert [(f.baud_bps, f.dxl_id, f.model_name) for f in found] == [(FAST_BPS, 3, "xl430-w250")]


def test_latency_timer_warning(tmp_path: Path) -> None:
    device = tmp_path / "bus" / "usb-serial" / "devices" / "ttyUSB0"
    device.mkdir(parents=True)
    (device / "latency_timer").write_text("16\n")
    warning = latency_timer_warning("/dev/ttyUSB0", sysfs_root=tmp_path)
    assert warning is not None and "16 ms" in warning
    (device / "latency_timer").write_text("1\n")
    assert latency_timer_warning("/dev/ttyUSB0", sysfs_root=tmp_path) is None
    assert latency_timer_warning("/dev/pts/3", sysfs_root=tmp_path) is None


def test_a_late_reply_read_as_a_settings_value_is_read_again(servo: VirtualServo) -> None:
    """A reply that comes late is taken for the next request's (Protocol 2.0 replies name
    no address): the virtual servo answers a read of Min Voltage Limit with the data of the
    Model Number read before it, as long. A setting holds only what its writes accept, so
    the driver reads it again rather than take 1020 for a voltage limit (95-160, 0.1 V)."""
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        model_number = dxl.read("model_number")
        assert not dxl.model["min_voltage_limit"].accepts(model_number)
        servo.fault_stale_read()
        assert dxl.read("min_voltage_limit") == servo.read_item("min_voltage_limit") != 1020


def test_a_setting_that_never_reads_inside_its_range_says_so(servo: VirtualServo) -> None:
    """Where every reply holds a value the setting's range rules out (here the driver's
    table narrowed to 200-300 against the servo's 95), the read fails after its retries,
    naming the value and the range rather than only a corrupt packet."""
    with ServoBus(servo.port_name, FAST_BPS, 1) as dxl:
        model = dxl.model
        narrowed = tuple(
            replace(i, minimum=200, maximum=300, default=250)
            if i.name == "min_voltage_limit"
            else i
            for i in model.items
        )
        dxl._model = replace(model, items=narrowed)
        with pytest.raises(
            CommunicationError, match=r"held 95, outside min_voltage_limit's range 200\.\.300"
        ):
            dxl.read("min_voltage_limit")
