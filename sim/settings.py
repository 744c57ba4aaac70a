"""How ``verify`` drives the crank (`VerifySettings`), its bounds, and its "no".

Nothing heavy imported, so that the command line's parser can show the defaults and
choices without loading MuJoCo; `verify` and `model` re-export these names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from linkwright.sim.servo import DEFAULT_SERVO
from linkwright.synthesis.errors import NoSolutionError

GRAVITY_MODES = ("plane", "down", "none")

DEFAULT_SPEED_RPM = 10.0
DEFAULT_SAFETY_FACTOR = 2.0

# Bounds, so that one number cannot ask for a simulation without end.
MAX_SIMULATED_S = 600.0
MAX_SAFETY_FACTOR = 100.0
MAX_PAYLOAD_G = 1e6


class VerificationError(NoSolutionError):
    """The physics ran and the linkage does not pass (exit status 1)."""


@dataclass(frozen=True, slots=True)
class VerifySettings:
    """How to drive the crank: which servo, how fast, in which gravity, with what load."""

    servo: str = DEFAULT_SERVO
    speed_rpm: float = DEFAULT_SPEED_RPM
    gravity: str = "plane"
    payloads_g: Mapping[str, float] = field(default_factory=dict)
    safety_factor: float = DEFAULT_SAFETY_FACTOR
