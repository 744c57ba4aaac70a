"""`linkwright drive` end to end through the SDK against the virtual servo: tracking, logs,
and every way a run can stop (faults, the servo vanishing, a jam, Ctrl-C)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from linkwright.rig import cli
from linkwright.rig.errors import RunStoppedError
from linkwright.rig.session import LOG_COLUMNS, RunLog
from linkwright.rig.virtual_servo import VirtualServo
from linkwright.synthesis.errors import InputError
from tests.rig.conftest import FAST_BPS, LOG_LAG_S, STOP_S

POSE_ANGLES_DEG = (53.13010235415598, 75.0, 100.0)  # tests/rig/conftest.py LINKAGE


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="linkwright")
    cli.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(list(argv))


def drive_args(out: Path, port: str, *extra: str) -> argparse.Namespace:
    return parse(
        "drive",
        str(out),
        "--port",
        port,
        "--baud",
        str(FAST_BPS),
        "--speed-rpm",
        "20",
        "--accel-rpm-per-s",
        "300",
        "--dwell-s",
        "0.1",
        "--assume-calibrated",
        *extra,
    )


def read_log(out: Path) -> tuple[list[dict[str, str]], dict[str, object]]:
    (log,) = sorted((out / "rig").glob("*.csv"))
    with log.open() as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == LOG_COLUMNS
    assert rows and all(len(row) == len(LOG_COLUMNS) for row in rows)
    summary = json.loads(log.with_suffix(".json").read_text())
    assert summary["log"] == log.name and summary["samples"] == len(rows)
    return [dict(zip(header, row, strict=True)) for row in rows], summary


@pytest.mark.parametrize("model", ["xm430-w350", "xl430-w250", "xm540-w270"])
def test_drive_tracks_the_trajectory_and_logs_every_cycle(
    linkage_dir: Path, model: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # a prediction to compare with: a constant 0.1 N m
    verify = {"torque": {"crank_deg": [0.0, 360.0], "torque_Nm": [0.1, 0.1]}}
    (linkage_dir / "verify.json").write_text(json.dumps(verify))
    with VirtualServo(model, 1, FAST_BPS) as servo:
        # the XM540-W270 turns at 30 rpm without load: 20 rpm is beyond it at a 50 % limit
        slower = ("--speed-rpm", "12") if model == "xm540-w270" else ()
        status = cli.run_drive(drive_args(linkage_dir, servo.port_name, "--cycles", "2", *slower))
        assert status == 0
        assert servo.read_item("torque_enable") == 0
        assert abs(servo.crank_angle_deg) < 1.5  # back at the first pose
    printed = capsys.readouterr().out
    assert "completed: 2 cycle(s) through 3 poses" in printed
    assert "vs verify.json" in printed
    rows, summary = read_log(linkage_dir)
    assert summary["completed"] is True and summary["torque"] is not None
    errors = [abs(float(r["following_error_deg"])) for r in rows]
    assert max(errors) <= 15.0
    assert max(errors) > 0.5  # the servo lags its profile: the column is measured, not copied
    for pose, angle in enumerate(POSE_ANGLES_DEG):
        dwell = [r for r in rows if r["phase"] == "dwell" and int(r["pose_index"]) == pose]
        assert dwell, f"never dwelt at pose {pose}"
        # arrival is within 1 deg (settle_deg); the crank may creep a pulse on after it
        assert all(abs(float(r["crank_deg"]) - angle) <= 1.2 for r in dwell)
    assert {r["cycle"] for r in rows} == {"1", "2"}
    times = [float(r["time_s"]) for r in rows]
    assert times == sorted(times)
    # the XM430 and XM540 sense their current; the XL430 reports a computed load
    measured = "load_pct" if model == "xl430-w250" else "current_a"
    other = "current_a" if model == "xl430-w250" else "load_pct"
    assert all(r[measured] != "" and r[other] == "" for r in rows)
    assert all(float(r["voltage_v"]) == 12.0 for r in rows)


def _stop_run(
    linkage_dir: Path,
    servo: VirtualServo,
    fault: Callable[[], None],
    *extra: str,
    status: list[int] | None = None,
) -> tuple[str, float]:
    """Run a long drive, inject ``fault`` once it moves (its log holds a control cycle);
    the stop message and how long it took (and the command's exit status appended to
    ``status``). Not at a fixed time: a loaded host (load 8 on 2 cores) can take longer
    than that to set the servo up, and the fault then lands before the move it is for."""
    args = drive_args(linkage_dir, servo.port_name, "--cycles", "20", *extra)
    injected: list[float] = []
    ended = threading.Event()

    def inject_once_moving() -> None:
        while not ended.wait(0.01):
            logs = list((linkage_dir / "rig").glob("*.csv"))
            if logs and logs[0].read_text().count("\n") >= 2:  # the header and a cycle
                injected.append(time.monotonic())
                fault()
                return

    injector = threading.Thread(target=inject_once_moving, daemon=True)
    injector.start()
    try:
        with pytest.raises(RunStoppedError) as stopped:
            cli.run_drive(args)
    finally:
        ended.set()
        injector.join()
    assert injected, "the run ended before the fault"
    if status is not None:
        status.append(stopped.value.exit_status)
    return str(stopped.value), time.monotonic() - injected[0]


FAULTS = {
    "no-reply": (VirtualServo.fault_no_reply, "lost communication .*There is no status packet"),
    "corrupt-crc": (VirtualServo.fault_corrupt_crc, "lost communication .*Incorrect status packet"),
    "overload": (VirtualServo.fault_overload, "reports overload error"),
    "voltage-drop": (VirtualServo.fault_voltage_drop, "reports input voltage error"),
}


@pytest.mark.parametrize("kind", sorted(FAULTS))
def test_each_fault_stops_the_run_promptly_with_the_torque_off(
    linkage_dir: Path, servo: VirtualServo, kind: str
) -> None:
    inject, pattern = FAULTS[kind]
    message, took_s = _stop_run(linkage_dir, servo, lambda: inject(servo))
    assert took_s < STOP_S
    assert message.startswith("stopped: ")
    assert re.search(pattern, message), message
    assert "\n" not in message and "log " in message
    # no-reply and corrupt-crc: the servo executed the torque-off write it could not confirm
    assert servo.read_item("torque_enable") == 0
    rows, summary = read_log(linkage_dir)
    assert summary["completed"] is False and summary["reason"] == message
    # logged right up to the stop (comm faults: up to the last reply before it)
    assert float(rows[-1]["time_s"]) >= float(summary["stop_s"]) - LOG_LAG_S  # type: ignore[arg-type]


def test_lost_after_s_is_how_long_a_silent_servo_is_waited_for(
    linkage_dir: Path, servo: VirtualServo
) -> None:
    """A servo that stops replying is given --lost-after-s of silence before the run stops
    on it: 1.5 s here against the default's 0.25 (a slower host's margin)."""
    message, took_s = _stop_run(linkage_dir, servo, servo.fault_no_reply, "--lost-after-s", "1.5")
    silent = re.search(r"lost communication for (\d+\.\d+) s", message)
    assert silent is not None, message
    assert float(silent.group(1)) >= 1.5
    assert took_s >= 1.5


def test_the_servo_vanishing_mid_run_ends_it(linkage_dir: Path) -> None:
    servo = VirtualServo("xm430-w350", 1, FAST_BPS).start()
    message, took_s = _stop_run(linkage_dir, servo, servo.stop)
    assert took_s < STOP_S
    assert "lost communication" in message and "the port is gone" in message
    rows, summary = read_log(linkage_dir)
    assert summary["completed"] is False
    assert float(rows[-1]["time_s"]) >= float(summary["stop_s"]) - LOG_LAG_S  # type: ignore[arg-type]


def _brake(angle_rad: float, velocity_rad_s: float) -> float:
    return -3.0  # more than the 50 % torque limit of an XM430 (2.05 N m) can overcome


def test_a_jammed_crank_stops_on_following_error(linkage_dir: Path, servo: VirtualServo) -> None:
    message, took_s = _stop_run(linkage_dir, servo, lambda: servo.set_load(_brake))
    assert "following error" in message or "torque limit" in message
    assert message.endswith(read_log(linkage_dir)[1]["log"])  # type: ignore[arg-type]
    assert took_s < STOP_S and "torque off" in message
    assert servo.read_item("torque_enable") == 0


def test_hold_on_stop_keeps_the_torque_on(linkage_dir: Path, servo: VirtualServo) -> None:
    message, _ = _stop_run(linkage_dir, servo, lambda: servo.set_load(_brake), "--hold-on-stop")
    assert "torque on, holding position" in message
    assert servo.read_item("torque_enable") == 1
    assert servo.read_item("bus_watchdog") == 0  # holds past the watchdog


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_stops_the_run(linkage_dir: Path, servo: VirtualServo, inherited: str) -> None:
    """Also when SIGINT came in ignored, as it does for a background job of a
    non-interactive shell (a CI run): the drive used to play all 20 cycles then."""
    previous = signal.signal(
        signal.SIGINT, signal.SIG_IGN if inherited == "ignored" else signal.default_int_handler
    )
    status: list[int] = []
    try:
        message, took_s = _stop_run(
            linkage_dir, servo, lambda: os.kill(os.getpid(), signal.SIGINT), status=status
        )
    finally:
        signal.signal(signal.SIGINT, previous)
    assert "interrupted (Ctrl-C)" in message and "torque off" in message
    assert status == [130]  # as docs/exit-status.md promises (it was 1)
    assert took_s < STOP_S
    assert servo.read_item("torque_enable") == 0


def test_sigterm_stops_the_run_and_says_so(linkage_dir: Path, servo: VirtualServo) -> None:
    status: list[int] = []
    message, took_s = _stop_run(
        linkage_dir, servo, lambda: os.kill(os.getpid(), signal.SIGTERM), status=status
    )
    assert "terminated (SIGTERM)" in message and "torque off" in message
    assert status == [143]
    assert took_s < STOP_S
    assert servo.read_item("torque_enable") == 0
    assert read_log(linkage_dir)[1]["reason"] == message


def test_a_hangup_stops_the_run_with_the_torque_off(linkage_dir: Path, servo: VirtualServo) -> None:
    """The terminal or ssh session closing (SIGHUP) killed drive by the default action,
    the servo left with its torque on (issue 26, item 3)."""
    status: list[int] = []
    message, took_s = _stop_run(
        linkage_dir, servo, lambda: os.kill(os.getpid(), signal.SIGHUP), status=status
    )
    assert "hung up (SIGHUP)" in message and "torque off" in message
    assert status == [129]
    assert took_s < STOP_S
    assert servo.read_item("torque_enable") == 0
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL  # given back


class _EndOfInput:
    """A terminal whose user pressed Ctrl-D at the prompt."""

    def isatty(self) -> bool:
        return True

    def readline(self) -> str:
        return ""


def test_end_of_input_at_the_calibration_prompt_is_no(
    linkage_dir: Path, servo: VirtualServo, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = servo.crank_angle_deg
    monkeypatch.setattr("sys.stdin", _EndOfInput())
    args = drive_args(linkage_dir, servo.port_name)
    args.assume_calibrated = False
    with pytest.raises(RunStoppedError, match="no confirmation"):
        cli.run_drive(args)
    assert servo.read_item("torque_enable") == 0
    assert abs(servo.crank_angle_deg - before) < 0.5  # not homed, not moved
    assert list((linkage_dir / "rig").glob("*.csv")) == []  # no empty log left behind


def test_a_log_folder_that_cannot_be_written_stops_before_the_servo(
    linkage_dir: Path, servo: VirtualServo
) -> None:
    (linkage_dir / "rig").write_text("a file where the log folder goes")
    before = servo.crank_angle_deg
    with pytest.raises(InputError, match="cannot write the run's log"):
        cli.run_drive(drive_args(linkage_dir, servo.port_name))
    assert servo.read_item("torque_enable") == 0
    assert abs(servo.crank_angle_deg - before) < 0.5


HOLD_PORT = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
fcntl.flock(fd, fcntl.LOCK_EX)
print("held", flush=True)
time.sleep(30)
"""


def test_a_second_drive_on_a_held_port_stops_before_the_servo(
    linkage_dir: Path, servo: VirtualServo
) -> None:
    """Another run holds the port: this one is exit 2 naming it, and the servo is left as
    it was (not homed, torque off); once the port is free, a run goes through."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_PORT, servo.port_name], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        before = servo.crank_angle_deg
        with pytest.raises(InputError, match="in use by another linkwright drive"):
            cli.run_drive(drive_args(linkage_dir, servo.port_name, "--cycles", "1"))
        assert servo.read_item("torque_enable") == 0
        assert abs(servo.crank_angle_deg - before) < 0.5
    finally:
        holder.kill()
        holder.wait()
    assert cli.run_drive(drive_args(linkage_dir, servo.port_name, "--cycles", "1")) == 0


def test_dry_run_plays_the_plan_without_a_port(linkage_dir: Path) -> None:
    args = parse("drive", str(linkage_dir), "--dry-run", "--cycles", "2", "--dwell-s", "0.5")
    assert cli.run_drive(args) == 0
    rows, summary = read_log(linkage_dir)
    assert summary["completed"] is True
    targets: list[str] = []
    for row in rows:
        if not targets or targets[-1] != row["pose_index"]:
            targets.append(row["pose_index"])
    assert targets == ["1", "2", "1", "0"] * 2
    assert all(r["present_deg"] == "" for r in rows)


def test_bad_arguments_are_input_errors(linkage_dir: Path, servo: VirtualServo) -> None:
    with pytest.raises(InputError, match="--port"):
        cli.run_drive(parse("drive", str(linkage_dir)))
    with pytest.raises(InputError, match="--cycles"):
        cli.run_drive(drive_args(linkage_dir, servo.port_name, "--cycles", "0"))
    with pytest.raises(InputError, match="--speed-rpm: 40 rpm is more than an xm430-w350"):
        cli.run_drive(drive_args(linkage_dir, servo.port_name, "--speed-rpm", "40"))
    with pytest.raises(InputError, match=r"linkage\.json"):
        cli.run_drive(drive_args(linkage_dir / "missing", servo.port_name))
    assert servo.read_item("torque_enable") == 0


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        (("--cycles", "10001"), r"--cycles: must be 1\.\.10000"),
        (("--speed-rpm", "1e308"), r"--speed-rpm: must be in \[0\.229, 100\]"),
        (("--speed-rpm", "0.01"), r"--speed-rpm: must be in \[0\.229, 100\]"),
        (("--accel-rpm-per-s", "nan"), "--accel-rpm-per-s: must be in"),
        (("--dwell-s", "1e9"), r"--dwell-s: must be in \[0, 3600\]"),
        (("--rate-hz", "1e6"), r"--rate-hz: must be in \[0, 1000\]"),
        (("--lost-after-s", "-1"), r"--lost-after-s: must be in \[0, 60\]"),
        (("--max-following-error-deg", "1e300"), "--max-following-error-deg: must be in"),
        (
            ("--cycles", "10000", "--dwell-s", "3600"),
            r"the run would take \d+\.\d h, more than 24 h",
        ),
    ],
)
def test_unbounded_runs_are_refused_before_anything_is_written(
    linkage_dir: Path, extra: tuple[str, ...], reason: str
) -> None:
    """A dry run of 1e308 rpm or a near-endless plan used to write a log without end."""
    with pytest.raises(InputError, match=reason):
        cli.run_drive(parse("drive", str(linkage_dir), "--dry-run", *extra))
    assert not (linkage_dir / "rig").exists()


@pytest.mark.parametrize(
    ("port", "reason"),
    [
        (
            "/dev/no-such-adapter",
            r"--port: /dev/no-such-adapter: No such file or directory; "
            r"serial ports here: .*\(or --port auto\)",
        ),
        ("/etc/hostname", "--port: /etc/hostname is not a serial device"),
    ],
)
def test_a_port_that_is_no_serial_device_is_exit_2(
    linkage_dir: Path, port: str, reason: str
) -> None:
    """Was exit 1, the code of a servo that failed; and it left an empty rig/ behind."""
    with pytest.raises(InputError, match=reason) as info:
        cli.run_drive(drive_args(linkage_dir, port))
    assert info.value.exit_status == 2
    assert not (linkage_dir / "rig").exists()


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (b"\xff\xfe{}", "not UTF-8"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'{"torque": ', "not valid JSON"),
    ],
)
def test_a_broken_verify_json_is_exit_2_before_the_servo(
    linkage_dir: Path, servo: VirtualServo, content: bytes, reason: str
) -> None:
    (linkage_dir / "verify.json").write_bytes(content)
    with pytest.raises(InputError, match=reason) as info:
        cli.run_drive(drive_args(linkage_dir, servo.port_name))
    assert info.value.source == str(linkage_dir / "verify.json")
    assert servo.read_item("torque_enable") == 0


def test_a_row_stopped_before_its_count_is_counted_from_the_file(tmp_path: Path) -> None:
    """A Ctrl-C (or SIGTERM) raised between a row's write and its count leaves the row in
    the file: the summary's count is the file's (a loaded machine showed 24 against 25)."""
    log = RunLog(tmp_path / "run.csv")
    real = log._writer

    class Interrupted:
        def writerow(self, row: list[str]) -> None:
            real.writerow(row)
            raise KeyboardInterrupt

    log.write({c: 1.0 for c in LOG_COLUMNS})
    log._writer = Interrupted()  # type: ignore[assignment]
    with pytest.raises(KeyboardInterrupt):
        log.write({c: 2.0 for c in LOG_COLUMNS})
    log.close()
    assert log.rows == 1
    assert log.count_rows() == 2
