"""Wall time of `verify` per bundled example, and how well physics and kinematics agree.

For every ``examples/<name>/`` with a ``linkage.json``: the median wall time of
`sim.verify.verify_folder` (the folder's stack.json; build, physics, analysis; no plots,
no rendering) at the CLI's defaults (XM430-W350, 10 rpm, gravity in the plane), then the
agreement figures of the last run. An example whose parts cannot be stacked is a row
saying so. Prints a markdown table; writes nothing.

    .venv/bin/python benchmarks/verify.py [--repeat 3] [--speed-rpm 10]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from linkwright.sim.verify import (
    DEFAULT_SPEED_RPM,
    Verification,
    VerificationError,
    VerifySettings,
    verify_folder,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run(name: str, repeat: int, settings: VerifySettings) -> tuple[list[float], Verification]:
    times = []
    result = None
    for _ in range(repeat):
        start = time.perf_counter()
        result = verify_folder(EXAMPLES / name, settings)
        times.append(time.perf_counter() - start)
    assert result is not None
    return times, result


def _g(value: float | None, fmt: str) -> str:
    return "n/a" if value is None else format(value, fmt)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--speed-rpm", type=float, default=DEFAULT_SPEED_RPM)
    args = parser.parse_args()
    settings = VerifySettings(speed_rpm=args.speed_rpm)
    names = sorted(p.parent.name for p in EXAMPLES.glob("*/linkage.json"))
    print(
        f"`verify` on {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}; median of {args.repeat}; "
        f"{settings.servo}, {settings.speed_rpm:g} rpm, gravity {settings.gravity}\n"
    )
    print(
        "| example | wall time [s] | sim time [s] | steps | loop closure max [mm] "
        "| pose error max [mm] / [deg] | torque fwd vs inverse [% of peak] | peak torque [N m] "
        "| min clearance [mm] | passed |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        try:
            times, r = run(name, args.repeat, settings)
        except VerificationError as exc:
            print(f"| {name} | | | | | | | | | no: {str(exc)[:70]}... |")
            continue
        rec = r.record
        steps = round(rec["motion"]["duration_s"] / rec["model"]["timestep_s"])
        agreement = rec["torque"]["inverse_agreement"]
        pose = rec["pose_error"]
        why = "" if r.passed else f" ({len(r.failures)}: {r.failures[0][:60]}...)"
        print(
            f"| {name} | {statistics.median(times):.3f} | {rec['motion']['duration_s']:.2f} "
            f"| {steps} | {_g(rec['loop_closure']['max_mm'], '.1e')} "
            f"| {_g(pose['max_mm'], '.1e')} / {_g(pose['max_deg'], '.1e')} "
            f"| {_g(None if agreement is None else 100 * agreement, '.3f')} "
            f"| {rec['torque']['peak_Nm']:.3f} | {_g(rec['clearance']['min_mm'], '.1f')} "
            f"| {'yes' if r.passed else 'no' + why} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
