"""The virtual servo through the unmodified SDK: ping, control-table rules, timing, faults."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import pytest
from dynamixel_sdk import (
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from linkwright.rig import protocol as p
from linkwright.rig.control_table import MODE_EXTENDED_POSITION, XL430_W250, XM430_W350, ServoModel
from linkwright.rig.trajectory import Profile
from linkwright.rig.virtual_servo import VirtualServo

SDK = tuple[PortHandler, PacketHandler]
T = TypeVar("T")

# Every item the rig reads or writes (driver.py, session.py), with a value to write.
RIG_WRITES = {
    "operating_mode": MODE_EXTENDED_POSITION,
    "drive_mode": 1,
    "shutdown": 0x35,
    "pwm_limit": 442,
    "homing_offset": -1234,
    "profile_velocity": 44,
    "profile_acceleration": 17,
    "bus_watchdog": 10,
    "goal_position": -5000,
    "torque_enable": 1,
}
RIG_READS = (
    "model_number",
    "firmware_version",
    "hardware_error_status",
    "min_voltage_limit",
    "present_position",
    "present_velocity",
    "position_trajectory",
    "present_input_voltage",
    "present_temperature",
)


# How late a move may be seen to end: a loaded machine (load 8 on 2 cores) may leave the
# reading thread unscheduled this long.
LATE_S = 1.0


def _retrying(transaction: Callable[[], T], result_of: Callable[[T], int]) -> T:
    # A host starved for more than the SDK's 34 ms timeout (a loaded CI machine) loses
    # the reply; retry that, as the driver does. Wrong bytes are never retried.
    for _ in range(5):
        outcome = transaction()
        if result_of(outcome) != COMM_RX_TIMEOUT:
            return outcome
    return outcome


def _read(sdk: SDK, model: ServoModel, name: str) -> tuple[int, int, int]:
    port, ph = sdk
    item = model[name]
    reader = {1: ph.read1ByteTxRx, 2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[item.size_bytes]
    raw, result, error = _retrying(lambda: reader(port, 1, item.address), lambda o: o[1])
    return item.decode(raw.to_bytes(item.size_bytes, "little")), result, error


def _write(sdk: SDK, model: ServoModel, name: str, value: int) -> tuple[int, int]:
    port, ph = sdk
    item = model[name]
    writer = {1: ph.write1ByteTxRx, 2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[item.size_bytes]
    raw = int.from_bytes(item.encode(value), "little")
    return _retrying(lambda: writer(port, 1, item.address, raw), lambda o: o[0])


@pytest.mark.parametrize("model", [XM430_W350, XL430_W250], ids=lambda m: m.name)
def test_ping_returns_the_model_number(model: ServoModel) -> None:
    with VirtualServo(model, 7, 57600) as vs:
        port = PortHandler(vs.port_name)
        assert port.openPort() and port.setBaudRate(57600)
        ph = PacketHandler(2.0)
        assert _retrying(lambda: ph.ping(port, 7), lambda o: o[1]) == (
            model.model_number,
            COMM_SUCCESS,
            0,
        )
        assert ph.ping(port, 8)[1] == COMM_RX_TIMEOUT  # nobody there
        port.closePort()


def test_eeprom_write_with_torque_on_is_an_access_error(sdk: SDK) -> None:
    assert _write(sdk, XM430_W350, "torque_enable", 1) == (COMM_SUCCESS, 0)
    assert _write(sdk, XM430_W350, "operating_mode", 4) == (COMM_SUCCESS, p.ERR_ACCESS)
    assert _read(sdk, XM430_W350, "operating_mode")[0] == 3  # unchanged
    assert _write(sdk, XM430_W350, "torque_enable", 0) == (COMM_SUCCESS, 0)
    assert _write(sdk, XM430_W350, "operating_mode", 4) == (COMM_SUCCESS, 0)
    assert _read(sdk, XM430_W350, "operating_mode")[0] == 4


def test_write_rules_range_limit_read_only_length(sdk: SDK) -> None:
    port, ph = sdk
    assert _write(sdk, XM430_W350, "present_position", 5)[1] == p.ERR_ACCESS
    assert _write(sdk, XM430_W350, "operating_mode", 2)[1] == p.ERR_DATA_RANGE  # not a mode
    assert _write(sdk, XM430_W350, "goal_velocity", 300)[1] == p.ERR_DATA_LIMIT  # > Velocity Limit
    assert _write(sdk, XM430_W350, "goal_position", 5000)[1] == p.ERR_DATA_LIMIT  # mode 3: 0..4095
    # half of the 4-byte Goal Position
    half = _retrying(lambda: ph.write2ByteTxRx(port, 1, 116, 7), lambda o: o[0])
    assert half == (COMM_SUCCESS, p.ERR_DATA_LENGTH)


def test_every_item_the_rig_uses_reads_back_what_was_written(sdk: SDK) -> None:
    for name, value in RIG_WRITES.items():
        assert _write(sdk, XM430_W350, name, value) == (COMM_SUCCESS, 0), name
        assert _read(sdk, XM430_W350, name) == (
            value,
            COMM_SUCCESS,
            0,
        ), name
    for name in RIG_READS:
        value, result, error = _read(sdk, XM430_W350, name)
        assert (result, error) == (COMM_SUCCESS, 0), name
    assert _read(sdk, XM430_W350, "model_number")[0] == 1020
    assert _read(sdk, XM430_W350, "present_input_voltage")[0] == 120


def test_a_value_holding_the_header_pattern_survives_both_directions(sdk: SDK) -> None:
    # -131073 is FF FF FD FF little-endian: the status packet must byte-stuff it.
    assert _write(sdk, XM430_W350, "operating_mode", MODE_EXTENDED_POSITION)[1] == 0
    assert _write(sdk, XM430_W350, "goal_position", -131073) == (COMM_SUCCESS, 0)
    assert _read(sdk, XM430_W350, "goal_position") == (-131073, COMM_SUCCESS, 0)


def test_a_corrupted_instruction_gets_the_crc_error(sdk: SDK) -> None:
    port, ph = sdk
    packet = bytearray(p.encode_packet(1, p.INST_PING))
    packet[-2] ^= 0xFF
    port.writePort(bytes(packet))
    port.setPacketTimeout(11)
    status, result = ph.rxPacket(port, False)
    assert result == COMM_SUCCESS
    assert status[8] == p.ERR_CRC


def test_sync_read_and_sync_write(servo: VirtualServo, sdk: SDK) -> None:
    port, ph = sdk
    writer = GroupSyncWrite(port, ph, 116, 4)
    assert writer.addParam(1, list((1000).to_bytes(4, "little")))
    assert writer.txPacket() == COMM_SUCCESS
    time.sleep(0.02)
    assert servo.read_item("goal_position") == 1000
    reader = GroupSyncRead(port, ph, 132, 4)
    reader.addParam(1)
    assert _retrying(reader.txRxPacket, lambda o: o) == COMM_SUCCESS
    assert reader.getData(1, 132, 4) == servo.read_item("present_position")


def test_broadcast_ping_finds_the_servo(sdk: SDK) -> None:
    port, ph = sdk
    found, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS
    assert found == {1: [1020, 48]}


def test_a_host_at_another_baud_rate_hears_nothing(servo: VirtualServo, sdk: SDK) -> None:
    port, ph = sdk
    assert port.setBaudRate(57600)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT


def test_overload_sets_the_alert_and_reboot_clears_it(servo: VirtualServo, sdk: SDK) -> None:
    port, ph = sdk
    assert _write(sdk, XM430_W350, "torque_enable", 1) == (COMM_SUCCESS, 0)
    servo.fault_overload()
    time.sleep(0.02)
    status, result, error = _read(sdk, XM430_W350, "hardware_error_status")
    assert (status, result, error) == (0x20, COMM_SUCCESS, p.ERR_ALERT)
    assert servo.read_item("torque_enable") == 0  # overload is in the factory Shutdown
    assert _write(sdk, XM430_W350, "torque_enable", 1)[1] & 0x7F == p.ERR_RESULT_FAIL
    assert ph.reboot(port, 1) == (COMM_SUCCESS, p.ERR_ALERT)
    time.sleep(servo.boot_s + 0.02)
    assert _read(sdk, XM430_W350, "hardware_error_status") == (0, COMM_SUCCESS, 0)


def test_voltage_drop_sets_the_input_voltage_error(servo: VirtualServo, sdk: SDK) -> None:
    servo.fault_voltage_drop()
    time.sleep(0.02)
    assert _read(sdk, XM430_W350, "present_input_voltage")[0] < 95
    status, _, error = _read(sdk, XM430_W350, "hardware_error_status")
    assert status & 0x01 and error & p.ERR_ALERT


def test_bus_watchdog_stops_and_locks_the_goals(servo: VirtualServo, sdk: SDK) -> None:
    assert _write(sdk, XM430_W350, "torque_enable", 1)[1] == 0
    assert _write(sdk, XM430_W350, "bus_watchdog", 2)[1] == 0  # 40 ms
    time.sleep(0.1)
    assert _read(sdk, XM430_W350, "bus_watchdog")[0] == -1
    assert _write(sdk, XM430_W350, "goal_position", 100)[1] == p.ERR_DATA_RANGE
    assert _write(sdk, XM430_W350, "bus_watchdog", 0)[1] == 0
    assert _write(sdk, XM430_W350, "goal_position", 100)[1] == 0


def test_profile_reaches_the_goal_when_the_manual_says(servo: VirtualServo, sdk: SDK) -> None:
    velocity_units, accel_units, goal = 60, 40, 2048
    for name, value in (
        ("profile_velocity", velocity_units),
        ("profile_acceleration", accel_units),
        ("torque_enable", 1),
    ):
        assert _write(sdk, XM430_W350, name, value)[1] == 0
    start = time.monotonic()
    assert _write(sdk, XM430_W350, "goal_position", goal)[1] == 0
    expected_s = Profile.from_units(velocity_units, accel_units).duration_s(goal * 360 / 4096)
    while _read(sdk, XM430_W350, "position_trajectory")[0] != goal:
        assert time.monotonic() - start < expected_s + 2.0 * LATE_S
    # never early; late only by how long the (possibly starved, at load 8 on 2 cores) host
    # took to look
    assert expected_s - 0.02 <= time.monotonic() - start <= expected_s + LATE_S
    time.sleep(0.5)
    assert abs(_read(sdk, XM430_W350, "present_position")[0] - goal) < 12  # settled, ~1 deg


def _fastest_read_s(baud: int) -> float:
    with VirtualServo("xm430-w350", 1, baud) as vs:
        port = PortHandler(vs.port_name)
        assert port.openPort() and port.setBaudRate(baud)
        ph = PacketHandler(2.0)
        times_s = []
        for _ in range(10):
            start = time.perf_counter()
            assert _retrying(lambda: ph.read4ByteTxRx(port, 1, 132), lambda o: o[1])[1] == 0
            times_s.append(time.perf_counter() - start)
        port.closePort()
    return min(times_s)


def test_replies_take_their_wire_time() -> None:
    def wire_s(baud: int) -> float:
        return (14 + 15) * 10 / baud + 250 * 2e-6  # instruction + status, return delay

    slow_s, fast_s = _fastest_read_s(57600), _fastest_read_s(1_000_000)
    # Never faster than the wire. A loaded machine adds scheduling delays (a few ms),
    # never removes any, so the fast bus is only bounded by the slow one's wire time.
    assert slow_s >= wire_s(57600) and fast_s >= wire_s(1_000_000)
    assert fast_s < wire_s(57600) < slow_s
