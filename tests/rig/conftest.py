"""Fixtures of the rig tests: a virtual servo on a pty, an SDK port on it, a linkage folder."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from dynamixel_sdk import PacketHandler, PortHandler

from linkwright.rig.virtual_servo import VirtualServo

FAST_BPS = 1_000_000
# How long a run may take to stop, from the fault to the stop: on an idle machine under
# 0.5 s (a lost reply: the SDK's packet timeouts, under 1 s). A loaded machine (load 8 on
# 2 cores) stretches every step several times. A run that does not stop plays on for its 20
# cycles, most of a minute: far past this bound.
STOP_S = 3.0
# How far the log's last row may trail the stop (the logger's own lag, loaded likewise).
LOG_LAG_S = 1.5

# A crank-rocker (the tests/conftest.py four-bar): the crank q0-p1 starts at
# atan2(24, 18) = 53.13 deg, the first pose; two more poses further on.
LINKAGE = {
    "format": "linkwright/linkage@1",
    "units": "mm",
    "mechanism": "multibar",
    "joints": {
        "q0": {"xy": [0.0, 0.0], "ground": True},
        "r0": {"xy": [100.0, 0.0], "ground": True},
        "p1": {"xy": [18.0, 24.0]},
        "q1": {"xy": [110.0, 90.0]},
    },
    "links": [
        {"name": "crank", "joints": ["q0", "p1"]},
        {"name": "plate", "joints": ["p1", "q1"], "body": "plate"},
        {"name": "rocker1", "joints": ["r0", "q1"]},
    ],
    "slider": None,
    "crank": {"ground": "q0", "tip": "p1"},
    "pose_angles_deg": [53.13010235415598, 75.0, 100.0],
}


@pytest.fixture
def servo() -> Iterator[VirtualServo]:
    """An XM430-W350, ID 1, at 1 Mbps, served from a background thread."""
    with VirtualServo("xm430-w350", 1, FAST_BPS) as vs:
        yield vs


@pytest.fixture
def sdk(servo: VirtualServo) -> Iterator[tuple[PortHandler, PacketHandler]]:
    """The unmodified SDK's port and Protocol 2.0 packet handler, open on the servo."""
    port = PortHandler(servo.port_name)
    assert port.openPort() and port.setBaudRate(FAST_BPS)
    yield port, PacketHandler(2.0)
    port.closePort()


@pytest.fixture
def linkage_dir(tmp_path: Path) -> Path:
    """An OUT folder holding a tiny three-pose linkage.json."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "linkage.json").write_text(json.dumps(LINKAGE))
    return out
