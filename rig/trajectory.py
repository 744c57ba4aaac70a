"""The crank trajectory of a bench run: the moves through a linkage's poses and their timing.

A plan goes from the first pose through every pose to the last and back, `cycles`
times, dwelling at each; each move is the servo's own trapezoidal velocity profile,
so the timing here follows the e-manual's profile equations in the servo's units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from linkwright.rig.control_table import ACCEL_REV_PER_MIN2_PER_UNIT, VELOCITY_RPM_PER_UNIT

FloatArray = NDArray[np.float64]


def profile_velocity_units(speed_rpm: float) -> int:
    """Profile Velocity (112) register value for ``speed_rpm`` (at least 1: 0 means no profile)."""
    return max(1, round(speed_rpm / VELOCITY_RPM_PER_UNIT))


def profile_acceleration_units(accel_rpm_per_s: float) -> int:
    """Profile Acceleration (108) register value for ``accel_rpm_per_s``.

    The register counts 214.577 rev/min^2, and rev/min^2 = rpm/s * 60.
    """
    return max(1, round(accel_rpm_per_s * 60.0 / ACCEL_REV_PER_MIN2_PER_UNIT))


@dataclass(frozen=True, slots=True)
class Profile:
    """A velocity-based trapezoidal profile: peak speed and acceleration in degrees."""

    speed_deg_s: float
    accel_deg_s2: float

    @classmethod
    def from_units(cls, velocity_units: int, acceleration_units: int) -> Profile:
        """The profile the servo runs for these Profile Velocity/Acceleration register values."""
        speed_rpm = velocity_units * VELOCITY_RPM_PER_UNIT
        accel_rev_min2 = acceleration_units * ACCEL_REV_PER_MIN2_PER_UNIT
        return cls(speed_rpm * 6.0, accel_rev_min2 * 360.0 / 3600.0)

    def duration_s(self, distance_deg: float) -> float:
        """Time to cover ``distance_deg`` from rest to rest (triangular when it is short)."""
        d = abs(distance_deg)
        v, a = self.speed_deg_s, self.accel_deg_s2
        if d <= v * v / a:
            return 2.0 * math.sqrt(d / a)
        return d / v + v / a

    def position_deg(self, distance_deg: float, t_s: float) -> float:
        """Distance travelled at ``t_s`` into the move (signed like ``distance_deg``)."""
        d = abs(distance_deg)
        v, a = self.speed_deg_s, self.accel_deg_s2
        total = self.duration_s(d)
        t = min(max(t_s, 0.0), total)
        peak = min(v, math.sqrt(d * a))
        ramp = peak / a
        if t < ramp:
            s = 0.5 * a * t * t
        elif t < total - ramp:
            s = 0.5 * a * ramp * ramp + peak * (t - ramp)
        else:
            s = d - 0.5 * a * (total - t) ** 2
        return math.copysign(min(s, d), distance_deg)


@dataclass(frozen=True, slots=True)
class Move:
    """One move of a plan: to ``target_deg`` (servo frame: 0 at the first pose), then dwell."""

    pose_index: int
    start_deg: float
    target_deg: float
    duration_s: float
    dwell_s: float


@dataclass(frozen=True, slots=True)
class CrankPlan:
    """The moves of a bench run. ``pose_angles_deg`` is ``(N,) float64``, monotonic."""

    pose_angles_deg: FloatArray
    profile: Profile
    moves: tuple[Move, ...]
    cycles: int

    def __post_init__(self) -> None:
        if self.pose_angles_deg.ndim != 1 or self.pose_angles_deg.shape[0] < 2:
            raise ValueError(f"need (N,) pose angles with N >= 2, got {self.pose_angles_deg.shape}")

    @classmethod
    def through_poses(
        cls,
        pose_angles_deg: ArrayLike,
        *,
        cycles: int,
        profile: Profile,
        dwell_s: float,
    ) -> CrankPlan:
        """First pose -> each pose -> last pose -> back to the first, ``cycles`` times."""
        angles = np.asarray(pose_angles_deg, dtype=np.float64)
        if angles.ndim != 1 or angles.shape[0] < 2:
            raise ValueError(f"need (N,) pose angles with N >= 2, got shape {angles.shape}")
        relative = angles - angles[0]
        n = angles.shape[0]
        order = list(range(1, n)) + list(range(n - 2, -1, -1))
        moves: list[Move] = []
        position = 0.0
        for _ in range(cycles):
            for index in order:
                target = float(relative[index])
                moves.append(
                    Move(index, position, target, profile.duration_s(target - position), dwell_s)
                )
                position = target
        return cls(angles, profile, tuple(moves), cycles)

    @property
    def total_s(self) -> float:
        return sum(move.duration_s + move.dwell_s for move in self.moves)

    def crank_deg(self, servo_deg: float) -> float:
        """The linkage's crank angle for a servo-frame angle (servo zero = first pose)."""
        return float(self.pose_angles_deg[0]) + servo_deg
