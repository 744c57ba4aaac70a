"""Control-loop rate of the rig against the virtual servo: one sync read + one sync write.

The virtual servo runs in its own process (as ``linkwright virtual-servo`` would), so
the figures include its wire timing (10 bits per byte at the baud rate, 500 us return
delay) but not a USB adapter's latency timer. Prints a markdown table; writes nothing.
"""

from __future__ import annotations

import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from linkwright.rig.driver import ServoBus
from linkwright.rig.errors import CommunicationError

BAUD_RATES_BPS = (57600, 1_000_000)
DURATION_S = 3.0


def measure(baud_bps: int) -> tuple[float, float, float, int]:
    """Loop rate (Hz), median and p99 cycle time (ms), missed replies at ``baud_bps``."""
    command = [sys.executable, "-m", "linkwright.rig.virtual_servo", "--baud", str(baud_bps)]
    root = Path(__file__).resolve().parents[1]
    server = subprocess.Popen(command, cwd=root, stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        port = server.stdout.readline().strip()
        with ServoBus(port, baud_bps, 1) as servo:
            servo.set_torque(True)
            goal_deg = servo.read_state().position_deg
            cycles_s: list[float] = []
            missed = 0
            end = time.perf_counter() + DURATION_S
            while time.perf_counter() < end:
                start = time.perf_counter()
                try:
                    servo.read_state()
                except CommunicationError:
                    missed += 1  # the SDK's 34 ms timeout: counted in the cycle times too
                servo.write_goal_deg(goal_deg)
                cycles_s.append(time.perf_counter() - start)
            servo.set_torque(False)
    finally:
        server.terminate()
        server.wait(timeout=5)
    cycles_s.sort()
    p99 = cycles_s[min(len(cycles_s) - 1, int(0.99 * len(cycles_s)))]
    rate_hz = len(cycles_s) / sum(cycles_s)
    return rate_hz, statistics.median(cycles_s) * 1e3, p99 * 1e3, missed


def main() -> None:
    print(
        f"Rig control loop (sync read of 21 bytes + sync write of Goal Position), "
        f"virtual XM430-W350, {platform.machine()}, Python {platform.python_version()}"
    )
    print()
    print(
        "| baud (bps) | loop rate (Hz) | median cycle (ms) | p99 cycle (ms) "
        "| wire time (ms) | missed replies |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for baud in BAUD_RATES_BPS:
        rate_hz, median_ms, p99_ms, missed = measure(baud)
        # sync read 15 B out + 32 B back + 500 us return delay, sync write 17 B
        wire_ms = (15 + 32 + 17) * 10 / baud * 1e3 + 0.5
        print(
            f"| {baud} | {rate_hz:.0f} | {median_ms:.2f} | {p99_ms:.2f} | {wire_ms:.2f} "
            f"| {missed} |"
        )


if __name__ == "__main__":
    main()
