"""The bench rig: a Dynamixel X-series servo on the printed linkage's crank.

Control tables as data (`control_table`), a driver over the unmodified
``dynamixel_sdk`` (`driver`), bench runs with their safety stops and logs
(`session`), and a byte-exact Protocol 2.0 virtual servo for tests
(`rig.virtual_servo`, imported on its own so ``python -m linkwright.rig.virtual_servo`` runs clean).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from linkwright.rig.control_table import (
        MODELS_BY_NAME,
        MODELS_BY_NUMBER,
        XL430_W250,
        XM430_W350,
        XM540_W270,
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

# Where each name lives: imported on first use (as SciPy does its submodules), so that
# `linkwright.rig.cli` builds its parser without loading dynamixel_sdk and pyserial.
_HOMES = {
    "MODELS_BY_NAME": "control_table",
    "MODELS_BY_NUMBER": "control_table",
    "XL430_W250": "control_table",
    "XM430_W350": "control_table",
    "XM540_W270": "control_table",
    "ServoModel": "control_table",
    "ServoBus": "driver",
    "ServoReading": "driver",
    "latency_timer_warning": "driver",
    "scan": "driver",
    "CommunicationError": "errors",
    "HardwareFaultError": "errors",
    "ModelMismatchError": "errors",
    "PacketError": "errors",
    "PortLostError": "errors",
    "RunStoppedError": "errors",
    "ServoError": "errors",
    "DriveOptions": "session",
    "RunResult": "session",
    "drive": "session",
    "dry_run": "session",
    "prepare_servo": "session",
    "CrankPlan": "trajectory",
    "Profile": "trajectory",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})


__all__ = [
    "MODELS_BY_NAME",
    "MODELS_BY_NUMBER",
    "XL430_W250",
    "XM430_W350",
    "XM540_W270",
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
