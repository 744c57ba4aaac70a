"""The bench rig: a Dynamixel X-series servo on the printed linkage's crank.

Control tables as data (`control_table`), a driver over the unmodified
``dynamixel_sdk`` (`driver`), bench runs with their safety stops and logs
(`session`), and a byte-exact Protocol 2.0 virtual servo for tests
(`rig.virtual_servo`, imported on its own so ``python -m linkwright.rig.virtual_servo`` runs clean).
"""

from linkwright.rig.control_table import (
    MODELS_BY_NAME,
    MODELS_BY_NUMBER,
    XL430_W250,
    XM430_W350,
    ServoModel,
)
from linkwright.rig.driver import ServoBus, ServoReading, latency_timer_warning, scan
from linkwright.rig.errors import (
    CommunicationError,
    HardwareFaultError,
    ModelMismatchError,
    PacketError,
    PortLostError,
    RunStoppedError,
    ServoError,
)
from linkwright.rig.session import DriveOptions, RunResult, drive, dry_run, prepare_servo
from linkwright.rig.trajectory import CrankPlan, Profile

__all__ = [
    "MODELS_BY_NAME",
    "MODELS_BY_NUMBER",
    "XL430_W250",
    "XM430_W350",
    "CommunicationError",
    "CrankPlan",
    "DriveOptions",
    "HardwareFaultError",
    "ModelMismatchError",
    "PacketError",
    "PortLostError",
    "Profile",
    "RunResult",
    "RunStoppedError",
    "ServoBus",
    "ServoError",
    "ServoModel",
    "ServoReading",
    "drive",
    "dry_run",
    "latency_timer_warning",
    "prepare_servo",
    "scan",
]
