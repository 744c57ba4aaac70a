"""A simulated Dynamixel X-series servo on a pseudo-terminal, speaking Protocol 2.0.

Owns the servo's side of the bus (framing, control-table access rules, status
packets, return delay and wire timing), a motor model (profile generator, position
and velocity loops, DC motor against a crank load) and fault injection for tests.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Protocol

from linkwright.rig import protocol as p
from linkwright.rig.control_table import (
    BAUD_RATES_BPS,
    HW_INPUT_VOLTAGE,
    HW_OVERHEATING,
    HW_OVERLOAD,
    MODE_CURRENT,
    MODE_CURRENT_BASED_POSITION,
    MODE_EXTENDED_POSITION,
    MODE_POSITION,
    MODE_PWM,
    MODE_VELOCITY,
    MODELS_BY_NAME,
    PULSES_PER_REV,
    PWM_UNITS_FULL_SCALE,
    VELOCITY_RPM_PER_UNIT,
    ControlItem,
    ServoModel,
)

LoadFn = Callable[[float, float], float]
"""``(crank_angle_rad, crank_velocity_rad_s) -> torque_nm`` applied to the output shaft."""

PULSES_PER_RAD = PULSES_PER_REV / (2.0 * math.pi)
PULSES_PER_S_PER_VELOCITY_UNIT = VELOCITY_RPM_PER_UNIT / 60.0 * PULSES_PER_REV
POSITION_MODES = (MODE_POSITION, MODE_EXTENDED_POSITION, MODE_CURRENT_BASED_POSITION)
WATCHDOG_MODES = (MODE_VELOCITY, *POSITION_MODES)
GOAL_ITEMS = ("goal_pwm", "goal_current", "goal_velocity", "goal_position")

_TERMIOS_BAUD = {
    getattr(termios, f"B{bps}"): bps
    for bps in BAUD_RATES_BPS.values()
    if hasattr(termios, f"B{bps}")
}


class Plant(Protocol):
    """A mechanism on the horn that steps its own physics (`sim.plant.MechanismPlant`)."""

    def step(self, torque_nm: float) -> tuple[float, float]:
        """Apply the servo's torque for one step; the crank's (angle from start, velocity)."""
        ...


@dataclass(frozen=True, slots=True)
class CrankLoad:
    """What the servo horn drives: a free crank (inertia + viscous friction) and a hook,
    or a whole mechanism.

    ``torque``: a torque the mechanism puts on the crank at a given angle and velocity
    (the angle is 0 where the servo started). ``plant``: a mechanism that steps its own
    physics at the servo's `VirtualServo.step_s` (the inertia, friction and ``torque``
    then do not apply): `sim.plant.MechanismPlant`, MuJoCo on a verified ``model.xml``.
    """

    inertia_kg_m2: float = 2.0e-4
    viscous_nm_s_per_rad: float = 0.01
    torque: LoadFn | None = None
    plant: Plant | None = None


class VirtualServo:
    """One X-series servo behind a pseudo-terminal; `port_name` is what the SDK opens.

    Runs in a background thread (`start`/`stop`, or a ``with`` block). Instructions
    from the host are executed byte-exactly as the e-manual describes; see the
    docs/guide/drive.md for what is simplified. Thread-safe inspection and fault injection:
    `read_item`, `crank_angle_deg`, `fault_no_reply`, `fault_corrupt_crc`, `fault_stale_read`,
    `fault_overload`, `fault_voltage_drop`.
    """

    step_s = 0.0005  # motor-model integration step
    max_catch_up_s = 2.0  # longer idle gaps are skipped, not integrated

    def __init__(
        self,
        model: str | ServoModel = "xm430-w350",
        dxl_id: int = 1,
        baud_bps: int = 57600,
        *,
        crank: CrankLoad | None = None,
        supply_v: float | None = None,
        ambient_c: float = 25.0,
        strict_baud: bool = True,
        boot_s: float = 0.05,
        usb_latency_ms: float = 0.0,
    ) -> None:
        if isinstance(model, str):
            if model not in MODELS_BY_NAME:
                raise ValueError(f"unknown model {model!r}; known: {', '.join(MODELS_BY_NAME)}")
            model = MODELS_BY_NAME[model]
        baud_values = {bps: value for value, bps in BAUD_RATES_BPS.items()}
        if baud_bps not in baud_values:
            raise ValueError(f"baud {baud_bps} is not an X-series rate: {sorted(baud_values)}")
        if not 0 <= dxl_id <= p.MAX_ID:
            raise ValueError(f"ID must be 0..{p.MAX_ID}, got {dxl_id}")
        self.model = model
        self.crank = crank or CrankLoad()
        self.strict_baud = strict_baud
        self.boot_s = boot_s
        self.usb_latency_s = usb_latency_ms / 1000.0
        self.ambient_c = ambient_c
        self._supply_v = model.nominal_supply_v if supply_v is None else supply_v
        self._lock = threading.RLock()
        self._memory = bytearray(model.table_size_bytes)
        self._item_at: dict[int, ControlItem] = {}
        for item in model.items:
            for address in range(item.address, item.end):
                self._item_at[address] = item
        for item in model.items:
            self._set(item, item.default)
        self._set_name("id", dxl_id)
        self._set_name("baud_rate", baud_values[baud_bps])
        # physical state, servo frame (positive = counter-clockwise seen from the horn)
        self._shaft_rad = 0.0
        self._omega_rad_s = 0.0
        self._turn_offset_pulses = 0
        self._ref_pos = 0.0
        self._ref_vel = 0.0  # pulses/s
        self._ref_acc = 0.0
        self._integral = 0.0
        self._pwm = 0.0
        self._current_a = 0.0
        self._torque_nm = 0.0
        self._temperature_c = ambient_c
        self._saturated_s = 0.0
        self._sim_time = time.monotonic()
        self._start_time = self._sim_time
        self._last_instruction = self._sim_time
        self._boot_until = 0.0
        self._pending_write: tuple[int, bytes] | None = None
        self._no_reply = False
        self._corrupt_crc = False
        # fault_stale_read: how many reads still answer with the read before's data, and it.
        self._stale_reads = 0
        self._last_read: bytes | None = None
        self._forced_errors = 0
        self._parser = p.PacketParser()
        self._master = -1
        self._slave = -1
        self._wake_r = -1
        self._wake_w = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._switch_interval_s = sys.getswitchinterval()
        self.port_name = ""
        self._reset_ram()

    # ----------------------------------------------------------------- lifecycle
    def start(self) -> VirtualServo:
        """Open the pseudo-terminal and serve it from a background thread."""
        self._master, self._slave = os.openpty()
        # Raw mode: no echo, no line discipline, so bytes pass unmodified both ways.
        tty.setraw(self._slave)
        self.port_name = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._stop.clear()
        # The SDK busy-polls the port holding the GIL; at the default 5 ms switch
        # interval this thread would answer up to 5 ms late, far above the wire time.
        self._switch_interval_s = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval_s, 0.0002))
        self._thread = threading.Thread(target=self._serve, name="virtual-servo", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the pseudo-terminal: to the host, the servo is gone."""
        self._stop.set()
        if self._wake_w >= 0:
            os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
            sys.setswitchinterval(self._switch_interval_s)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = self._wake_r = self._wake_w = -1

    def __enter__(self) -> VirtualServo:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def wait(self) -> None:
        """Block until `stop` is called (from a signal handler, say)."""
        while self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=0.2)

    # ------------------------------------------------------- inspection, faults
    @property
    def baud_bps(self) -> int:
        with self._lock:
            return BAUD_RATES_BPS[self._get_name("baud_rate")]

    def read_item(self, name: str) -> int:
        """The present value of a control-table item, as the servo holds it now."""
        with self._lock:
            self._advance(time.monotonic())
            return self._get_name(name)

    @property
    def crank_angle_deg(self) -> float:
        """Physical crank angle since the simulation started (not the servo's reading)."""
        with self._lock:
            self._advance(time.monotonic())
            return math.degrees(self._shaft_rad)

    def fault_no_reply(self, enabled: bool = True) -> None:
        """Execute instructions but send no status packets (a dead return line)."""
        with self._lock:
            self._no_reply = enabled

    def fault_corrupt_crc(self, enabled: bool = True) -> None:
        """Send every status packet with a wrong CRC."""
        with self._lock:
            self._corrupt_crc = enabled

    def fault_stale_read(self, count: int = 1) -> None:
        """Answer the next ``count`` reads with the data of the read before each, when as
        long: a late reply taken for the next request's (Protocol 2.0 replies name no
        address), as a starved or buffered line delivers it."""
        with self._lock:
            self._stale_reads = count

    def fault_overload(self) -> None:
        """Raise the overload bit in Hardware Error Status, as a jammed crank would."""
        with self._lock:
            self._forced_errors |= HW_OVERLOAD
            self._check_hardware(time.monotonic())
            self._publish()

    def fault_voltage_drop(self, supply_v: float | None = None) -> None:
        """Drop the supply (default: 10 % below Min Voltage Limit, which raises the error)."""
        with self._lock:
            if supply_v is None:
                supply_v = 0.9 * self._get_name("min_voltage_limit") / 10.0
            self._supply_v = supply_v
            self._check_hardware(time.monotonic())
            self._publish()

    def set_load(self, torque: LoadFn | None) -> None:
        """Replace the crank's load hook (e.g. a MuJoCo model of the linkage)."""
        with self._lock:
            self.crank = CrankLoad(
                self.crank.inertia_kg_m2, self.crank.viscous_nm_s_per_rad, torque
            )

    # -------------------------------------------------------------- registers
    def _get(self, item: ControlItem) -> int:
        return item.decode(self._memory[item.address : item.end])

    def _set(self, item: ControlItem, value: int) -> None:
        lo = -(1 << (8 * item.size_bytes - 1)) if item.signed else 0
        hi = (1 << (8 * item.size_bytes - (1 if item.signed else 0))) - 1
        value = max(lo, min(hi, int(value)))
        self._memory[item.address : item.end] = item.encode(value)

    def _get_name(self, name: str) -> int:
        return self._get(self.model[name])

    def _set_name(self, name: str, value: int) -> None:
        self._set(self.model[name], value)

    def _has(self, name: str) -> bool:
        return name in self.model

    def _reset_ram(self) -> None:
        """RAM at power-on or after a reboot: defaults, goals at the present state."""
        for item in self.model.items:
            if item.area == "RAM":
                self._set(item, item.default)
        self._set_name("goal_pwm", self._get_name("pwm_limit"))
        if self._has("current_limit"):
            self._set_name("goal_current", self._get_name("current_limit"))
        # The multi-turn count does not survive a reboot: Present Position restarts
        # within one turn.
        self._fold_to_one_turn()
        present = self._present_position()
        self._ref_pos = float(round(present))
        self._ref_vel = self._ref_acc = self._integral = 0.0
        self._set_name("goal_position", round(present))
        self._saturated_s = 0.0
        self._publish()

    def _direction(self) -> int:
        return -1 if self._get_name("drive_mode") & 0x01 else 1

    def _raw_pulses(self) -> float:
        return self._direction() * self._shaft_rad * PULSES_PER_RAD

    def _present_position(self) -> float:
        return self._raw_pulses() - self._turn_offset_pulses + self._get_name("homing_offset")

    def _fold_to_one_turn(self) -> None:
        raw = math.floor(self._raw_pulses())
        self._turn_offset_pulses = raw - raw % PULSES_PER_REV

    # ------------------------------------------------------------ motor model
    def _advance(self, now: float) -> None:
        """Integrate the motor model up to ``now`` and refresh the Present registers."""
        if now - self._sim_time > self.max_catch_up_s:
            self._sim_time = now - self.max_catch_up_s
        steps = int((now - self._sim_time) / self.step_s)
        if steps <= 0:
            return
        self._sim_time += steps * self.step_s
        model = self.model
        torque_on = self._get_name("torque_enable") == 1
        mode = self._get_name("operating_mode")
        direction = self._direction()
        pwm_cap = min(self._get_name("pwm_limit"), abs(self._get_name("goal_pwm")))
        pwm_cap_frac = pwm_cap / PWM_UNITS_FULL_SCALE
        goal = float(self._get_name("goal_position"))
        velocity_limit = self._get_name("velocity_limit") * PULSES_PER_S_PER_VELOCITY_UNIT
        vp = self._get_name("profile_velocity") * PULSES_PER_S_PER_VELOCITY_UNIT
        if velocity_limit > 0.0:
            vp = min(vp, velocity_limit) if vp > 0.0 else velocity_limit
        ap = self._get_name("profile_acceleration") * 214.577 / 3600.0 * PULSES_PER_REV
        kpp = self._get_name("position_p_gain") / 128.0
        kpi = self._get_name("position_i_gain") / 65536.0
        kpd = self._get_name("position_d_gain") / 16.0
        kff1 = self._get_name("feedforward_1st_gain") / 4.0
        kff2 = self._get_name("feedforward_2nd_gain") / 4.0
        kvp = self._get_name("velocity_p_gain") / 128.0
        kvi = self._get_name("velocity_i_gain") / 65536.0
        goal_velocity = self._get_name("goal_velocity") * PULSES_PER_S_PER_VELOCITY_UNIT
        current_cap_a = math.inf
        if mode in (MODE_CURRENT, MODE_CURRENT_BASED_POSITION):
            current_cap_a = abs(self._get_name("goal_current")) * 0.00269
        goal_current_a = (
            self._get_name("goal_current") * 0.00269 if self._has("goal_current") else 0.0
        )
        offset = self._get_name("homing_offset") - self._turn_offset_pulses
        stall_nm = model.stall_torque_nm
        omega0 = model.no_load_rpm * 2.0 * math.pi / 60.0
        kt = model.torque_constant_nm_per_a
        voltage_ratio = self._supply_v / model.nominal_supply_v
        inertia = model.rotor_inertia_kg_m2 + self.crank.inertia_kg_m2
        viscous = self.crank.viscous_nm_s_per_rad
        load = self.crank.torque
        plant = self.crank.plant
        dt = self.step_s
        dt_ms = dt * 1000.0
        theta, omega = self._shaft_rad, self._omega_rad_s
        ref_pos, ref_vel, ref_acc = self._ref_pos, self._ref_vel, self._ref_acc
        integral = self._integral
        u = torque_servo = current = 0.0
        saturated_steps = 0
        for _ in range(steps):
            position = direction * theta * PULSES_PER_RAD + offset
            velocity = direction * omega * PULSES_PER_RAD  # pulses/s, servo frame
            u = 0.0
            increment = 0.0  # this step's integral increment, undone when the output saturates
            if torque_on and mode in POSITION_MODES:
                distance = goal - ref_pos
                previous_vel = ref_vel
                if vp <= 0.0:
                    ref_pos, ref_vel = goal, 0.0
                else:
                    # Velocity-based profile: accelerate at ap to vp, brake at ap so as
                    # to stop on the goal; a new goal re-plans from the present state.
                    speed = vp if ap <= 0.0 else min(vp, math.sqrt(2.0 * ap * abs(distance)))
                    target = math.copysign(speed, distance)
                    if ap <= 0.0:
                        ref_vel = target
                    else:
                        ref_vel += max(-ap * dt, min(ap * dt, target - ref_vel))
                    step = ref_vel * dt
                    if abs(step) >= abs(distance) or distance == 0.0:
                        ref_pos, ref_vel = goal, 0.0
                    else:
                        ref_pos += step
                ref_acc = (ref_vel - previous_vel) / dt
                error = ref_pos - position
                increment = error * dt_ms
                integral += increment
                pwm_units = (
                    kpp * error
                    + kpi * integral
                    + kpd * (ref_vel - velocity) / 1000.0
                    + kff1 * ref_vel / 1000.0
                    + kff2 * ref_acc / 1.0e6
                )
                u = pwm_units / PWM_UNITS_FULL_SCALE
            elif torque_on and mode == MODE_VELOCITY:
                previous_vel = ref_vel
                if ap <= 0.0:
                    ref_vel = goal_velocity
                else:
                    ref_vel += max(-ap * dt, min(ap * dt, goal_velocity - ref_vel))
                ref_acc = (ref_vel - previous_vel) / dt
                error_units = (ref_vel - velocity) / PULSES_PER_S_PER_VELOCITY_UNIT
                increment = error_units * dt_ms
                integral += increment
                # feed-forward of the back-EMF keeps the simplified velocity loop quick
                u = (kvp * error_units + kvi * integral) / PWM_UNITS_FULL_SCALE + (
                    ref_vel / PULSES_PER_RAD / omega0 / voltage_ratio
                )
            elif torque_on and mode == MODE_PWM:
                u = self._get_name("goal_pwm") / PWM_UNITS_FULL_SCALE
            elif torque_on and mode == MODE_CURRENT:
                wanted_nm = goal_current_a * kt
                u = (wanted_nm / stall_nm + velocity / PULSES_PER_RAD / omega0) / voltage_ratio
            if abs(u) >= pwm_cap_frac:
                u = math.copysign(pwm_cap_frac, u)
                saturated_steps += 1
                integral -= increment  # anti-windup
            if torque_on:
                # DC motor at the output shaft: torque falls linearly from stall to no-load speed.
                omega_servo = velocity / PULSES_PER_RAD
                torque_servo = stall_nm * (u * voltage_ratio - omega_servo / omega0)
                current = torque_servo / kt
                if abs(current) > current_cap_a:
                    current = math.copysign(current_cap_a, current)
                    torque_servo = current * kt
            else:
                torque_servo = current = 0.0  # windings open: the crank coasts
            if plant is not None:
                theta, omega = plant.step(direction * torque_servo)
                continue
            external = load(theta, omega) if load is not None else 0.0
            alpha = (direction * torque_servo + external - viscous * omega) / inertia
            omega += alpha * dt
            theta += omega * dt
        self._shaft_rad, self._omega_rad_s = theta, omega
        self._ref_pos, self._ref_vel, self._ref_acc = ref_pos, ref_vel, ref_acc
        self._integral = integral
        self._pwm, self._current_a, self._torque_nm = u, current, torque_servo
        elapsed = steps * dt
        # first-order thermal model: continuous stall current heats it ~60 K above ambient
        heating = 60.0 / (model.stall_current_a**2 * 300.0)
        self._temperature_c += elapsed * (
            (self.ambient_c - self._temperature_c) / 300.0 + heating * current * current
        )
        stalled = abs(omega) < 0.1 * omega0
        if torque_on and saturated_steps == steps and stalled:
            self._saturated_s += elapsed
        else:
            self._saturated_s = 0.0
        self._check_hardware(now)
        self._publish()

    def _check_hardware(self, now: float) -> None:
        errors = self._forced_errors
        voltage_units = round(self._supply_v * 10.0)
        if not (
            self._get_name("min_voltage_limit")
            <= voltage_units
            <= self._get_name("max_voltage_limit")
        ):
            errors |= HW_INPUT_VOLTAGE
        if self._temperature_c > self._get_name("temperature_limit"):
            errors |= HW_OVERHEATING
        if self._saturated_s > 1.5:  # "persistent load that exceeds maximum output"
            errors |= HW_OVERLOAD
        if errors:
            status = self._get_name("hardware_error_status") | errors
            self._set_name("hardware_error_status", status)
            if status & self._get_name("shutdown"):
                self._set_name("torque_enable", 0)
        torque_on = self._get_name("torque_enable") == 1
        watchdog = self._get_name("bus_watchdog")
        if (
            watchdog > 0
            and torque_on
            and self._get_name("operating_mode") in WATCHDOG_MODES
            and now - self._last_instruction > watchdog * 0.020
        ):
            # The watchdog stops the servo with infinite deceleration and locks the goals.
            self._set_name("bus_watchdog", -1)
            present = round(self._present_position())
            self._set_name("goal_position", present)
            self._set_name("goal_velocity", 0)
            self._ref_pos, self._ref_vel = float(present), 0.0

    def _publish(self) -> None:
        """Write the model state into the read-only Present registers."""
        present = self._present_position()
        velocity = self._direction() * self._omega_rad_s * PULSES_PER_RAD
        velocity_units = round(velocity / PULSES_PER_S_PER_VELOCITY_UNIT)
        self._set_name("present_position", round(present))
        self._set_name("present_velocity", velocity_units)
        self._set_name("present_pwm", round(self._pwm * PWM_UNITS_FULL_SCALE))
        if self.model.has_current_sensor:
            self._set_name("present_current", round(self._current_a / 0.00269))
        else:
            self._set_name(
                "present_load", round(self._torque_nm / self.model.stall_torque_nm * 1000)
            )
        self._set_name("position_trajectory", round(self._ref_pos))
        self._set_name("velocity_trajectory", round(self._ref_vel / PULSES_PER_S_PER_VELOCITY_UNIT))
        self._set_name("present_input_voltage", round(self._supply_v * 10.0))
        self._set_name("present_temperature", round(self._temperature_c))
        self._set_name("realtime_tick", int((self._sim_time - self._start_time) * 1000) % 32768)
        goal = self._get_name("goal_position")
        profiling = self._get_name("torque_enable") == 1 and (
            self._ref_pos != goal or self._ref_vel != 0.0
        )
        moving = profiling or abs(velocity_units) > self._get_name("moving_threshold")
        self._set_name("moving", int(moving))
        status = (0x02 if profiling else 0) | (0x01 if abs(goal - present) < 20 else 0)
        self._set_name("moving_status", status)

    # --------------------------------------------------------------- the bus
    def _host_baud_ok(self) -> bool:
        if not self.strict_baud:
            return True
        try:
            speed = termios.tcgetattr(self._master)[4]
        except termios.error:
            return True
        # A host at another rate would see (and send) garbage: the servo hears nothing.
        return _TERMIOS_BAUD.get(speed) == BAUD_RATES_BPS[self._get_name("baud_rate")]

    def _serve(self) -> None:
        wire_free_at = 0.0
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [], 0.005)
            except (OSError, ValueError):
                return
            now = time.monotonic()
            with self._lock:
                self._advance(now)
            if self._master not in ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            if not self._host_baud_ok():
                self._parser.clear()
                continue
            for packet in self._parser.feed(data):
                with self._lock:
                    baud = BAUD_RATES_BPS[self._get_name("baud_rate")]
                    byte_s = 10.0 / baud  # 8N1: start + 8 data + stop bits
                    wire_free_at = max(wire_free_at, now) + packet.size_bytes * byte_s
                    self._advance(time.monotonic())
                    reply, after = self._handle(packet, wire_free_at)
                    delay_s = self._get_name("return_delay_time") * 2e-6
                if reply:
                    wire_free_at += delay_s + len(reply) * byte_s
                    _sleep_until(wire_free_at + self.usb_latency_s)
                    try:
                        os.write(self._master, reply)
                    except OSError:
                        return
                if after is not None:
                    with self._lock:
                        after()

    def _handle(
        self, packet: p.Packet, now: float
    ) -> tuple[bytes | None, Callable[[], None] | None]:
        """Execute one instruction packet; the reply (if any) and what to do after sending it."""
        # Any instruction on the bus feeds the watchdog: the manual defines communication
        # as "all the Instruction Packet".
        self._last_instruction = now
        own_id = self._get_name("id")
        unicast = packet.dxl_id == own_id
        if not (unicast or packet.dxl_id == p.BROADCAST_ID) or now < self._boot_until:
            return None, None
        if not packet.crc_ok:
            return (self._status(p.ERR_CRC, packet.instruction) if unicast else None), None
        inst, params = packet.instruction, packet.params
        if inst == p.INST_PING:
            model = self._get_name("model_number")
            data = bytes([model & 0xFF, model >> 8, self._get_name("firmware_version")])
            return self._status(0, inst, data), None
        if inst == p.INST_READ:
            if not unicast:
                return None, None
            if len(params) != 4:
                return self._status(p.ERR_INSTRUCTION, inst), None
            address, length = _u16(params, 0), _u16(params, 2)
            error, data = self._read(address, length)
            last, self._last_read = self._last_read, data
            if self._stale_reads and last is not None and len(last) == len(data):
                self._stale_reads -= 1
                data = last
            return self._status(error, inst, data), None
        if inst in (p.INST_WRITE, p.INST_REG_WRITE):
            if len(params) < 3:
                return (self._status(p.ERR_INSTRUCTION, inst) if unicast else None), None
            address, data = _u16(params, 0), bytes(params[2:])
            error = self._check_write(address, data)
            if error == 0:
                if inst == p.INST_WRITE:
                    after = self._apply_write(address, data)
                else:
                    self._pending_write = (address, data)
                    self._set_name("registered_instruction", 1)
                    after = None
            else:
                after = None
            return (self._status(error, inst) if unicast else None), after
        if inst == p.INST_ACTION:
            if self._pending_write is None:
                return (self._status(p.ERR_INSTRUCTION, inst) if unicast else None), None
            address, data = self._pending_write
            self._pending_write = None
            self._set_name("registered_instruction", 0)
            after = (
                self._apply_write(address, data) if self._check_write(address, data) == 0 else None
            )
            return (self._status(0, inst) if unicast else None), after
        if inst == p.INST_SYNC_READ:
            if unicast or len(params) < 5:
                return None, None
            address, length = _u16(params, 0), _u16(params, 2)
            if own_id not in params[4:]:
                return None, None
            error, data = self._read(address, length)
            return self._status(error, inst, data), None
        if inst == p.INST_SYNC_WRITE:
            if unicast or len(params) < 4:
                return None, None
            address, length = _u16(params, 0), _u16(params, 2)
            body = params[4:]
            after = None
            for start in range(0, len(body) - length, length + 1):
                if body[start] == own_id:
                    data = bytes(body[start + 1 : start + 1 + length])
                    if len(data) == length and self._check_write(address, data) == 0:
                        after = self._apply_write(address, data)
            return None, after
        if inst == p.INST_REBOOT:
            return (self._status(0, inst) if unicast else None), self._reboot
        if inst == p.INST_FACTORY_RESET:
            option = params[0] if params else 0xFF
            return (self._status(0, inst) if unicast else None), lambda: self._factory_reset(option)
        if inst == p.INST_CLEAR:
            if bytes(params) != b"\x01\x44\x58\x4c\x22":
                return (self._status(p.ERR_DATA_RANGE, inst) if unicast else None), None
            if self._get_name("moving"):
                return (self._status(p.ERR_RESULT_FAIL, inst) if unicast else None), None
            self._fold_to_one_turn()
            self._publish()
            return (self._status(0, inst) if unicast else None), None
        return (self._status(p.ERR_INSTRUCTION, inst) if unicast else None), None

    def _status(self, error: int, instruction: int, data: bytes = b"") -> bytes | None:
        level = self._get_name("status_return_level")
        needed = (
            0
            if instruction == p.INST_PING
            else (1 if instruction in (p.INST_READ, p.INST_SYNC_READ) else 2)
        )
        if level < needed or self._no_reply:
            return None
        if self._get_name("hardware_error_status"):
            error |= p.ERR_ALERT
        packet = p.encode_status(self._get_name("id"), error, data)
        if self._corrupt_crc:
            packet = packet[:-1] + bytes([packet[-1] ^ 0x5A])
        return packet

    def _read(self, address: int, length: int) -> tuple[int, bytes]:
        if length == 0:
            return p.ERR_DATA_LENGTH, b""
        if address + length > len(self._memory):
            return p.ERR_ACCESS, b""
        return 0, bytes(self._memory[address : address + length])

    def _check_write(self, address: int, data: bytes) -> int:
        """The status error a write would get (0 when it is accepted), without applying it."""
        end = address + len(data)
        if end > len(self._memory) or not data:
            return p.ERR_ACCESS if data else p.ERR_DATA_LENGTH
        torque_on = self._get_name("torque_enable") == 1
        position = address
        while position < end:
            item = self._item_at.get(position)
            if item is None:
                position += 1  # reserved byte: ignored
                continue
            if item.address != position or item.end > end:
                return p.ERR_DATA_LENGTH
            if item.access == "R":
                return p.ERR_ACCESS
            if item.area == "EEPROM" and torque_on:
                return p.ERR_ACCESS
            value = item.decode(data[position - address : item.end - address])
            if not item.accepts(value):
                return p.ERR_DATA_RANGE
            error = self._check_limits(item, value)
            if error:
                return error
            position = item.end
        return 0

    def _check_limits(self, item: ControlItem, value: int) -> int:
        name = item.name
        if name in GOAL_ITEMS and self._get_name("bus_watchdog") == -1:
            return p.ERR_DATA_RANGE  # the goals are read-only until the watchdog is cleared
        if name == "torque_enable" and value == 1 and self._get_name("hardware_error_status"):
            return p.ERR_RESULT_FAIL  # only a reboot re-enables torque after a shutdown
        limits = {
            "goal_pwm": "pwm_limit",
            "goal_current": "current_limit",
            "goal_velocity": "velocity_limit",
            "profile_velocity": "velocity_limit",
        }
        if name in limits and abs(value) > self._get_name(limits[name]):
            return p.ERR_DATA_LIMIT
        in_one_turn = (
            self._get_name("min_position_limit") <= value <= self._get_name("max_position_limit")
        )
        # Min/Max Position Limit bound the goal in (single-turn) position mode only
        single_turn = self._get_name("operating_mode") == MODE_POSITION
        if name == "goal_position" and single_turn and not in_one_turn:
            return p.ERR_DATA_LIMIT
        return 0

    def _apply_write(self, address: int, data: bytes) -> Callable[[], None] | None:
        after: Callable[[], None] | None = None
        position = address
        while position < address + len(data):
            item = self._item_at.get(position)
            if item is None:
                position += 1
                continue
            value = item.decode(data[position - address : item.end - address])
            old = self._get(item)
            if item.name == "baud_rate":
                # The reply still goes out at the old rate; the new one applies after it.
                after = _setter(self, item, value)
            else:
                self._set(item, value)
            self._after_change(item.name, old, value)
            position = item.end
        self._publish()
        return after

    def _after_change(self, name: str, old: int, new: int) -> None:
        if name == "torque_enable" and new == 1 and old == 0:
            if self._get_name("operating_mode") == MODE_POSITION:
                self._fold_to_one_turn()
            present = round(self._present_position())
            self._set_name("goal_position", present)
            self._ref_pos, self._ref_vel, self._integral = float(present), 0.0, 0.0
        elif name == "operating_mode" and new == MODE_POSITION:
            self._fold_to_one_turn()
        elif name == "homing_offset":
            shift = new - old
            self._ref_pos += shift
            self._set_name("goal_position", self._get_name("goal_position") + shift)

    def _reboot(self) -> None:
        self._boot_until = time.monotonic() + self.boot_s
        self._pending_write = None
        self._forced_errors = 0
        self._reset_ram()

    def _factory_reset(self, option: int) -> None:
        keep = {0x01: ("id",), 0x02: ("id", "baud_rate")}.get(option, ())
        kept = {name: self._get_name(name) for name in keep}
        for item in self.model.items:
            if item.area == "EEPROM" and item.access == "RW":
                self._set(item, item.default)
        for name, value in kept.items():
            self._set_name(name, value)
        self._reboot()


def _setter(servo: VirtualServo, item: ControlItem, value: int) -> Callable[[], None]:
    def apply() -> None:
        servo._set(item, value)
        servo._parser.clear()

    return apply


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | (data[offset + 1] << 8)


def _sleep_until(deadline: float) -> None:
    remaining = deadline - time.monotonic()
    if remaining > 0.0:
        time.sleep(remaining)


# ---------------------------------------------------------------- stand-alone
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``virtual-servo`` command-line options (shared with ``python -m``)."""
    from linkwright.flags import renamed

    servo = parser.add_argument(
        "--servo",
        dest="model",
        metavar="MODEL",
        default="xm430-w350",
        choices=sorted(MODELS_BY_NAME),
        help=f"the model to be, one of {', '.join(sorted(MODELS_BY_NAME))} (default xm430-w350)",
    )
    renamed(parser, "--model", servo)
    parser.add_argument(
        "--id", type=int, default=1, dest="dxl_id", metavar="ID", help="servo ID (default 1)"
    )
    parser.add_argument(
        "--baud",
        type=int,
        default=57600,
        choices=sorted(BAUD_RATES_BPS.values()),
        help="bps (default 57600)",
    )
    parser.add_argument(
        "--mechanism",
        metavar="OUT",
        help="drive the mechanism of OUT/model.xml (written by `linkwright verify`) in "
        "MuJoCo: its inertia, gravity and collisions load the servo",
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND@SECONDS",
        help="inject a fault after a delay: no-reply, corrupt-crc, overload, voltage-drop "
        "(e.g. overload@5); repeatable",
    )


FAULT_KINDS = ("no-reply", "corrupt-crc", "overload", "voltage-drop")


def parse_fault(text: str) -> tuple[str, float]:
    """``'overload@2.5'`` -> ``('overload', 2.5)``; raises ValueError naming what is allowed."""
    kind, _, after = text.partition("@")
    if kind not in FAULT_KINDS:
        raise ValueError(f"unknown fault {kind!r}; expected one of {', '.join(FAULT_KINDS)}")
    try:
        seconds = float(after) if after else 0.0
    except ValueError:
        raise ValueError(f"fault delay {after!r} is not a number of seconds") from None
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f"fault delay must be >= 0 s, got {after!r}")
    return kind, seconds


def schedule_fault(servo: VirtualServo, kind: str, after_s: float) -> threading.Timer:
    """Inject ``kind`` (one of `FAULT_KINDS`) into ``servo`` after ``after_s`` seconds."""
    actions: dict[str, Callable[[], None]] = {
        "no-reply": servo.fault_no_reply,
        "corrupt-crc": servo.fault_corrupt_crc,
        "overload": servo.fault_overload,
        "voltage-drop": servo.fault_voltage_drop,
    }
    timer = threading.Timer(after_s, actions[kind])
    timer.daemon = True
    timer.start()
    return timer


def mechanism_load(args: argparse.Namespace) -> CrankLoad | None:
    """The ``--mechanism`` option's load: MuJoCo on ``OUT/model.xml``, or None."""
    if not args.mechanism:
        return None
    from linkwright.sim.plant import MechanismPlant  # MuJoCo only when a mechanism is asked for

    plant = MechanismPlant(Path(args.mechanism) / "model.xml", VirtualServo.step_s)
    return CrankLoad(plant=plant)


def serve_forever(servo: VirtualServo, faults: list[tuple[str, float]]) -> None:
    """Start ``servo``, print its port (first stdout line), serve until SIGINT/SIGTERM."""

    def on_signal(signum: int, frame: object) -> None:
        servo.stop()

    servo.start()
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(servo.port_name, flush=True)
        for kind, after_s in faults:
            schedule_fault(servo, kind, after_s)
        servo.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        servo.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m linkwright.rig.virtual_servo", description=__doc__
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        faults = [parse_fault(text) for text in args.fault]
        servo = VirtualServo(args.model, args.dxl_id, args.baud, crank=mechanism_load(args))
    except ValueError as exc:
        print(f"virtual-servo: {exc}", file=sys.stderr)
        return 2
    serve_forever(servo, faults)
    return 0


if __name__ == "__main__":
    sys.exit(main())
