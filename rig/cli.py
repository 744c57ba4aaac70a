"""The rig's subcommands, ``linkwright drive`` and ``linkwright virtual-servo``.

Argument checking, the calibration prompt and printing over `rig.session` and
`rig.virtual_servo`; `register` adds both to the main command line's subparsers.
"""

from __future__ import annotations

import argparse
import fcntl
import math
import os
import signal
import stat
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from linkwright.flags import renamed
from linkwright.rig.control_table import (
    ACCEL_REV_PER_MIN2_PER_UNIT,
    BAUD_RATES_BPS,
    MODELS_BY_NAME,
    VELOCITY_RPM_PER_UNIT,
)
from linkwright.rig.errors import RunStoppedError, ServoError
from linkwright.rig.virtual_servo import (
    VirtualServo,
    add_arguments,
    mechanism_load,
    parse_fault,
    serve_forever,
)
from linkwright.synthesis.errors import HungUp, InputError, Terminated, check_option

# The driver, the runs and numpy are imported by the handlers when they run: building the
# parser, and ``--help``, loads neither dynamixel_sdk nor pyserial.
if TYPE_CHECKING:
    import numpy as np

    from linkwright.rig.session import DriveOptions, RunResult
    from linkwright.rig.torque import PredictedTorque
    from linkwright.rig.trajectory import CrankPlan


def register(subparsers: Any) -> None:
    """Add ``drive`` and ``virtual-servo`` to an argparse subparsers object."""
    drive_parser = subparsers.add_parser(
        "drive",
        help="play OUT's motion on a Dynamixel servo on the crank; writes OUT/rig/<time>.csv",
        description="Home the crank at the linkage's first pose, then drive it through every "
        "input pose to the last and back, --cycles times, pausing --dwell-s at each. Logs "
        "every control cycle to OUT/rig/<timestamp>.csv (and a .json summary). Stops with "
        "the torque off on a following error, a jam, a hardware error, low voltage, lost "
        "communication or Ctrl-C; exits 1 when the run did not complete.",
    )
    drive_parser.add_argument("out", type=Path, metavar="OUT", help="folder with linkage.json")
    drive_parser.add_argument(
        "--port", help="serial port (e.g. /dev/ttyUSB0), or 'auto' to scan; not with --dry-run"
    )
    drive_parser.add_argument(
        "--id", type=int, default=1, dest="dxl_id", metavar="ID", help="servo ID (default 1)"
    )
    drive_parser.add_argument("--baud", type=int, default=57600, help="bps (default 57600)")
    servo = drive_parser.add_argument(
        "--servo",
        dest="model",
        metavar="MODEL",
        choices=sorted(MODELS_BY_NAME),
        help=f"expected servo model, one of {', '.join(sorted(MODELS_BY_NAME))} "
        "(default: whichever answers)",
    )
    renamed(drive_parser, "--model", servo)
    drive_parser.add_argument(
        "--cycles",
        type=int,
        metavar="N",
        default=1,
        help="out to the last pose and back, N times (default 1)",
    )
    drive_parser.add_argument(
        "--speed-rpm",
        type=float,
        metavar="RPM",
        default=10.0,
        help="peak crank speed [rpm] (default 10)",
    )
    drive_parser.add_argument(
        "--dwell-s",
        type=float,
        metavar="S",
        default=0.5,
        help="pause at each pose [s] (default 0.5)",
    )
    drive_parser.add_argument(
        "--accel-rpm-per-s",
        type=float,
        metavar="RPM_PER_S",
        default=60.0,
        help="crank acceleration [rpm/s] (default 60)",
    )
    drive_parser.add_argument(
        "--torque-limit-pct",
        type=float,
        metavar="PCT",
        default=50.0,
        help="cap on the servo's output [%% of stall torque] (PWM limit; jam detection; "
        "default 50)",
    )
    drive_parser.add_argument(
        "--max-following-error-deg",
        type=float,
        metavar="DEG",
        default=15.0,
        help="stop when the crank lags its plan by more [deg] (default 15)",
    )
    drive_parser.add_argument(
        "--rate-hz",
        type=float,
        metavar="HZ",
        default=100.0,
        help="control-loop rate [Hz]; 0 = as fast as the bus allows (default 100)",
    )
    drive_parser.add_argument(
        "--bus-watchdog-ms",
        type=int,
        metavar="MS",
        default=500,
        help="the servo stops by itself when the host is silent this long [ms] (0: off; "
        "default 500)",
    )
    drive_parser.add_argument(
        "--lost-after-s",
        type=float,
        metavar="S",
        default=0.25,
        help="stop on lost communication when 3 replies in a row are missed and none has "
        "come for this long [s] (default 0.25)",
    )
    drive_parser.add_argument(
        "--hold-on-stop", action="store_true", help="on any stop, hold position with torque on"
    )
    drive_parser.add_argument(
        "--assume-calibrated",
        action="store_true",
        help="the crank is at the first pose now: home here without asking (non-interactive)",
    )
    drive_parser.add_argument(
        "--keep-homing",
        action="store_true",
        help="keep the homing offset an earlier calibration stored in the servo",
    )
    drive_parser.add_argument(
        "--reverse",
        action="store_true",
        help="servo mounted so that its positive turn is the crank's negative one",
    )
    drive_parser.add_argument(
        "--clear-errors",
        action="store_true",
        help="reboot the servo to clear a Hardware Error Status first",
    )
    drive_parser.add_argument(
        "--dry-run", action="store_true", help="write the planned trajectory's log without a servo"
    )
    drive_parser.add_argument("--json", action="store_true", help="print the run summary as JSON")
    drive_parser.set_defaults(handler=run_drive)

    servo_parser = subparsers.add_parser(
        "virtual-servo",
        help="serve a simulated Dynamixel servo on a pseudo-terminal; prints its port",
        description="A simulated X-series servo speaking Protocol 2.0 on a pseudo-terminal. "
        "Prints the port path as the first stdout line, then serves until SIGINT/SIGTERM.",
    )
    add_arguments(servo_parser)
    servo_parser.set_defaults(handler=run_virtual_servo)


# Upper bounds, so that one number cannot ask for a run (or a dry-run log) without end.
MAX_CYCLES = 10_000
MAX_SPEED_RPM = 100.0  # above any X-series servo's no-load speed (XL430-W250: 61 rpm)
MAX_ACCEL_RPM_PER_S = 10_000.0
MAX_DWELL_S = 3600.0
MAX_RATE_HZ = 1000.0
MAX_FOLLOWING_ERROR_DEG = 360.0
MAX_LOST_AFTER_S = 60.0
MAX_RUN_S = 24 * 3600.0
MAX_DRY_RUN_ROWS = 1_000_000


def drive_options(args: argparse.Namespace) -> DriveOptions:
    """`DriveOptions` from the arguments, each checked with a message naming its option."""
    from linkwright.rig.session import DriveOptions

    if not 1 <= args.cycles <= MAX_CYCLES:
        raise InputError("--cycles", None, f"must be 1..{MAX_CYCLES}, got {args.cycles}")
    # The registers count 0.229 rpm and 3.58 rpm/s: a smaller value would run faster
    # than asked.
    lowest_accel = ACCEL_REV_PER_MIN2_PER_UNIT / 60.0
    for value, option, low, high in (
        (args.speed_rpm, "--speed-rpm", VELOCITY_RPM_PER_UNIT, MAX_SPEED_RPM),
        (args.accel_rpm_per_s, "--accel-rpm-per-s", lowest_accel, MAX_ACCEL_RPM_PER_S),
        (args.dwell_s, "--dwell-s", 0.0, MAX_DWELL_S),
        (args.rate_hz, "--rate-hz", 0.0, MAX_RATE_HZ),
        (args.lost_after_s, "--lost-after-s", 0.0, MAX_LOST_AFTER_S),
    ):
        check_option(option, value, low, high)
    if not (
        math.isfinite(args.max_following_error_deg)
        and 0 < args.max_following_error_deg <= MAX_FOLLOWING_ERROR_DEG
    ):
        raise InputError(
            "--max-following-error-deg",
            None,
            f"must be in (0, {MAX_FOLLOWING_ERROR_DEG:g}], got {args.max_following_error_deg:g}",
        )
    if not (0 < args.torque_limit_pct <= 100):
        raise InputError(
            "--torque-limit-pct", None, f"must be in (0, 100], got {args.torque_limit_pct}"
        )
    if not 0 <= args.bus_watchdog_ms <= 127 * 20:
        raise InputError("--bus-watchdog-ms", None, f"must be 0..2540, got {args.bus_watchdog_ms}")
    return DriveOptions(
        cycles=args.cycles,
        speed_rpm=args.speed_rpm,
        dwell_s=args.dwell_s,
        accel_rpm_per_s=args.accel_rpm_per_s,
        torque_limit_pct=args.torque_limit_pct,
        max_following_error_deg=args.max_following_error_deg,
        rate_hz=args.rate_hz,
        hold_on_stop=args.hold_on_stop,
        bus_watchdog_ms=args.bus_watchdog_ms,
        lost_after_s=args.lost_after_s,
        reverse=args.reverse,
    )


def load_pose_angles_deg(out_dir: Path) -> np.ndarray:
    """``(N,) float64`` crank angles of the input poses, from ``OUT/linkage.json``."""
    import numpy as np

    from linkwright.synthesis.linkage import load_linkage

    path = out_dir / "linkage.json"
    if not path.is_file():
        raise InputError(
            str(path), None, "not found: run `linkwright synth` into this folder first"
        )
    angles = np.asarray(load_linkage(path).pose_angles_deg, dtype=np.float64)
    if angles.ndim != 1 or angles.size < 2:
        raise InputError(str(path), "pose_angles_deg", f"need >= 2 angles, got {angles.size}")
    return angles


def run_drive(args: argparse.Namespace) -> int:
    """``linkwright drive``: returns 0 when the run completed; raises when it stopped."""
    from linkwright.rig.session import new_log_paths
    from linkwright.rig.torque import load_predicted_torque
    from linkwright.rig.trajectory import CrankPlan

    options = drive_options(args)
    if args.baud not in BAUD_RATES_BPS.values():
        allowed = ", ".join(str(b) for b in sorted(BAUD_RATES_BPS.values()))
        raise InputError("--baud", None, f"{args.baud} is not an X-series rate; allowed: {allowed}")
    if not 0 <= args.dxl_id <= 252:
        raise InputError("--id", None, f"must be 0..252, got {args.dxl_id}")
    out_dir: Path = args.out
    angles = load_pose_angles_deg(out_dir)
    plan = CrankPlan.through_poses(
        angles, cycles=options.cycles, profile=options.profile(), dwell_s=options.dwell_s
    )
    if plan.total_s > MAX_RUN_S:
        raise InputError(
            "--cycles",
            None,
            f"the run would take {plan.total_s / 3600:.1f} h, more than {MAX_RUN_S / 3600:g} h: "
            "fewer --cycles, a higher --speed-rpm or a shorter --dwell-s",
        )
    prediction = load_predicted_torque(out_dir)
    had_rig = (out_dir / "rig").is_dir()
    log_path, summary_path = new_log_paths(out_dir)
    try:
        return _drive(args, options, angles, plan, prediction, log_path, summary_path)
    except BaseException:
        # A run that stopped before its log began leaves no empty log behind, nor the
        # empty rig/ folder it made for it (a port that is gone).
        if log_path.exists() and log_path.stat().st_size == 0:
            log_path.unlink()
            if not had_rig and not any(log_path.parent.iterdir()):
                log_path.parent.rmdir()
        raise


def _drive(
    args: argparse.Namespace,
    options: DriveOptions,
    angles: np.ndarray,
    plan: CrankPlan,
    prediction: PredictedTorque | None,
    log_path: Path,
    summary_path: Path,
) -> int:
    from linkwright.rig.driver import ServoBus, latency_timer_warning
    from linkwright.rig.session import DRY_RUN_RATE_HZ, drive, dry_run, prepare_servo

    if args.dry_run:
        if args.port:
            raise InputError("--port", None, "--dry-run drives no servo; leave --port out")
        rows = plan.total_s * (options.rate_hz or DRY_RUN_RATE_HZ)
        if rows > MAX_DRY_RUN_ROWS:
            raise InputError(
                "--rate-hz",
                None,
                f"the dry run's log would have {rows:.3g} rows, more than {MAX_DRY_RUN_ROWS:g} "
                "(about 100 MB): a lower --rate-hz or fewer --cycles",
            )
        return _report(dry_run(plan, options, log_path), args)
    if not args.port:
        raise InputError("--port", None, "required (or --dry-run); try --port auto")
    port = _resolve_port(args.port, args.baud, args.dxl_id)
    warning = latency_timer_warning(port)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    calibrate = None if args.assume_calibrated else _prompt_calibration(float(angles[0]))
    if not args.keep_homing and not args.assume_calibrated and not sys.stdin.isatty():
        raise InputError(
            "--assume-calibrated",
            None,
            "stdin is not a terminal, so the crank position cannot be confirmed: put the crank "
            "at the first pose and pass --assume-calibrated (or --keep-homing)",
        )
    # Ctrl-C must stop the servo however drive was started. A process started in the
    # background by a non-interactive shell (a CI job, `cmd &` in a script) inherits
    # SIGINT ignored, and Python then installs no KeyboardInterrupt handler: a
    # `kill -INT` would be dropped and the run would play to its end.
    previous = {
        signal.SIGTERM: signal.signal(signal.SIGTERM, _raise_interrupt),
        signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler),
        # The terminal or the ssh session closing: the default action would kill the
        # process with the torque on.
        signal.SIGHUP: signal.signal(signal.SIGHUP, _raise_hangup),
    }
    try:
        with (
            port_lock(port),
            ServoBus(port, args.baud, args.dxl_id, expected_model=args.model) as servo,
        ):
            prepare_servo(
                servo,
                options,
                calibrate=calibrate,
                keep_homing=args.keep_homing,
                clear_errors=args.clear_errors,
            )
            result = drive(servo, plan, options, log_path, summary_path, prediction=prediction)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return _report(result, args)


@contextmanager
def port_lock(port: str) -> Iterator[None]:
    """Hold the serial port for this run: a second `drive` on it meanwhile stops with exit 2
    before it talks to the servo (it would home the servo under the first). An flock on
    the device itself, through a descriptor of our own (the SDK opens the port unchanged);
    released when the process ends, however it ends."""
    try:
        fd = os.open(port, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError:
        yield  # the SDK's open reports a missing or forbidden port in its own words
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(
                "--port", None, f"{port} is in use by another linkwright drive; one run per servo"
            ) from None
        yield
    finally:
        os.close(fd)


def _report(result: RunResult, args: argparse.Namespace) -> int:
    if args.json and result.summary_path.is_file():
        print(result.summary_path.read_text().strip())
    if result.torque is not None:
        print(result.torque.describe())
    if not result.completed:
        raise RunStoppedError(result.reason, result.exit_status)
    print(result.reason)
    return 0


def _raise_hangup(signum: int, frame: FrameType | None) -> None:
    raise HungUp


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    # SIGTERM takes the same path as Ctrl-C (Terminated is a KeyboardInterrupt): the run
    # stops with the torque off, and is reported as SIGTERM.
    raise Terminated


def _resolve_port(port: str, baud: int, dxl_id: int) -> str:
    from linkwright.rig.driver import scan

    if port != "auto":
        _check_port(port)
        return port
    found = scan(baud_rates_bps=[baud], ids=[dxl_id])
    if not found:
        raise ServoError(
            f"no servo with ID {dxl_id} answered at {baud} bps on any of /dev/ttyUSB*, "
            "/dev/ttyACM*; check power and wiring, or give --port"
        )
    return found[0].port


def _check_port(port: str) -> None:
    """A --port that names no serial device is bad input (exit 2), not a servo failure."""
    from linkwright.rig.driver import candidate_ports

    try:
        mode = Path(port).stat().st_mode
    except OSError as exc:
        here = ", ".join(candidate_ports()) or "none found"
        raise InputError(
            "--port", None, f"{port}: {exc.strerror}; serial ports here: {here} (or --port auto)"
        ) from None
    if not stat.S_ISCHR(mode):
        raise InputError("--port", None, f"{port} is not a serial device (a character device)")


def _prompt_calibration(first_pose_deg: float) -> Callable[[], None]:
    def confirm() -> None:
        print(
            f"Torque is off. Turn the crank by hand to the first pose (crank angle "
            f"{first_pose_deg:.1f} deg), then press Enter (Ctrl-C aborts).",
            flush=True,
        )
        if not sys.stdin.readline():  # end of input (Ctrl-D) is not a yes
            raise RunStoppedError(
                "no confirmation (end of input at the prompt): the crank was not homed, the "
                "servo did not move, torque off"
            )

    return confirm


def run_virtual_servo(args: argparse.Namespace) -> int:
    """``linkwright virtual-servo``: serves until SIGINT/SIGTERM, then returns 0."""
    try:
        faults = [parse_fault(text) for text in args.fault]
    except ValueError as exc:
        raise InputError("--fault", None, str(exc)) from exc
    try:
        servo = VirtualServo(args.model, args.dxl_id, args.baud, crank=mechanism_load(args))
    except ValueError as exc:
        raise InputError("virtual-servo", None, str(exc)) from exc
    serve_forever(servo, faults)
    return 0
