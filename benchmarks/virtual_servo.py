"""The virtual servo with MuJoCo behind it against verify's predicted crank torque.

For every ``examples/<name>/`` with a ``linkage.json``: `verify` at its defaults
(XM430-W350, 10 rpm, gravity in the plane) writes ``model.xml`` and ``verify.json`` into a
scratch folder; a virtual XM430-W350 at 1 Mbps drives that model in MuJoCo
(``virtual-servo --mechanism``); `drive` plays one cycle through the unmodified SDK at
its defaults (10 rpm, 60 rpm/s) and compares the torque from Present Current with
verify's at constant speed. Prints a markdown table; writes nothing outside a temporary
folder.

    .venv/bin/python benchmarks/virtual_servo.py [--payload-g 0]
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from linkwright.rig.driver import ServoBus
from linkwright.rig.errors import RunStoppedError
from linkwright.rig.session import DriveOptions, drive, new_log_paths, prepare_servo
from linkwright.rig.torque import load_predicted_torque
from linkwright.rig.trajectory import CrankPlan
from linkwright.rig.virtual_servo import CrankLoad, VirtualServo
from linkwright.sim.plant import MechanismPlant
from linkwright.sim.stage import write_verification
from linkwright.sim.verify import VerificationError, VerifySettings, verify_folder
from linkwright.synthesis.design import load_design
from linkwright.synthesis.linkage import load_linkage

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BAUD_BPS = 1_000_000


def run(name: str, out: Path, payload_g: float) -> str:
    """One table row for example ``name``, verified and driven in ``out``."""
    design = load_design(EXAMPLES / name / "design.json")
    linkage = load_linkage(EXAMPLES / name / "linkage.json")
    payloads = {design.moving_bodies[0].name: payload_g} if payload_g else {}
    try:  # the example's printed stack (its stack.json)
        result = verify_folder(EXAMPLES / name, VerifySettings(payloads_g=payloads))
    except VerificationError:
        return f"| {name} | verify fails: no printed stack | | | | | |"
    out.mkdir()
    shutil.copy(EXAMPLES / name / "linkage.json", out / "linkage.json")
    write_verification(result, out, render=False)
    if not result.passed:
        return f"| {name} | verify fails | | | | | |"
    plant = MechanismPlant(out / "model.xml", VirtualServo.step_s)
    options = DriveOptions()
    plan = CrankPlan.through_poses(
        linkage.pose_angles_deg, cycles=1, profile=options.profile(), dwell_s=options.dwell_s
    )
    log_path, summary_path = new_log_paths(out)
    start = time.perf_counter()
    with (
        VirtualServo("xm430-w350", 1, BAUD_BPS, crank=CrankLoad(plant=plant)) as servo,
        ServoBus(servo.port_name, BAUD_BPS, 1) as bus,
    ):
        prepare_servo(bus, options, calibrate=None)
        try:
            run_result = drive(
                bus, plan, options, log_path, summary_path, prediction=load_predicted_torque(out)
            )
        except RunStoppedError as exc:
            return f"| {name} | stopped: {exc} | | | | | |"
    took = time.perf_counter() - start
    torque = run_result.torque
    outcome = "completed" if run_result.completed else run_result.reason.split(";")[0]
    if torque is None or torque.samples == 0:
        return f"| {name} | {outcome} | {took:.1f} | 0 | | | |"
    assert torque.rms_predicted_nm is not None and torque.rms_difference_nm is not None
    relative = torque.rms_difference_nm / max(torque.rms_predicted_nm, 1e-12)
    return (
        f"| {name} | {outcome} | {took:.1f} | {torque.samples} | "
        f"{torque.rms_predicted_nm:.4f} | {torque.rms_measured_nm:.4f} | "
        f"{torque.rms_difference_nm:.4f} ({100 * relative:.0f} %) |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--payload-g", type=float, default=0.0, help="on the first moving body (default 0)"
    )
    args = parser.parse_args()
    names = sorted(p.parent.name for p in EXAMPLES.glob("*/linkage.json"))
    print(
        f"virtual servo + MuJoCo on {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}; payload "
        f"{args.payload_g:g} g\n"
    )
    print(
        "| example | drive | wall time [s] | readings at constant speed | predicted rms [N m] "
        "| measured rms [N m] | difference rms [N m] |"
    )
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as scratch:
        for name in names:
            print(run(name, Path(scratch) / name, args.payload_g), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
