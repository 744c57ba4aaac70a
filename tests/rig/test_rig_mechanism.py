"""MuJoCo behind the virtual servo: `drive`, through the unmodified SDK, meets the verified
mechanism's own load, and a mechanism that jams stops the run as it would on the bench."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from linkwright.rig import cli
from linkwright.rig.errors import RunStoppedError
from linkwright.rig.virtual_servo import CrankLoad, VirtualServo
from linkwright.sim.plant import MechanismPlant
from linkwright.sim.stage import write_verification
from linkwright.sim.verify import VerifySettings, verify
from linkwright.synthesis.design import save_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.geometry import transform_points
from linkwright.synthesis.linkage import save_linkage
from linkwright.synthesis.motion import simulate_motion
from tests.rig.conftest import FAST_BPS, STOP_S
from tests.rig.test_rig_drive import _stop_run, drive_args, read_log
from tests.sim import simcases

POSES_DEG = (90.0, 150.0)  # the crank turns 60 deg from the first pose to the last
# MuJoCo steps in the virtual servo's thread, in this process: at load 8 on 2 cores its
# replies and drive's writes come late by tenths of a second (a stall test stopped on "lost
# communication for 0.31 s"). The runs that must not lose the servo give both sides of the
# bus a margin of seconds that such a host keeps; a servo that is gone still stops them
# within it (the vanishing servo below keeps the defaults).
LOADED_HOST = ("--lost-after-s", "2", "--bus-watchdog-ms", "2000")


def _verified(
    out: Path, fixed: dict[str, list[list[float]]] | None = None, payload_g: float = 0.0
) -> None:
    """``out`` as `verify` leaves it (model.xml, verify.json) for the sim tests' four-bar,
    with ``payload_g`` on the bed."""
    linkage = simcases.fourbar(POSES_DEG)
    design = simcases.fourbar_design(linkage, fixed)
    out.mkdir()
    save_linkage(linkage, out / "linkage.json")
    save_design(design, out / "design.json")
    payloads = {"bed": payload_g} if payload_g else {}
    result = verify(design, linkage, VerifySettings(speed_rpm=30.0, payloads_g=payloads))
    write_verification(result, out, render=False)


def _obstacle_at(crank_deg: float) -> tuple[list[list[float]], float]:
    """A block on the bed's leading corner at ``crank_deg``; the angle of the first touch."""
    linkage = simcases.fourbar(POSES_DEG)
    motion = simulate_motion(simcases.fourbar_design(linkage), linkage, 0.1)
    world = transform_points(motion.bodies[:, 0], np.asarray(simcases.BED, dtype=float))
    corner = int(np.argmax(np.linalg.norm(world[-1] - world[0], axis=1)))
    block = simcases.square(world[int(np.searchsorted(motion.crank_deg, crank_deg)), corner], 3.0)
    first = next(
        a
        for a, w in zip(motion.crank_deg, world, strict=True)
        if Polygon(w).intersects(Polygon(block))
    )
    return block, float(first)


def _mechanism_servo(out: Path) -> tuple[VirtualServo, MechanismPlant]:
    plant = MechanismPlant(out / "model.xml", VirtualServo.step_s)
    return VirtualServo("xm430-w350", 1, FAST_BPS, crank=CrankLoad(plant=plant)), plant


def test_a_good_linkage_plays_through_in_mujoco(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _verified(out)
    servo, plant = _mechanism_servo(out)
    reached: list[float] = []
    with servo:
        args = drive_args(out, servo.port_name, "--cycles", "1", *LOADED_HOST)
        assert cli.run_drive(args) == 0
        reached.append(np.degrees(plant.crank_rad))
    rows, summary = read_log(out)
    assert summary["completed"] is True and summary["torque"] is not None
    # The log's crank is MuJoCo's crank: out to the last pose (the mechanism's inertia
    # carries it a degree or two past, 1.9 here) and back to the first.
    crank = np.array([float(r["crank_deg"]) for r in rows])
    assert crank.max() == pytest.approx(POSES_DEG[1], abs=3.0)
    settled = [float(r["crank_deg"]) for r in rows if r["phase"] == "dwell"][-1]
    assert settled == pytest.approx(POSES_DEG[0], abs=1.5)
    assert abs(reached[0]) < 1.5 and plant.contacts == 0


# Slow enough for a long stretch at constant speed in a 60 deg move: 2 s at 5 rpm, where
# the bench loop's 100+ Hz on an idle machine gives a few hundred samples and its 20-30 Hz
# at load 16 (measured at 10 rpm: 21 and 27 samples) still some 50.
GENTLE = ("--cycles", "1", "--speed-rpm", "5", "--accel-rpm-per-s", "60")
# Samples at constant speed that make an rms comparison mean something.
MIN_TORQUE_SAMPLES = 25


@pytest.mark.parametrize("mechanism", [True, False], ids=["mujoco", "free-crank"])
def test_the_current_drive_measures_is_the_torque_verify_predicted(
    tmp_path: Path, mechanism: bool
) -> None:
    """300 g on the bed: at constant speed the torque from the servo's Present Current is
    within 15 % (rms) of verify's predicted load at the same crank angles (verify ran at
    30 rpm on its own profile). A free crank, with nothing on it, is nowhere near."""
    out = tmp_path / "out"
    _verified(out, payload_g=300.0)
    servo = _mechanism_servo(out)[0] if mechanism else VirtualServo("xm430-w350", 1, FAST_BPS)
    with servo:
        assert cli.run_drive(drive_args(out, servo.port_name, *GENTLE, *LOADED_HOST)) == 0
    torque = read_log(out)[1]["torque"]
    assert isinstance(torque, dict) and torque["samples"] >= MIN_TORQUE_SAMPLES, torque
    assert torque["rms_predicted_nm"] > 0.03  # the payload's weight: well above a current step
    relative = torque["rms_difference_nm"] / torque["rms_predicted_nm"]
    if mechanism:
        assert relative <= 0.15, torque
    else:
        assert relative > 0.5, torque


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        ((), r"following error 1[5-9]\.\d deg exceeds the 15 deg limit"),
        # with the following error let go, the stall itself: current held at its limit
        (("--max-following-error-deg", "360"), r"load at the torque limit .* is the crank jammed"),
    ],
    ids=["following-error", "stall"],
)
def test_a_jammed_linkage_stops_the_drive_with_the_torque_off(
    tmp_path: Path, extra: tuple[str, ...], reason: str
) -> None:
    """A block across the bed's path: in MuJoCo the bed hits it, the servo stalls against
    it at its torque limit, and drive stops on the jam with the torque off and its log."""
    block, touch_deg = _obstacle_at(130.0)
    assert 100.0 < touch_deg < 130.0
    out = tmp_path / "out"
    _verified(out, {"obstacle": block})
    servo, plant = _mechanism_servo(out)
    with servo:
        with pytest.raises(RunStoppedError) as stopped:
            cli.run_drive(drive_args(out, servo.port_name, "--cycles", "1", *LOADED_HOST, *extra))
        assert servo.read_item("torque_enable") == 0
    message = str(stopped.value)
    assert re.search(reason, message), message
    assert plant.contacts > 0
    rows, summary = read_log(out)
    assert summary["completed"] is False and rows
    # Stopped where the bed meets the block (its 3 mm of travel past the first touch).
    stop_deg = float(rows[-1]["crank_deg"])
    assert touch_deg - 3.0 < stop_deg < 130.0, (touch_deg, stop_deg)


def test_the_servo_vanishing_mid_move_ends_the_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _verified(out)
    servo = _mechanism_servo(out)[0].start()
    message, took_s = _stop_run(out, servo, servo.stop)
    assert took_s < STOP_S
    assert "lost communication" in message and "the port is gone" in message
    assert read_log(out)[1]["completed"] is False


def test_a_folder_without_a_model_is_named(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"model\.xml: not found: run `linkwright verify`"):
        MechanismPlant(tmp_path / "model.xml", VirtualServo.step_s)
