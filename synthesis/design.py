"""The input model, ``design.json``: fixed and moving bodies, key poses, regions, settings.

Owns reading, validating, writing: every problem in a file is reported once, here, as a
`DesignError` naming the file and the field; the rest of linkwright trusts a `Design`.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, NamedTuple, cast

import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import LinearRing, MultiPoint, Polygon

from linkwright.synthesis.errors import DesignError
from linkwright.synthesis.fileio import read_json, write_json_atomic
from linkwright.synthesis.geometry import FloatArray, Pose, signed_area
from linkwright.synthesis.limits import (
    MAX_ITERATIONS,
    MAX_PARTICLES,
    MAX_SAMPLES,
    MAX_SEED,
    MAX_SIGMA,
    MAX_STEP_DEG,
    MAX_WEIGHT,
    MIN_STEP_DEG,
)
from linkwright.synthesis.linkage import MECHANISMS as LINKAGE_MECHANISMS
from linkwright.synthesis.linkage import MechanismName

DESIGN_FORMAT = "linkwright/design@1"
# What a design may ask for: a mechanism type, or "auto" (every type that can carry it).
MechanismChoice = Literal["auto", MechanismName]
MECHANISMS: tuple[MechanismChoice, ...] = ("auto", *LINKAGE_MECHANISMS)
UNITS = ("mm",)

# A polygon whose |area| (or its points' convex hull area) is below this fraction of its
# bounding-box diagonal squared is degenerate. Relative, so the test means the same at any
# scale; the shoelace formula's rounding error is ~1e-16 of diagonal^2, far below it, while
# a real sliver (1000 mm x 0.01 mm is 1e-5 of diagonal^2) stays well above it.
_MIN_RELATIVE_AREA = 1e-9

# Degrees are written to files with this many decimals: parse -> to_json -> parse is then
# exact for any angle a person typed (degrees(radians(6)) is 6.000000000000001), and an
# angle computed in code moves by at most 5e-10 deg.
_THETA_DEG_DECIMALS = 9


def _frozen_points(points: ArrayLike, what: str, min_points: int) -> FloatArray:
    """A read-only ``(P, 2) float64`` copy of ``points``, counter-clockwise, P >= min_points."""
    array = np.array(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < min_points:
        raise ValueError(f"{what}: expected shape (P >= {min_points}, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what}: expected finite coordinates")
    if signed_area(array) <= 0.0:
        raise ValueError(f"{what}: expected a counter-clockwise polygon (positive area)")
    array.setflags(write=False)
    return array


def _arrays_equal(a: Sequence[FloatArray], b: Sequence[FloatArray]) -> bool:
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


@dataclass(frozen=True, slots=True, eq=False)
class FixedBody:
    """A body fixed to the ground.

    polygon: ``(P, 2) float64`` outline in the world frame [mm], counter-clockwise.
    """

    name: str
    polygon: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygon", _frozen_points(self.polygon, self.name, 3))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FixedBody):
            return NotImplemented
        return self.name == other.name and np.array_equal(self.polygon, other.polygon)


@dataclass(frozen=True, slots=True, eq=False)
class MovingBody:
    """A body the linkage must carry through its key poses, in order.

    polygon: ``(P, 2) float64`` outline in the body's own frame [mm], counter-clockwise.
    poses: the N poses of the body frame in the world frame.
    linkage_region: ``(R, 2) float64`` world-frame area [mm], counter-clockwise, where the
    joints attached to this body may be placed.
    avoid_regions: each ``(R, 2) float64`` world frame [mm], counter-clockwise: areas this
    body's own linkage keeps out of (the links whose joints are all on this body or the
    ground), as the original tool's per-body linkage_avoidance; links that join two moving
    bodies are not held to them.
    region_defaulted: the file drew no region for this body and `linkage_region` is the
    original tools' default (`synthesis.design_xml.default_region`), not the user's choice.
    """

    name: str
    polygon: FloatArray
    poses: tuple[Pose, ...]
    linkage_region: FloatArray
    avoid_regions: tuple[FloatArray, ...] = ()
    region_defaulted: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygon", _frozen_points(self.polygon, self.name, 3))
        region = _frozen_points(self.linkage_region, f"{self.name}.linkage_region", 3)
        object.__setattr__(self, "linkage_region", region)
        avoid = tuple(
            _frozen_points(r, f"{self.name}.avoid_regions[{i}]", 3)
            for i, r in enumerate(self.avoid_regions)
        )
        object.__setattr__(self, "avoid_regions", avoid)
        object.__setattr__(self, "poses", tuple(self.poses))
        if len(self.poses) < 2:
            raise ValueError(f"{self.name}: expected at least 2 poses, got {len(self.poses)}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MovingBody):
            return NotImplemented
        return (
            self.name == other.name
            and self.poses == other.poses
            and np.array_equal(self.polygon, other.polygon)
            and np.array_equal(self.linkage_region, other.linkage_region)
            and _arrays_equal(self.avoid_regions, other.avoid_regions)
            and self.region_defaulted == other.region_defaulted
        )

    def pose_array(self) -> FloatArray:
        """``(N, 3) float64``: one row ``[x_mm, y_mm, theta_rad]`` per pose."""
        return np.stack([pose.as_array() for pose in self.poses])

    def bounding_box_min_side_mm(self) -> float:
        """The paper's d: the shorter side of the axis-aligned box around `polygon` [mm]."""
        return float(np.min(np.ptp(self.polygon, axis=0)))


# The ground pivots a lock can name, as linkage.json names them. Every family has the
# crank's pivot q0; the chain of any K (the 4R four-bar, the Watt-I six-bar) also has r0,
# the pivot of body 1's rocker; the four-bars in series (K >= 2: the Watt-II six-bar) have
# r0 to r_{K-1}, r_k the pivot of the rocker that carries body k + 1; the RRRP
# slider-crank has q0 alone (its slider runs on a guide, not about a pivot).
def lockable_pivots(n_bodies: int) -> tuple[str, ...]:
    """The ground joints some family for ``n_bodies`` moving bodies has: q0, r0 ... r_{K-1}
    (r0 alone for one body)."""
    return ("q0", *(f"r{k}" for k in range(max(1, n_bodies))))


@dataclass(frozen=True, slots=True, eq=False)
class PivotLock:
    """A ground pivot held where the user put it, for the next synthesis.

    joint: the ground joint, as linkage.json names it (`lockable_pivots`).
    points: ``(1, 2) float64`` the point it is locked at, or ``(2, 2) float64`` the ends of
    the segment it is kept on [mm], world frame.
    """

    joint: str
    points: FloatArray

    def __post_init__(self) -> None:
        array = np.array(self.points, dtype=np.float64)
        if array.ndim != 2 or array.shape[0] not in (1, 2) or array.shape[1] != 2:
            raise ValueError(f"{self.joint}: expected shape (1 or 2, 2), got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{self.joint}: expected finite coordinates")
        if array.shape[0] == 2 and np.array_equal(array[0], array[1]):
            raise ValueError(f"{self.joint}: the segment's ends coincide")
        array.setflags(write=False)
        object.__setattr__(self, "points", array)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PivotLock):
            return NotImplemented
        return self.joint == other.joint and np.array_equal(self.points, other.points)

    @property
    def on_segment(self) -> bool:
        """Whether the pivot slides on a segment (else it is locked at a point)."""
        return bool(self.points.shape[0] == 2)

    def to_json(self) -> dict[str, Any]:
        """The ``pivot_locks[]`` entry: ``{joint, at: [x, y]}`` or ``{joint, segment}``."""
        where = "segment" if self.on_segment else "at"
        return {
            "joint": self.joint,
            where: self.points.tolist() if self.on_segment else self.points[0].tolist(),
        }


@dataclass(frozen=True, slots=True)
class Weights:
    """Weights of the soft costs (the papers' defaults); dimensionless, >= 0."""

    accuracy: float = 1.0
    smoothness: float = 1.0
    location: float = 10.0
    size: float = 1.0


@dataclass(frozen=True, slots=True)
class SearchSettings:
    """How hard to search: sampling, particle filter, checks (the papers' defaults).

    sigma: spread of the particle filter's perturbations, in units of the body size d.
    min_transmission_deg: smallest acceptable transmission angle [deg].
    step_deg: crank step of the defect and collision checks [deg].
    """

    samples: int = 100000
    sigma: float = 0.5
    particles: int = 100
    iterations: int = 20
    min_transmission_deg: float = 10.0
    step_deg: float = 1.0
    seed: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class Design:
    """A validated ``design.json``: what to move, where to, where the linkage may go.

    avoid_regions: each ``(R, 2) float64`` world frame [mm], counter-clockwise; no link
    may enter them.
    pivot_locks: ground pivots held at a point or on a segment, at most one per joint.
    """

    name: str
    units: str
    fixed_bodies: tuple[FixedBody, ...]
    moving_bodies: tuple[MovingBody, ...]
    avoid_regions: tuple[FloatArray, ...]
    mechanism: MechanismChoice
    weights: Weights
    search: SearchSettings
    pivot_locks: tuple[PivotLock, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed_bodies", tuple(self.fixed_bodies))
        object.__setattr__(self, "moving_bodies", tuple(self.moving_bodies))
        object.__setattr__(self, "pivot_locks", tuple(self.pivot_locks))
        locked = [lock.joint for lock in self.pivot_locks]
        if len(set(locked)) != len(locked):
            raise ValueError(f"pivot_locks: at most one lock per joint, got {locked}")
        regions = tuple(
            _frozen_points(region, f"avoid_regions[{i}]", 3)
            for i, region in enumerate(self.avoid_regions)
        )
        object.__setattr__(self, "avoid_regions", regions)
        if self.units not in UNITS:
            raise ValueError(f"units: expected one of {', '.join(UNITS)}, got {self.units!r}")
        if self.mechanism not in MECHANISMS:
            raise ValueError(
                f"mechanism: expected one of {', '.join(MECHANISMS)}, got {self.mechanism!r}"
            )
        if not self.moving_bodies:
            raise ValueError("expected at least one moving body")
        counts = {len(body.poses) for body in self.moving_bodies}
        if len(counts) != 1:
            raise ValueError(f"moving bodies have different numbers of poses: {sorted(counts)}")
        names = [b.name for b in self.fixed_bodies] + [b.name for b in self.moving_bodies]
        if len(set(names)) != len(names):
            raise ValueError(f"body names must be unique, got {names}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Design):
            return NotImplemented
        return (
            self.name == other.name
            and self.units == other.units
            and self.fixed_bodies == other.fixed_bodies
            and self.moving_bodies == other.moving_bodies
            and _arrays_equal(self.avoid_regions, other.avoid_regions)
            and self.mechanism == other.mechanism
            and self.weights == other.weights
            and self.search == other.search
            and self.pivot_locks == other.pivot_locks
        )

    @property
    def n_bodies(self) -> int:
        """K, the number of moving bodies."""
        return len(self.moving_bodies)

    @property
    def n_poses(self) -> int:
        """N, the number of key poses every moving body passes through."""
        return len(self.moving_bodies[0].poses)

    def moving_body(self, name: str) -> MovingBody:
        for body in self.moving_bodies:
            if body.name == name:
                return body
        valid = ", ".join(body.name for body in self.moving_bodies)
        raise ValueError(f"no moving body named {name!r}; moving bodies: {valid}")

    def summary(self) -> str:
        """``bed, 1 fixed body, 1 moving body x 3 poses, 1 linkage region, 0 avoid regions``."""

        def count(n: int, one: str, many: str) -> str:
            return f"{n} {one if n == 1 else many}"

        return ", ".join(
            [
                self.name,
                count(len(self.fixed_bodies), "fixed body", "fixed bodies"),
                f"{count(self.n_bodies, 'moving body', 'moving bodies')} x {self.n_poses} poses",
                # One per moving body: design.json has no other kind.
                count(self.n_bodies, "linkage region", "linkage regions") + self._defaulted(),
                count(
                    len(self.avoid_regions) + sum(len(b.avoid_regions) for b in self.moving_bodies),
                    "avoid region",
                    "avoid regions",
                ),
            ]
        )

    def _defaulted(self) -> str:
        """`` (body2's defaulted: ...)`` naming the bodies whose region the file did not
        draw, or nothing."""
        names = [b.name for b in self.moving_bodies if b.region_defaulted]
        if not names:
            return ""
        owned = [f"{n}'s" for n in names]
        whose = owned[0] if len(owned) == 1 else ", ".join(owned[:-1]) + " and " + owned[-1]
        return (
            f" ({whose} defaulted to the original tools' box around the fixed bodies and "
            "the body's first pose)"
        )

    def to_json(self) -> dict[str, Any]:
        """The ``design.json`` object, with every default written out.

        Angles go back to degrees, rounded to 9 decimals (see `_THETA_DEG_DECIMALS`).
        """
        return {
            "format": DESIGN_FORMAT,
            "name": self.name,
            "units": self.units,
            "fixed_bodies": [
                {"name": body.name, "polygon": body.polygon.tolist()} for body in self.fixed_bodies
            ],
            "moving_bodies": [
                {
                    "name": body.name,
                    "polygon": body.polygon.tolist(),
                    "poses": [
                        {
                            "x": pose.x_mm,
                            "y": pose.y_mm,
                            "theta_deg": round(math.degrees(pose.theta_rad), _THETA_DEG_DECIMALS),
                        }
                        for pose in body.poses
                    ],
                    "linkage_region": body.linkage_region.tolist(),
                    **(
                        {"avoid_regions": [r.tolist() for r in body.avoid_regions]}
                        if body.avoid_regions
                        else {}
                    ),
                    **({"region_defaulted": True} if body.region_defaulted else {}),
                }
                for body in self.moving_bodies
            ],
            "avoid_regions": [region.tolist() for region in self.avoid_regions],
            "mechanism": self.mechanism,
            "weights": {f.name: getattr(self.weights, f.name) for f in fields(Weights)},
            "search": {f.name: getattr(self.search, f.name) for f in fields(SearchSettings)},
            **(
                {"pivot_locks": [lock.to_json() for lock in self.pivot_locks]}
                if self.pivot_locks
                else {}
            ),
        }


class _Range(NamedTuple):
    """The numbers a setting accepts: ``low <= v`` (or ``<``), ``v <= high`` (or ``<``)."""

    integer: bool
    low: float
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def contains(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        if self.high is None:
            return above
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a finite number"
        if self.high is None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
        low, high = (
            (str(int(self.low)), str(int(self.high)))
            if self.integer
            else (f"{self.low:g}", f"{self.high:g}")
        )
        return f"{kind} in {left}{low}, {high}{right}"


# The search's bounds (MAX_SAMPLES, MAX_SEED, ...) are in `limits`, light for the command
# line's parser. Coordinates within a kilometre, pose angles within ten turns, outlines of
# at most this many points.
MAX_COORD_MM = 1e6
MAX_THETA_DEG = 3600.0
MAX_POLYGON_POINTS = 10_000
MAX_POSES = 100
MAX_MOVING_BODIES = 16
MAX_ITEMS = 1000  # fixed bodies, avoid regions (each list)
_WEIGHT_RANGE = _Range(integer=False, low=0.0, high=MAX_WEIGHT)
_SEARCH_RANGES = {
    "samples": _Range(integer=True, low=1, high=MAX_SAMPLES),
    "sigma": _Range(integer=False, low=0.0, high=MAX_SIGMA),
    "particles": _Range(integer=True, low=1, high=MAX_PARTICLES),
    "iterations": _Range(integer=True, low=0, high=MAX_ITERATIONS),
    "min_transmission_deg": _Range(integer=False, low=0.0, high=90.0, high_open=True),
    "step_deg": _Range(integer=False, low=MIN_STEP_DEG, high=MAX_STEP_DEG),
    "seed": _Range(integer=True, low=0, high=MAX_SEED),
}
_TOP_KEYS = (
    "format",
    "name",
    "units",
    "fixed_bodies",
    "moving_bodies",
    "avoid_regions",
    "mechanism",
    "weights",
    "search",
    "pivot_locks",
)
_TOP_REQUIRED = ("format", "name", "fixed_bodies", "moving_bodies")
_FIXED_KEYS = ("name", "polygon")
_MOVING_KEYS = ("name", "polygon", "poses", "linkage_region", "avoid_regions", "region_defaulted")
_MOVING_REQUIRED = ("name", "polygon", "poses", "linkage_region")
_POSE_KEYS = ("x", "y", "theta_deg")
_LOCK_KEYS = ("joint", "at", "segment")


def _describe(value: object) -> str:
    """A short JSON-like rendering of a found value, for messages."""
    if isinstance(value, str):
        text = repr(value)
    elif isinstance(value, dict):
        return "an object"
    else:
        try:
            text = json.dumps(value)
        except (TypeError, ValueError):
            text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _key(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _finite(value: object) -> float | None:
    """`value` as a float if it is a finite JSON number, else None (bool is not a number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:  # an integer literal too large for a float
        return None
    return number if math.isfinite(number) else None


class _Reader:
    """Validates one decoded JSON value; every failure names `source` and a field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str | None, message: str) -> DesignError:
        return DesignError(self.source, path or None, message)

    def mapping(
        self, value: object, path: str, allowed: Sequence[str], required: Sequence[str]
    ) -> dict[str, object]:
        if not isinstance(value, dict):
            what = f"an object with keys {', '.join(allowed)}"
            raise self.fail(path, f"expected {what}, got {_describe(value)}")
        for key in value:
            if key not in allowed:
                raise self.fail(
                    _key(path, str(key)), f"unknown key {key!r}; allowed: {', '.join(allowed)}"
                )
        for key in required:
            if key not in value:
                raise self.fail(_key(path, key), "required key is missing")
        return value

    def items(
        self,
        value: object,
        path: str,
        min_items: int,
        what: str,
        max_items: int | None = MAX_ITEMS,
    ) -> list[object]:
        if not isinstance(value, list) or len(value) < min_items:
            raise self.fail(path, f"expected {what}, got {_describe(value)}")
        if max_items is not None and len(value) > max_items:
            raise self.fail(path, f"expected at most {max_items} items, got {len(value)}")
        return value

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(path, f"expected a non-empty string, got {_describe(value)}")
        if any(ord(ch) < 32 or ord(ch) == 127 for ch in value):
            # MuJoCo's names are C strings (a NUL ends one), and messages are one line.
            raise self.fail(path, f"control characters are not allowed, got {value!r}")
        return value

    def boolean(self, value: object, path: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(path, f"expected true or false, got {_describe(value)}")
        return value

    def choice(self, value: object, path: str, choices: Sequence[str]) -> str:
        if not isinstance(value, str) or value not in choices:
            options = ", ".join(repr(c) for c in choices)
            raise self.fail(path, f"expected one of {options}, got {_describe(value)}")
        return value

    def number(self, value: object, path: str, limit: float = MAX_COORD_MM) -> float:
        """A finite number within +-limit (default: a coordinate's, in mm)."""
        number = _finite(value)
        if number is None:
            raise self.fail(path, f"expected a finite number, got {_describe(value)}")
        if abs(number) > limit:
            raise self.fail(path, f"expected a number within +-{limit:g}, got {number:g}")
        return number

    def ranged(self, value: object, path: str, allowed: _Range) -> int | float:
        number: int | float | None
        if allowed.integer:
            # 10.0 is rejected too: a count written as a float is usually a slip.
            number = value if isinstance(value, int) and not isinstance(value, bool) else None
        else:
            number = _finite(value)
        if number is None or not allowed.contains(number):
            raise self.fail(path, f"expected {allowed.describe()}, got {_describe(value)}")
        return number

    def polygon(self, value: object, path: str) -> FloatArray:
        """A simple polygon as ``(P, 2) float64``, turned counter-clockwise if it was not."""
        items = self.items(value, path, 3, "a list of at least 3 points [x, y]", None)
        if len(items) > MAX_POLYGON_POINTS:
            raise self.fail(path, f"expected at most {MAX_POLYGON_POINTS} points, got {len(items)}")
        points = np.empty((len(items), 2), dtype=np.float64)
        for i, item in enumerate(items):
            point_path = f"{path}[{i}]"
            if not isinstance(item, list) or len(item) != 2:
                raise self.fail(point_path, f"expected a point [x, y], got {_describe(item)}")
            for j in range(2):
                points[i, j] = self.number(item[j], f"{point_path}[{j}]")
        last = len(points) - 1
        for i in range(1, len(points)):
            if np.array_equal(points[i], points[i - 1]):
                raise self.fail(
                    f"{path}[{i}]",
                    f"repeats point {i - 1} {points[i].tolist()}; expected distinct neighbours",
                )
        if np.array_equal(points[last], points[0]):
            raise self.fail(
                f"{path}[{last}]",
                f"repeats the first point {points[0].tolist()}; the polygon closes itself, "
                "so do not repeat the first point at the end",
            )
        limit = _MIN_RELATIVE_AREA * float(np.sum(np.ptp(points, axis=0) ** 2))
        area = signed_area(points)
        ring = LinearRing(points)
        shape = Polygon(ring)
        # Collinear points first: their ring also folds on itself, but "collinear" says why.
        if MultiPoint(points).convex_hull.area <= limit:
            raise self.fail(path, "expected a polygon with nonzero area, got collinear points")
        if not ring.is_simple or not shape.is_valid:
            reason = shapely.is_valid_reason(shape)
            raise self.fail(path, f"expected a simple polygon (edges must not cross), got {reason}")
        if abs(area) <= limit:
            raise self.fail(path, f"expected a polygon with nonzero area, got area {area:g} mm^2")
        if area < 0.0:
            # Clockwise is a drawing habit, not an error: keep the first vertex, reverse.
            points = np.concatenate([points[:1], points[:0:-1]])
        return points

    def point(self, value: object, path: str) -> FloatArray:
        """A point [x, y] as ``(2,) float64`` [mm]."""
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(path, f"expected a point [x, y], got {_describe(value)}")
        return np.array([self.number(value[j], f"{path}[{j}]") for j in range(2)])

    def pose(self, value: object, path: str) -> Pose:
        pose = self.mapping(value, path, _POSE_KEYS, _POSE_KEYS)
        return Pose(
            x_mm=self.number(pose["x"], _key(path, "x")),
            y_mm=self.number(pose["y"], _key(path, "y")),
            theta_rad=math.radians(
                self.number(pose["theta_deg"], _key(path, "theta_deg"), MAX_THETA_DEG)
            ),
        )

    def settings(self, value: object, path: str, ranges: dict[str, _Range]) -> dict[str, Any]:
        """The keys given in a partial settings object; the dataclass fills the rest."""
        given = self.mapping(value, path, tuple(ranges), ())
        return {key: self.ranged(item, _key(path, key), ranges[key]) for key, item in given.items()}


# Two key poses closer than this are one pose.
_SAME_POSE_MM = 1e-6
_SAME_POSE_RAD = math.radians(1e-6)


def _check_every_step_moves(moving: Sequence[MovingBody], read: _Reader) -> None:
    """Consecutive key poses where no body moves ask for a motion of length zero: the
    synthesis would pass them with any linkage at all (it used to, with a full sweep)."""
    poses = np.stack([body.pose_array() for body in moving])  # (K, N, 3)
    step = np.abs(np.diff(poses, axis=1))  # (K, N - 1, 3)
    still = np.all(step[..., :2] <= _SAME_POSE_MM, axis=-1) & (step[..., 2] <= _SAME_POSE_RAD)
    for j in np.flatnonzero(np.all(still, axis=0)):
        which = "every moving body" if len(moving) > 1 else f"body {moving[0].name!r}"
        raise read.fail(
            f"moving_bodies[0].poses[{j + 1}]",
            f"the same as poses[{j}] for {which}: consecutive key poses must differ "
            "(nothing moves between them); delete the repeated pose",
        )


def _pivot_locks(
    value: object,
    read: _Reader,
    n_bodies: int,
    mechanism: MechanismChoice,
    avoid: Sequence[FloatArray],
) -> tuple[PivotLock, ...]:
    """``pivot_locks``: each names a ground pivot some family the design tries has, once,
    at a point or on a segment of nonzero length that no shared avoid region swallows."""
    lockable: tuple[str, ...]
    if mechanism == "slider_crank":
        lockable, whose = ("q0",), "the slider-crank has one ground pivot"
    else:
        lockable = lockable_pivots(n_bodies)
        bodies = "1 moving body" if n_bodies == 1 else f"{n_bodies} moving bodies"
        whose = f"the families for {bodies} have ground pivots"
    listed = ", ".join(repr(j) for j in lockable)
    items = read.items(value, "pivot_locks", 0, "a list of locks {joint, at} or {joint, segment}")
    if len(items) > len(lockable):
        raise read.fail(
            "pivot_locks",
            f"{len(items)} locks, but {whose} {listed}: at most {len(lockable)} can be locked",
        )
    shapes = [Polygon(region) for region in avoid]
    taken: dict[str, str] = {}
    locks = []
    for i, item in enumerate(items):
        path = f"pivot_locks[{i}]"
        lock = read.mapping(item, path, _LOCK_KEYS, ("joint",))
        joint = read.string(lock["joint"], f"{path}.joint")
        if joint not in lockable:
            raise read.fail(f"{path}.joint", f"no ground pivot {joint!r}: {whose} {listed}")
        if joint in taken:
            raise read.fail(f"{path}.joint", f"{joint!r} is locked already by {taken[joint]}")
        taken[joint] = path
        if ("at" in lock) == ("segment" in lock):
            raise read.fail(
                path,
                "expected exactly one of 'at' (the point [x, y] the pivot is locked at) and "
                "'segment' (the two ends [[x, y], [x, y]] of the segment it slides on)",
            )
        if "at" in lock:
            where = f"{path}.at"
            points = read.point(lock["at"], where)[None, :]
            shape: Any = shapely.Point(points[0])
        else:
            where = f"{path}.segment"
            ends = read.items(lock["segment"], where, 2, "two points [[x, y], [x, y]]", 2)
            points = np.stack([read.point(end, f"{where}[{j}]") for j, end in enumerate(ends)])
            length = float(np.hypot(*(points[1] - points[0])))
            if length <= _SAME_POSE_MM:
                raise read.fail(
                    where,
                    f"the ends are {length:g} mm apart; a segment needs a length "
                    "(to lock the pivot at a point, use 'at')",
                )
            shape = shapely.LineString(points)
        for r, region in enumerate(shapes):
            if region.contains(shape):
                raise read.fail(
                    where,
                    f"inside avoid_regions[{r}], which no link may enter; "
                    "a pivot there cannot carry one",
                )
        locks.append(PivotLock(joint, points))
    return tuple(locks)


def parse_design(data: object, source: str) -> Design:
    """Validate a decoded ``design.json`` value; `source` names the file in messages.

    Raises `DesignError` with the path of the first offending field.
    """
    read = _Reader(source)
    if not isinstance(data, dict):
        raise read.fail(None, f"expected a JSON object at the top level, got {_describe(data)}")
    if "format" not in data:
        raise read.fail("format", f"required key is missing; expected {DESIGN_FORMAT!r}")
    if data["format"] != DESIGN_FORMAT:
        raise read.fail("format", f"expected {DESIGN_FORMAT!r}, got {_describe(data['format'])}")
    top = read.mapping(data, "", _TOP_KEYS, _TOP_REQUIRED)

    name = read.string(top["name"], "name")
    units = read.choice(top.get("units", "mm"), "units", UNITS)
    mechanism = cast(
        MechanismChoice, read.choice(top.get("mechanism", "auto"), "mechanism", MECHANISMS)
    )

    seen: dict[str, str] = {}  # body name -> path of its first use

    def body_name(value: object, path: str) -> str:
        body = read.string(value, path)
        if body in seen:
            raise read.fail(
                path, f"duplicate body name {body!r} (also {seen[body]}); names must be unique"
            )
        seen[body] = path
        return body

    fixed: list[FixedBody] = []
    fixed_items = read.items(top["fixed_bodies"], "fixed_bodies", 0, "a list of bodies")
    for i, item in enumerate(fixed_items):
        path = f"fixed_bodies[{i}]"
        body = read.mapping(item, path, _FIXED_KEYS, _FIXED_KEYS)
        fixed.append(
            FixedBody(
                name=body_name(body["name"], f"{path}.name"),
                polygon=read.polygon(body["polygon"], f"{path}.polygon"),
            )
        )

    moving: list[MovingBody] = []
    moving_items = read.items(
        top["moving_bodies"],
        "moving_bodies",
        1,
        "a non-empty list of moving bodies",
        MAX_MOVING_BODIES,
    )
    for i, item in enumerate(moving_items):
        path = f"moving_bodies[{i}]"
        body = read.mapping(item, path, _MOVING_KEYS, _MOVING_REQUIRED)
        label = body_name(body["name"], f"{path}.name")
        polygon = read.polygon(body["polygon"], f"{path}.polygon")
        pose_items = read.items(
            body["poses"],
            f"{path}.poses",
            2,
            "a list of at least 2 poses {x, y, theta_deg}",
            MAX_POSES,
        )
        poses = tuple(read.pose(p, f"{path}.poses[{j}]") for j, p in enumerate(pose_items))
        if moving and len(poses) != len(moving[0].poses):
            first = moving[0]
            raise read.fail(
                f"{path}.poses",
                f"body {label!r} has {len(poses)} poses but body {first.name!r} has "
                f"{len(first.poses)}; every moving body needs the same number of poses",
            )
        region = read.polygon(body["linkage_region"], f"{path}.linkage_region")
        own = read.items(
            body.get("avoid_regions", []), f"{path}.avoid_regions", 0, "a list of polygons"
        )
        own_avoid = tuple(read.polygon(r, f"{path}.avoid_regions[{j}]") for j, r in enumerate(own))
        defaulted = read.boolean(body.get("region_defaulted", False), f"{path}.region_defaulted")
        moving.append(MovingBody(label, polygon, poses, region, own_avoid, defaulted))

    _check_every_step_moves(moving, read)

    region_items = read.items(
        top.get("avoid_regions", []), "avoid_regions", 0, "a list of polygons"
    )
    avoid = tuple(read.polygon(r, f"avoid_regions[{i}]") for i, r in enumerate(region_items))

    weight_ranges = {f.name: _WEIGHT_RANGE for f in fields(Weights)}
    weights = Weights(**read.settings(top.get("weights", {}), "weights", weight_ranges))
    given = read.settings(top.get("search", {}), "search", _SEARCH_RANGES)
    search = SearchSettings(**given)

    if mechanism == "slider_crank" and len(moving) != 1:
        raise read.fail(
            "mechanism",
            f"'slider_crank' moves exactly 1 body, got {len(moving)} moving bodies; "
            "use 'multibar' or 'auto'",
        )
    locks = _pivot_locks(top.get("pivot_locks", []), read, len(moving), mechanism, avoid)
    return Design(
        name, units, tuple(fixed), tuple(moving), avoid, mechanism, weights, search, locks
    )


def load_design(path: str | os.PathLike[str]) -> Design:
    """Read, decode and validate a ``design.json``; every failure is a `DesignError`."""
    return parse_design(read_json(path, DesignError), str(path))


def save_design(design: Design, path: str | os.PathLike[str]) -> None:
    """Write `design` as ``design.json`` (indent 2), whole or not at all."""
    write_json_atomic(design.to_json(), path)


def read_design(path: str | os.PathLike[str]) -> Design:
    """A design file of either kind: the original tool's ``.xml`` (any case) or ``design.json``.

    The XML is read by `synthesis.design_xml.load_xml_design` at its default scale (1 unit
    = 10 mm); anything else is read by `load_design`. Every failure is a `DesignError`.
    """
    if Path(path).suffix.lower() == ".xml":
        # Imported here: design_xml builds on parse_design, so it imports this module.
        from linkwright.synthesis.design_xml import load_xml_design

        return load_xml_design(path)
    return load_design(path)
