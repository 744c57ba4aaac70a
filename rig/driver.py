"""The servo driver: one Dynamixel X-series servo over the unmodified ``dynamixel_sdk``.

Owns the port (scan, open, ping and model check), control-table access by item name
with the EEPROM rule (torque off first), the sync read of the Present block and the
sync write of the goal, hardware-error clearing by reboot, the bus watchdog, homing.
"""

from __future__ import annotations

import contextlib
import termios
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_SUCCESS,
    GroupSyncRead,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)

from linkwright.rig.control_table import (
    BUS_WATCHDOG_MS_PER_UNIT,
    MODELS_BY_NUMBER,
    PULSES_PER_REV,
    VELOCITY_RPM_PER_UNIT,
    VOLTAGE_V_PER_UNIT,
    ControlItem,
    ServoModel,
    describe_hardware_error,
)
from linkwright.rig.errors import (
    CommunicationError,
    ModelMismatchError,
    PacketError,
    PortLostError,
    ServoError,
)

T = TypeVar("T")

DEG_PER_PULSE = 360.0 / PULSES_PER_REV
ERR_ALERT = 0x80
SCAN_BAUD_RATES_BPS = (57600, 1_000_000, 115200, 2_000_000, 3_000_000, 4_000_000, 9600)

# The Present block one sync read returns: Present Current/Load (126) through
# Present Temperature (146), contiguous in every X-series table.
PRESENT_BLOCK_START = 126
PRESENT_BLOCK_BYTES = 147 - PRESENT_BLOCK_START
GOAL_POSITION_ADDRESS = 116


@dataclass(frozen=True, slots=True)
class ServoReading:
    """One sync read of the Present block, in engineering units.

    Positions are in the servo's frame (its zero is the homing point, the
    linkage's first pose). ``current_a`` is None on a servo without a current
    sensor (XL430), ``load_pct`` None on one with it (XM430).
    """

    time_s: float
    position_deg: float
    trajectory_deg: float
    velocity_rpm: float
    trajectory_rpm: float  # the profile's velocity (Velocity Trajectory)
    current_a: float | None
    load_pct: float | None
    voltage_v: float
    temperature_c: float
    alert: bool


@dataclass(frozen=True, slots=True)
class FoundServo:
    """A servo that answered a broadcast ping during `scan`."""

    port: str
    baud_bps: int
    dxl_id: int
    model_number: int
    firmware_version: int

    @property
    def model_name(self) -> str | None:
        model = MODELS_BY_NUMBER.get(self.model_number)
        return model.name if model else None


def candidate_ports() -> list[str]:
    """Serial ports a U2D2 (FTDI) or another USB adapter would appear as on Linux."""
    dev = Path("/dev")
    return sorted(str(p) for pattern in ("ttyUSB*", "ttyACM*") for p in dev.glob(pattern))


def latency_timer_warning(port_name: str, sysfs_root: Path = Path("/sys")) -> str | None:
    """A warning when the FTDI latency timer of ``port_name`` is at its 16 ms default.

    At 16 ms every status packet waits up to 16 ms in the adapter, which caps a
    read-write loop near 30 Hz whatever the baud rate; the udev rule in docs/guide/drive.md
    sets it to 1 ms. None for ports without a latency timer (ptys, CDC-ACM).
    """
    tty = Path(port_name).resolve().name
    path = sysfs_root / "bus" / "usb-serial" / "devices" / tty / "latency_timer"
    try:
        latency_ms = int(path.read_text().strip())
    except (OSError, ValueError):
        return None
    if latency_ms < 16:
        return None
    return (
        f"{port_name}: USB latency timer is {latency_ms} ms (reads {path}); the control loop "
        f"will be slow. Set it to 1 ms: echo 1 | sudo tee {path} (or the udev rule in "
        "docs/guide/drive.md)"
    )


def scan(
    ports: Sequence[str] | None = None,
    baud_rates_bps: Iterable[int] = SCAN_BAUD_RATES_BPS,
    ids: Iterable[int] | None = None,
) -> list[FoundServo]:
    """Broadcast-ping every port at every baud rate; every servo that answers.

    One broadcast ping per (port, baud) instead of one ping per ID: about 1.4 s per
    rate at 57600 bps against 253 x 34 ms for pinging each ID.
    """
    wanted = None if ids is None else set(ids)
    found: list[FoundServo] = []
    packet = PacketHandler(2.0)
    for name in candidate_ports() if ports is None else ports:
        port = PortHandler(name)
        try:
            if not port.openPort():
                continue
        except (serial.SerialException, OSError):
            continue
        try:
            for baud in baud_rates_bps:
                if not port.setBaudRate(baud):
                    continue
                replies, result = packet.broadcastPing(port)
                if result != COMM_SUCCESS:
                    continue
                for dxl_id, (model_number, firmware) in sorted(replies.items()):
                    if wanted is None or dxl_id in wanted:
                        found.append(FoundServo(name, baud, dxl_id, model_number, firmware))
        except (serial.SerialException, OSError):
            pass
        finally:
            _close_quietly(port)
    return found


def _close_quietly(port: PortHandler) -> None:
    with contextlib.suppress(serial.SerialException, OSError, termios.error, AttributeError):
        port.closePort()


class ServoBus:
    """The bus driver: one servo on one port, over the unmodified SDK. Open it with `open`
    (or ``with``); every method talks to the servo. (Its ratings are a `ServoModel`'s;
    the simulated servo is `rig.virtual_servo.VirtualServo`.)

    Failures raise `CommunicationError` (no or bad status packet, port gone),
    `PacketError` (the servo refused: access, range...), `ModelMismatchError`.
    """

    def __init__(
        self,
        port_name: str,
        baud_bps: int = 57600,
        dxl_id: int = 1,
        *,
        expected_model: str | None = None,
        retries: int = 2,
        retry_window_s: float = 0.5,
    ) -> None:
        self.port_name = port_name
        self.baud_bps = baud_bps
        self.dxl_id = dxl_id
        self.expected_model = expected_model
        self.retries = retries
        self.retry_window_s = retry_window_s
        self._packet = PacketHandler(2.0)
        self._port: PortHandler | None = None
        self._model: ServoModel | None = None
        self._sync_read: GroupSyncRead | None = None
        self._sync_write: GroupSyncWrite | None = None
        self.firmware_version = 0
        self.last_alert = False  # alert bit of the last status packet

    # ----------------------------------------------------------------- lifecycle
    def open(self) -> ServoBus:
        """Open the port, ping the servo and check its model against the known tables."""
        port = PortHandler(self.port_name)
        try:
            opened = port.openPort() and port.setBaudRate(self.baud_bps)
        except (serial.SerialException, OSError) as exc:
            raise CommunicationError(f"cannot open {self.port_name}: {exc}") from exc
        if not opened:
            raise CommunicationError(f"cannot open {self.port_name} at {self.baud_bps} bps")
        self._port = port
        try:
            model_number = self._call(
                "ping", lambda: self._packet.ping(port, self.dxl_id), unpack=_ping_result
            )
            model = MODELS_BY_NUMBER.get(model_number)
            if model is None:
                known = ", ".join(f"{m.name} ({n})" for n, m in MODELS_BY_NUMBER.items())
                raise ModelMismatchError(
                    f"servo {self.dxl_id} on {self.port_name} is model number {model_number}; "
                    f"the rig has control tables for {known}"
                )
            if self.expected_model is not None and model.name != self.expected_model:
                raise ModelMismatchError(
                    f"servo {self.dxl_id} on {self.port_name} is an {model.name}, "
                    f"expected {self.expected_model}"
                )
            self._model = model
            self.firmware_version = self.read("firmware_version")
        except ServoError:
            self.close()
            raise
        self._sync_read = GroupSyncRead(
            port, self._packet, PRESENT_BLOCK_START, PRESENT_BLOCK_BYTES
        )
        self._sync_read.addParam(self.dxl_id)
        self._sync_write = GroupSyncWrite(port, self._packet, GOAL_POSITION_ADDRESS, 4)
        return self

    def close(self) -> None:
        if self._port is not None:
            _close_quietly(self._port)
            self._port = None

    def __enter__(self) -> ServoBus:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def model(self) -> ServoModel:
        if self._model is None:
            raise ServoError(f"servo {self.dxl_id} on {self.port_name} is not open")
        return self._model

    def _port_handler(self) -> PortHandler:
        if self._port is None:
            raise ServoError(f"servo {self.dxl_id} on {self.port_name} is not open")
        return self._port

    # ------------------------------------------------------------ transactions
    def _call(
        self,
        what: str,
        transaction: Callable[[], Any],
        *,
        unpack: Callable[[Any], tuple[T, int, int]],
        retries: int | None = None,
    ) -> T:
        """Run one SDK transaction, retrying lost packets; raise on failure.

        ``unpack`` maps the SDK's return tuple to ``(value, comm_result, error_byte)``.
        A lost reply is retried at least ``retries`` times and for ``retry_window_s``
        (``retries=0``: once, for the cyclic I/O whose caller counts misses itself):
        the SDK gives up after 34 ms, shorter than a busy host can stall.
        """
        port = self._port_handler()
        minimum = 1 + (self.retries if retries is None else retries)
        deadline = time.monotonic() + (self.retry_window_s if minimum > 1 else 0.0)
        result = COMM_SUCCESS
        attempts = 0
        while attempts < minimum or time.monotonic() < deadline:
            attempts += 1
            if attempts > 1:
                # A reply that comes after the SDK gave up would be read as the answer
                # to the retry (Protocol 2.0 has no sequence numbers): let it land, drop it.
                time.sleep(0.01)
                with contextlib.suppress(serial.SerialException, OSError, termios.error):
                    port.clearPort()
            try:
                value, result, error = unpack(transaction())
            except IndexError:
                # the SDK indexes the parameters of any status packet with the right ID:
                # a late write status read as a read reply has none
                port.is_using = False
                result = COMM_RX_CORRUPT
                continue
            except (serial.SerialException, OSError, termios.error) as exc:
                port.is_using = False
                raise PortLostError(f"lost the port {self.port_name} during {what}: {exc}") from exc
            except BaseException:
                # Interrupted mid-packet (Ctrl-C): the SDK would report the port busy forever.
                port.is_using = False
                raise
            if result != COMM_SUCCESS:
                continue
            if error & ~ERR_ALERT:
                raise PacketError(
                    f"servo {self.dxl_id} refused {what}: "
                    f"{self._packet.getRxPacketError(error & ~ERR_ALERT)}",
                    error,
                )
            self.last_alert = bool(error & ERR_ALERT)
            return value
        raise CommunicationError(
            f"no valid reply from servo {self.dxl_id} on {self.port_name} at {self.baud_bps} bps "
            f"to {what} ({self._packet.getTxRxResult(result)}, {attempts} attempts)"
        )

    def read(self, name: str) -> int:
        """Read one control-table item by name (signed items come back signed)."""
        item = self.model[name]
        port = self._port_handler()
        readers = {
            1: self._packet.read1ByteTxRx,
            2: self._packet.read2ByteTxRx,
            4: self._packet.read4ByteTxRx,
        }

        rejected: list[int] = []

        def unpack(values: tuple[int, ...]) -> tuple[int, int, int]:
            raw, result, error = values
            value = item.decode(raw.to_bytes(item.size_bytes, "little"))
            # A setting holds only what its writes accept, so a value outside its range is
            # another request's reply that came late (Protocol 2.0 replies name no address):
            # retried as a corrupt reply, not taken as a reading.
            if result == COMM_SUCCESS and item.access == "RW" and not item.accepts(value):
                rejected.append(value)
                return value, COMM_RX_CORRUPT, error
            return value, result, error

        try:
            return self._call(
                f"read {name} ({item.address})",
                lambda: readers[item.size_bytes](port, self.dxl_id, item.address),
                unpack=unpack,
            )
        except CommunicationError as exc:
            if not rejected:
                raise
            raise CommunicationError(
                f"{exc}; its replies held {rejected[-1]}, outside {name}'s range "
                f"{item.minimum}..{item.maximum} ({item.unit})"
            ) from exc

    def write(self, name: str, value: int) -> None:
        """Write one item; EEPROM items only with torque off (checked before sending)."""
        item = self.model[name]
        if item.access != "RW":
            raise ServoError(f"{name} ({item.address}) is read-only")
        if not item.accepts(value):
            raise ServoError(
                f"{name} = {value} is outside {item.minimum}..{item.maximum} ({item.unit})"
            )
        if item.area == "EEPROM" and self.read("torque_enable"):
            raise ServoError(
                f"{name} ({item.address}) is in EEPROM: turn the torque off before writing it"
            )
        self._write(item, value)

    def _write(self, item: ControlItem, value: int) -> None:
        port = self._port_handler()
        unsigned = int.from_bytes(item.encode(value), "little")
        writers = {
            1: self._packet.write1ByteTxRx,
            2: self._packet.write2ByteTxRx,
            4: self._packet.write4ByteTxRx,
        }
        self._call(
            f"write {item.name} ({item.address}) = {value}",
            lambda: writers[item.size_bytes](port, self.dxl_id, item.address, unsigned),
            unpack=_write_result,
        )

    def write_eeprom(self, values: dict[str, int]) -> None:
        """Turn the torque off, then write EEPROM items that differ from ``values``."""
        self.set_torque(False)
        for name, value in values.items():
            if self.read(name) != value:
                self.write(name, value)

    # ----------------------------------------------------------- high level
    def set_torque(self, enabled: bool) -> None:
        self._write(self.model["torque_enable"], int(enabled))

    def hardware_error(self) -> int:
        """Hardware Error Status (70): 0, or the bits of `describe_hardware_error`."""
        return self.read("hardware_error_status")

    def reboot(self, timeout_s: float = 2.0) -> None:
        """Reboot (clears Hardware Error Status and the RAM) and wait until it answers."""
        port = self._port_handler()
        self._call("reboot", lambda: self._packet.reboot(port, self.dxl_id), unpack=_write_result)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self._call(
                    "ping after reboot",
                    lambda: self._packet.ping(port, self.dxl_id),
                    unpack=_ping_result,
                    retries=0,
                )
                return
            except CommunicationError:
                if time.monotonic() > deadline:
                    raise

    def clear_hardware_error(self) -> int:
        """Reboot if Hardware Error Status is set; the status it had (0: nothing to clear)."""
        status = self.hardware_error()
        if status:
            self.reboot()
            remaining = self.hardware_error()
            if remaining:
                raise ServoError(
                    f"servo {self.dxl_id} still reports {describe_hardware_error(remaining)} "
                    "after a reboot"
                )
        return status

    def set_bus_watchdog_ms(self, timeout_ms: int) -> None:
        """Arm the servo's bus watchdog (0 disarms it and clears a watchdog error).

        The servo stops on its own when no instruction arrives for ``timeout_ms``: the
        last line of defence when the host dies mid-run.
        """
        units = round(timeout_ms / BUS_WATCHDOG_MS_PER_UNIT) if timeout_ms > 0 else 0
        units = min(127, max(units, 1 if timeout_ms > 0 else 0))
        self._write(self.model["bus_watchdog"], units)

    def home_here(self) -> int:
        """Make the present shaft position the zero (Homing Offset); the new offset in pulses.

        Torque must be off (Homing Offset is in EEPROM).
        """
        present = self.read("present_position")
        offset = self.read("homing_offset") - present
        self.write_eeprom({"homing_offset": offset})
        return offset

    # ------------------------------------------------------------ cyclic I/O
    def read_state(self) -> ServoReading:
        """One sync read of the Present block (current/load to temperature)."""
        group = self._sync_read
        if group is None:
            raise ServoError(f"servo {self.dxl_id} on {self.port_name} is not open")
        port = self._port_handler()

        def transaction() -> tuple[list[int], int, int]:
            result = group.txPacket()
            if result != COMM_SUCCESS:
                port.is_using = False
                return [], result, 0
            # GroupSyncRead.rxPacket drops the error byte; readRx keeps it, and with it
            # the alert bit that says Hardware Error Status is set.
            data, result, error = self._packet.readRx(port, self.dxl_id, PRESENT_BLOCK_BYTES)
            return data, result, error

        data = self._call("sync read", transaction, unpack=_data_result, retries=0)
        now = time.monotonic()
        block = bytes(data)
        model = self.model

        def field(name: str) -> int:
            item = model[name]
            offset = item.address - PRESENT_BLOCK_START
            return item.decode(block[offset : offset + item.size_bytes])

        if model.has_current_sensor:
            current_a: float | None = field("present_current") * 0.00269
            load_pct: float | None = None
        else:
            current_a, load_pct = None, field("present_load") * 0.1
        return ServoReading(
            time_s=now,
            position_deg=field("present_position") * DEG_PER_PULSE,
            trajectory_deg=field("position_trajectory") * DEG_PER_PULSE,
            velocity_rpm=field("present_velocity") * VELOCITY_RPM_PER_UNIT,
            trajectory_rpm=field("velocity_trajectory") * VELOCITY_RPM_PER_UNIT,
            current_a=current_a,
            load_pct=load_pct,
            voltage_v=field("present_input_voltage") * VOLTAGE_V_PER_UNIT,
            temperature_c=float(field("present_temperature")),
            alert=self.last_alert,
        )

    def write_goal_deg(self, goal_deg: float) -> None:
        """One sync write of Goal Position (no status packet comes back)."""
        group = self._sync_write
        if group is None:
            raise ServoError(f"servo {self.dxl_id} on {self.port_name} is not open")
        item = self.model["goal_position"]
        pulses = round(goal_deg / DEG_PER_PULSE)
        data = list(item.encode(max(item.minimum, min(item.maximum, pulses))))
        if not group.changeParam(self.dxl_id, data):
            group.addParam(self.dxl_id, data)
        self._call("sync write", lambda: (0, group.txPacket(), 0), unpack=_value_result, retries=0)


def _ping_result(values: tuple[int, ...]) -> tuple[int, int, int]:
    model_number, result, error = values
    return model_number, result, error


def _value_result(values: tuple[int, ...]) -> tuple[int, int, int]:
    value, result, error = values
    return value, result, error


def _write_result(values: tuple[int, ...]) -> tuple[None, int, int]:
    result, error = values
    return None, result, error


def _data_result(values: tuple[list[int], int, int]) -> tuple[list[int], int, int]:
    return values
