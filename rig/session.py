"""A bench run: set the servo up, play a `CrankPlan` on it, watch it, stop it safely.

Owns the run's safety checks (following error, stall at the torque limit, hardware
error, supply voltage, lost communication, Ctrl-C), the stop action (torque off, or
hold), and the run's records: ``OUT/rig/<timestamp>.csv`` flushed row by row and a
``<timestamp>.json`` summary beside it, both written whatever happens.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import TextIO

import numpy as np

from linkwright.rig.control_table import (
    HW_INPUT_VOLTAGE,
    MODE_EXTENDED_POSITION,
    PWM_UNITS_FULL_SCALE,
    VELOCITY_RPM_PER_UNIT,
    VOLTAGE_V_PER_UNIT,
    ServoModel,
    describe_hardware_error,
)
from linkwright.rig.driver import ServoBus, ServoReading
from linkwright.rig.errors import (
    CommunicationError,
    HardwareFaultError,
    PortLostError,
    ServoError,
)
from linkwright.rig.torque import (
    BoolArray,
    PredictedTorque,
    TorqueComparison,
    compare,
    measured_torque_nm,
)
from linkwright.rig.trajectory import (
    CrankPlan,
    Move,
    Profile,
    profile_acceleration_units,
    profile_velocity_units,
)
from linkwright.synthesis.errors import HungUp, InputError, Terminated

LOG_COLUMNS = (
    "time_s",
    "cycle",
    "phase",
    "pose_index",
    "goal_deg",
    "trajectory_deg",
    "present_deg",
    "crank_deg",
    "following_error_deg",
    "velocity_rpm",
    "current_a",
    "load_pct",
    "voltage_v",
    "temperature_c",
)


@dataclass(frozen=True, slots=True)
class DriveOptions:
    """How to drive: speeds, limits and what to do when it stops. See ``linkwright drive -h``."""

    cycles: int = 1
    speed_rpm: float = 10.0
    dwell_s: float = 0.5
    accel_rpm_per_s: float = 60.0
    torque_limit_pct: float = 50.0
    max_following_error_deg: float = 15.0
    max_missed_replies: int = 3
    rate_hz: float = 100.0
    hold_on_stop: bool = False
    bus_watchdog_ms: int = 500
    settle_deg: float = 1.0
    settle_rpm: float = 2.0
    lost_after_s: float = 0.25
    settle_timeout_s: float = 2.0
    stall_s: float = 0.3
    reverse: bool = False

    def profile(self) -> Profile:
        """The profile the servo will run, from the register values it will be given."""
        return Profile.from_units(
            profile_velocity_units(self.speed_rpm), profile_acceleration_units(self.accel_rpm_per_s)
        )


@dataclass(frozen=True, slots=True)
class RunResult:
    """What a run did. ``reason`` is the one line the command line prints."""

    completed: bool
    reason: str
    log_path: Path
    summary_path: Path
    samples: int
    duration_s: float
    loop_rate_hz: float
    max_following_error_deg: float
    torque: TorqueComparison | None = None
    stop_s: float = 0.0  # when the loop ended, from the start of the run
    exit_status: int = 1  # the command's when it did not complete (a signal's: 130, 143, 129)


def new_log_paths(out_dir: Path) -> tuple[Path, Path]:
    """``OUT/rig/<timestamp>.csv`` and ``.json``, never overwriting an earlier run."""
    log_dir = out_dir / "rig"
    stamp = datetime.now().strftime("%Y%m%dT%H%M%S")
    stem, n = stamp, 1
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        while (log_dir / f"{stem}.csv").exists():
            n += 1
            stem = f"{stamp}-{n}"
        # Made now, before any servo is touched: a folder the log cannot go to stops the
        # run here, not after the torque is on.
        (log_dir / f"{stem}.csv").open("x").close()
    except OSError as exc:
        raise InputError(
            str(log_dir), None, f"cannot write the run's log there ({exc.strerror or exc})"
        ) from exc
    return log_dir / f"{stem}.csv", log_dir / f"{stem}.json"


class RunLog:
    """The CSV log of a run, one row per control cycle, flushed as it goes."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: TextIO = path.open("w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(LOG_COLUMNS)
        self._file.flush()
        self.rows = 0

    def write(self, values: dict[str, object]) -> None:
        self._writer.writerow(
            ["" if values.get(c) is None else _cell(values[c]) for c in LOG_COLUMNS]
        )
        # flushed every row: a crash or a pulled cable must not lose the end of the log
        self._file.flush()
        self.rows += 1

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def count_rows(self) -> int:
        """The rows in the closed file: what the summary reports. ``rows`` may be one short
        of it: a Ctrl-C or SIGTERM raised between a row's write and its count (seen on a
        loaded machine) leaves the row in the file, flushed when it closes."""
        with self.path.open(newline="") as f:
            return sum(1 for _ in csv.reader(f)) - 1

    def __enter__(self) -> RunLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4f}"
    return str(value)


def prepare_servo(
    servo: ServoBus,
    options: DriveOptions,
    *,
    calibrate: Callable[[], None] | None,
    keep_homing: bool = False,
    clear_errors: bool = False,
) -> None:
    """Configure the servo for a run and home it; torque is on when this returns.

    ``calibrate`` is called with the torque off, before homing: it returns once the
    crank is at the first pose (the user confirmed). With ``keep_homing`` the homing
    offset a previous calibration stored in the servo's EEPROM is kept.
    """
    model = servo.model
    status = servo.hardware_error()
    if status:
        if not clear_errors:
            raise HardwareFaultError(
                f"servo {servo.dxl_id} reports {describe_hardware_error(status)} (Hardware Error "
                f"Status 0x{status:02x}); remove the cause, then run with --clear-errors "
                "to reboot it"
            )
        servo.clear_hardware_error()
    check_speed(model, options)
    servo.set_bus_watchdog_ms(0)  # a watchdog error from an earlier run locks the goals
    servo.set_torque(False)
    drive_mode = servo.read("drive_mode")
    servo.write_eeprom(
        {
            # extended position: the crank may turn more than once, and the servo
            # counts turns instead of wrapping at 4096
            "operating_mode": MODE_EXTENDED_POSITION,
            "drive_mode": (drive_mode & ~0x01) | (0x01 if options.reverse else 0),
            # shut down on an input voltage error too (not in the factory Shutdown)
            "shutdown": servo.read("shutdown") | HW_INPUT_VOLTAGE,
            # Current Limit only acts in the current-based modes; in extended position
            # the PWM limit is what caps the torque (at stall, torque ~ PWM duty).
            "pwm_limit": round(options.torque_limit_pct / 100.0 * PWM_UNITS_FULL_SCALE),
        }
    )
    if not keep_homing:
        if calibrate is not None:
            calibrate()
        servo.home_here()
    servo.write("profile_velocity", profile_velocity_units(options.speed_rpm))
    servo.write("profile_acceleration", profile_acceleration_units(options.accel_rpm_per_s))
    servo.set_bus_watchdog_ms(options.bus_watchdog_ms)
    servo.set_torque(True)


def check_speed(model: ServoModel, options: DriveOptions) -> None:
    """Refuse a speed the servo cannot reach under the torque limit, or its velocity limit."""
    reachable_rpm = 0.9 * options.torque_limit_pct / 100.0 * model.no_load_rpm
    if options.speed_rpm > reachable_rpm:
        raise InputError(
            "--speed-rpm",
            None,
            f"{options.speed_rpm:g} rpm is more than an {model.name} reaches at "
            f"--torque-limit-pct {options.torque_limit_pct:g} (about {reachable_rpm:.0f} rpm); "
            "lower the speed or raise the limit",
        )


def drive(
    servo: ServoBus,
    plan: CrankPlan,
    options: DriveOptions,
    log_path: Path,
    summary_path: Path,
    *,
    prediction: PredictedTorque | None = None,
) -> RunResult:
    """Play ``plan`` on a prepared servo (see `prepare_servo`) and stop it safely.

    Never raises for a stop: a stopped run is a `RunResult` with ``completed`` False
    and the reason; the log and the summary are written in every case.
    """
    model = servo.model
    min_voltage_v = servo.read("min_voltage_limit") * VOLTAGE_V_PER_UNIT
    monitor = _Monitor(model, options, min_voltage_v)
    run = _Run(plan, options)
    start = time.monotonic()
    why = ""
    exit_status = 1
    completed = False
    with RunLog(log_path) as log:
        try:
            completed, why = _loop(servo, run, monitor, log, start)
        except HungUp:
            why, exit_status = "hung up (SIGHUP)", 129
        except Terminated:
            why, exit_status = "terminated (SIGTERM)", 143
        except KeyboardInterrupt:
            why, exit_status = "interrupted (Ctrl-C)", 130
        stop_s = time.monotonic() - start
        action = _stop(servo, options, port_lost=monitor.port_lost)
        duration = time.monotonic() - start
    samples = log.count_rows()
    torque = None
    if prediction is not None and monitor.crank_deg:
        torque = compare(
            prediction,
            np.asarray(monitor.crank_deg),
            np.asarray(monitor.torque_nm),
            monitor.cruising(),
        )
    rate = samples / duration if duration > 0 else 0.0
    head = "completed" if completed else "stopped"
    reason = f"{head}: {why}; {action}; log {log_path}"
    result = RunResult(
        completed,
        reason,
        log_path,
        summary_path,
        samples,
        duration,
        rate,
        monitor.max_following_error_deg,
        torque,
        stop_s,
        exit_status,
    )
    _write_summary(result, servo, plan, options)
    return result


@dataclass
class _Run:
    """Where the run is in its plan."""

    plan: CrankPlan
    options: DriveOptions
    index: int = 0
    phase: str = "move"
    phase_start: float = 0.0

    @property
    def move(self) -> Move:
        return self.plan.moves[self.index]

    @property
    def cycle(self) -> int:
        per_cycle = len(self.plan.moves) // self.plan.cycles
        return self.index // per_cycle + 1


# Readings this long after the profile reaches its top speed, with the crank turning at
# it, are compared with verify's torque: the position loop has settled from the ramp.
CRUISE_SETTLE_S = 0.3
CRUISE_RPM_TOL = 2 * VELOCITY_RPM_PER_UNIT


@dataclass
class _Monitor:
    """The safety checks, fed one reading per cycle."""

    model: ServoModel
    options: DriveOptions
    min_voltage_v: float
    max_following_error_deg: float = 0.0
    stalled_since: float | None = None
    missed: int = 0
    port_lost: bool = False
    crank_deg: list[float] = field(default_factory=list)
    torque_nm: list[float] = field(default_factory=list)
    time_s: list[float] = field(default_factory=list)
    profile_rpm: list[float] = field(default_factory=list)
    velocity_rpm: list[float] = field(default_factory=list)

    def note_torque(self, crank_deg: float, reading: ServoReading) -> None:
        """Record the crank torque of one reading during a move, when, and the profile's
        speed then (`cruising` picks the readings to compare with verify's prediction)."""
        self.crank_deg.append(crank_deg)
        self.torque_nm.append(measured_torque_nm(self.model, reading.current_a, reading.load_pct))
        self.time_s.append(reading.time_s)
        self.profile_rpm.append(reading.trajectory_rpm)
        self.velocity_rpm.append(reading.velocity_rpm)

    def cruising(self) -> BoolArray:
        """``(n,)`` the readings taken while the profile held its top speed, had held it
        for `CRUISE_SETTLE_S`, and the crank turned at it (within `CRUISE_RPM_TOL`): there
        the servo's own rotor takes no torque (on a ramp it takes most: 0.045 kg m^2 at
        60 rpm/s is 0.28 N m, and the position loop rings after it), so the measured torque
        is the mechanism's, comparable with verify's at any speed profile."""
        t = np.asarray(self.time_s)
        top = VELOCITY_RPM_PER_UNIT * profile_velocity_units(self.options.speed_rpm)
        at_top = np.abs(np.abs(np.asarray(self.profile_rpm)) - top) < 0.5 * VELOCITY_RPM_PER_UNIT
        turning = np.abs(np.abs(np.asarray(self.velocity_rpm)) - top) <= CRUISE_RPM_TOL
        keep = np.zeros(t.size, dtype=bool)
        since: float | None = None
        for i in range(t.size):
            since = (t[i] if since is None else since) if at_top[i] else None
            keep[i] = since is not None and t[i] - since >= CRUISE_SETTLE_S and turning[i]
        return keep

    def check(self, servo: ServoBus, reading: ServoReading) -> str | None:
        """The reason to stop now, or None."""
        if reading.alert:
            try:
                status = servo.hardware_error()
                detail = f"{describe_hardware_error(status)} (Hardware Error Status 0x{status:02x})"
            except ServoError as exc:
                detail = f"a hardware error (its status could not be read: {exc})"
            return f"servo {servo.dxl_id} reports {detail}"
        if reading.voltage_v < self.min_voltage_v:
            return (
                f"supply voltage {reading.voltage_v:.1f} V is below the servo's minimum "
                f"{self.min_voltage_v:.1f} V"
            )
        error = abs(reading.position_deg - reading.trajectory_deg)
        self.max_following_error_deg = max(self.max_following_error_deg, error)
        if error > self.options.max_following_error_deg:
            return (
                f"following error {error:.1f} deg exceeds the "
                f"{self.options.max_following_error_deg:g} deg limit"
            )
        # At the PWM cap the current tops out near the same fraction of stall current,
        # so a reading held near it means the crank is not turning: jammed.
        fraction = self.options.torque_limit_pct / 100.0
        if reading.current_a is not None:
            limit = fraction * self.model.stall_current_a
            level, unit = abs(reading.current_a), "A"
        else:
            limit = fraction * 100.0
            level, unit = abs(reading.load_pct or 0.0), "%"
        if level >= 0.9 * limit:
            if self.stalled_since is None:
                self.stalled_since = reading.time_s
            elif reading.time_s - self.stalled_since >= self.options.stall_s:
                return (
                    f"load at the torque limit ({level:.2f} {unit}, limit {limit:.2f} {unit}) "
                    f"for {self.options.stall_s:g} s: is the crank jammed?"
                )
        else:
            self.stalled_since = None
        return None


def _loop(
    servo: ServoBus, run: _Run, monitor: _Monitor, log: RunLog, start: float
) -> tuple[bool, str]:
    options = run.options
    period_s = 1.0 / options.rate_hz if options.rate_hz > 0 else 0.0
    moves = run.plan.moves
    run.phase_start = start
    last_good = start
    while True:
        cycle_start = time.monotonic()
        move = moves[run.index]
        try:
            reading = servo.read_state()
            monitor.missed = 0
            last_good = cycle_start
        except PortLostError as exc:
            monitor.port_lost = True
            return False, f"lost communication: {exc}"
        except CommunicationError as exc:
            monitor.missed += 1
            silent = time.monotonic() - last_good
            # both a count and a time: one slow reply on a loaded host is not a lost bus
            if monitor.missed >= options.max_missed_replies and silent >= options.lost_after_s:
                return False, f"lost communication for {silent:.2f} s: {exc}"
            reading = None
        if reading is not None:
            crank = run.plan.crank_deg(reading.position_deg)
            log.write(
                {
                    "time_s": reading.time_s - start,
                    "cycle": run.cycle,
                    "phase": run.phase,
                    "pose_index": move.pose_index,
                    "goal_deg": move.target_deg,
                    "trajectory_deg": reading.trajectory_deg,
                    "present_deg": reading.position_deg,
                    "crank_deg": crank,
                    "following_error_deg": reading.position_deg - reading.trajectory_deg,
                    "velocity_rpm": reading.velocity_rpm,
                    "current_a": reading.current_a,
                    "load_pct": reading.load_pct,
                    "voltage_v": reading.voltage_v,
                    "temperature_c": reading.temperature_c,
                }
            )
            if run.phase == "move":
                monitor.note_torque(crank, reading)
            stop = monitor.check(servo, reading)
            if stop is not None:
                return False, f"{stop} at t={reading.time_s - start:.2f} s (pose {move.pose_index})"
            now = reading.time_s
            if run.phase == "move":
                arrived = (
                    abs(reading.trajectory_deg - move.target_deg) < 0.05
                    and abs(reading.position_deg - move.target_deg) <= options.settle_deg
                    and abs(reading.velocity_rpm) <= options.settle_rpm
                )
                if arrived:
                    run.phase, run.phase_start = "dwell", now
                elif now - run.phase_start > move.duration_s + options.settle_timeout_s:
                    if _watchdog_fired(servo):
                        return False, (
                            f"the servo's bus watchdog stopped it: the host sent nothing for "
                            f"{options.bus_watchdog_ms} ms (pose {move.pose_index})"
                        )
                    return False, (
                        f"the crank did not reach pose {move.pose_index} "
                        f"({move.target_deg:.1f} deg) within {move.duration_s:.1f} s + "
                        f"{options.settle_timeout_s:g} s (at {reading.position_deg:.1f} deg)"
                    )
            if run.phase == "dwell" and now - run.phase_start >= move.dwell_s:
                if run.index + 1 == len(moves):
                    poses = run.plan.pose_angles_deg.shape[0]
                    return True, (
                        f"{run.plan.cycles} cycle(s) through {poses} poses in "
                        f"{now - start:.1f} s, max following error "
                        f"{monitor.max_following_error_deg:.1f} deg"
                    )
                run.index += 1
                run.phase, run.phase_start = "move", now
                move = moves[run.index]
        try:
            # one write per cycle, even when the goal is unchanged: it feeds the watchdog
            servo.write_goal_deg(move.target_deg)
        except PortLostError as exc:
            monitor.port_lost = True
            return False, f"lost communication: {exc}"
        except CommunicationError:
            pass  # a sync write has no reply; only a port failure is visible here
        if period_s:
            remaining = cycle_start + period_s - time.monotonic()
            if remaining > 0:
                time.sleep(remaining)


def _watchdog_fired(servo: ServoBus) -> bool:
    try:
        return servo.read("bus_watchdog") == -1
    except ServoError:
        return False


def _stop(servo: ServoBus, options: DriveOptions, *, port_lost: bool) -> str:
    """Torque off (or hold where it is); the phrase saying what is confirmed."""
    watchdog = f"the servo's bus watchdog stops it within {options.bus_watchdog_ms} ms"
    if port_lost:
        return f"torque off not confirmed: the port is gone ({watchdog})"
    try:
        if options.hold_on_stop:
            present = servo.read("present_position")
            servo.write("goal_position", present)
            servo.set_bus_watchdog_ms(0)  # hold indefinitely, not until the watchdog fires
        else:
            servo.set_torque(False)
            servo.set_bus_watchdog_ms(0)
        torque_on = servo.read("torque_enable") == 1
    except ServoError as exc:
        return f"torque off not confirmed ({exc}; {watchdog})"
    if torque_on:
        return "torque on, holding position"
    return "torque off"


def _write_summary(
    result: RunResult, servo: ServoBus, plan: CrankPlan, options: DriveOptions
) -> None:
    summary = {
        "format": "linkwright/rig-run@1",
        "completed": result.completed,
        "reason": result.reason,
        "log": result.log_path.name,
        "samples": result.samples,
        "duration_s": round(result.duration_s, 4),
        "loop_rate_hz": round(result.loop_rate_hz, 2),
        "max_following_error_deg": round(result.max_following_error_deg, 3),
        "stop_s": round(result.stop_s, 4),
        "servo": {
            "port": servo.port_name,
            "baud_bps": servo.baud_bps,
            "id": servo.dxl_id,
            "model": servo.model.name,
            "firmware_version": servo.firmware_version,
        },
        "pose_angles_deg": [float(a) for a in plan.pose_angles_deg],
        "options": asdict(options),
        "torque": asdict(result.torque) if result.torque is not None else None,
    }
    result.summary_path.write_text(json.dumps(summary, indent=2) + "\n")


# The rate of a dry run's log when --rate-hz is 0 (as fast as the bus allows: no bus here).
DRY_RUN_RATE_HZ = 100.0


def dry_run(plan: CrankPlan, options: DriveOptions, log_path: Path) -> RunResult:
    """The run's goal and expected trajectory at ``rate_hz``, without a servo (not in real time)."""
    period_s = 1.0 / (options.rate_hz if options.rate_hz > 0 else DRY_RUN_RATE_HZ)
    t = 0.0
    with RunLog(log_path) as log:
        per_cycle = len(plan.moves) // plan.cycles
        for index, move in enumerate(plan.moves):
            cycle = index // per_cycle + 1
            for phase, length in (("move", move.duration_s), ("dwell", move.dwell_s)):
                steps = max(1, math.ceil(length / period_s))
                for k in range(steps):
                    local = k * period_s
                    expected = (
                        move.start_deg
                        + plan.profile.position_deg(move.target_deg - move.start_deg, local)
                        if phase == "move"
                        else move.target_deg
                    )
                    log.write(
                        {
                            "time_s": t + local,
                            "cycle": cycle,
                            "phase": phase,
                            "pose_index": move.pose_index,
                            "goal_deg": move.target_deg,
                            "trajectory_deg": expected,
                            "crank_deg": plan.crank_deg(expected),
                        }
                    )
                t += length
        rows = log.rows
    reason = (
        f"completed: dry run of {plan.cycles} cycle(s), {len(plan.moves)} moves, "
        f"{plan.total_s:.1f} s at {options.speed_rpm:g} rpm; log {log_path}"
    )
    summary_path = log_path.with_suffix(".json")
    summary = {
        "format": "linkwright/rig-run@1",
        "completed": True,
        "dry_run": True,
        "reason": reason,
        "log": log_path.name,
        "samples": rows,
        "duration_s": round(plan.total_s, 4),
        "pose_angles_deg": [float(a) for a in plan.pose_angles_deg],
        "options": asdict(options),
    }
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    return RunResult(True, reason, log_path, summary_path, rows, plan.total_s, 0.0, 0.0)
