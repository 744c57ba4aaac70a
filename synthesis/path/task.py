"""Task constraints of path synthesis (issue 14): what ``curve.json``'s ``task`` asks of the
four-bar besides tracing the curve.

The paper's Sec. 5 gripper: target points with a tolerance each (low precision on the
approach, high on the grasp), passed in order, fixed pivots inside a region. Here:

``targets``       points the coupler point E must pass within ``tolerance_mm`` each;
``in_order``      E passes them in the order given (either way round the crank turn);
``anchor_region`` a convex polygon both fixed pivots A and B must lie in;
``link_mm``       ``[min, max]`` of the moving links' pin spacings (crank AC, rocker BD,
                  coupler CD) and, at most max, the coupler point's distance from C;
``frame_mm``      ``[min, max]`` of the frame, the fixed link A-B;
``mirror_x``      where a mirrored copy works beside it (a gripper's second jaw): drawn
                  in the plot, not a constraint.

A task without a curve (no ``points``) asks for the targets only: the four-bar then
minimises its worst error relative to each target's tolerance. This module reads,
validates and rescales tasks; `synthesis.path.constraints` measures a four-bar against one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from linkwright.synthesis.errors import CurveError
from linkwright.synthesis.geometry import FloatArray

_KEYS = {"targets", "in_order", "anchor_region", "link_mm", "frame_mm", "mirror_x"}
_TARGET_KEYS = {"point", "tolerance_mm", "name"}
MAX_TARGETS = 32
_MAX_MM = 1e6
# The order of 3 or fewer points round a closed curve is the same either way round.
MIN_ORDERED = 4


@dataclass(frozen=True, slots=True)
class Target:
    """A point [mm] the coupler point must pass within ``tolerance`` [mm]."""

    point: FloatArray
    tolerance: float
    name: str

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "point": [float(v) for v in self.point],
            "tolerance_mm": self.tolerance,
        }


@dataclass(frozen=True, slots=True)
class Task:
    """The constraints of one path-synthesis task, lengths in mm (or normalised units after
    `scaled`). Groups (`groups`) are what the infeasibility report names."""

    targets: tuple[Target, ...] = ()
    in_order: bool = False
    anchor_region: FloatArray | None = None  # (K, 2), convex, counter-clockwise
    link: tuple[float, float] | None = None
    frame: tuple[float, float] | None = None
    mirror_x: float | None = None
    # Constraint groups left out (for the infeasibility search): see `groups`.
    relaxed: frozenset[str] = field(default_factory=frozenset)

    @property
    def ordered(self) -> bool:
        """Whether the order is a real constraint: asked for, over at least 4 targets."""
        return self.in_order and len(self.targets) >= MIN_ORDERED and "in_order" not in self.relaxed

    def active_targets(self) -> list[tuple[int, Target]]:
        return [(i, t) for i, t in enumerate(self.targets) if f"targets[{i}]" not in self.relaxed]

    def has(self, group: str) -> bool:
        """Whether ``group`` ("anchor_region", "link_mm", "frame_mm") is asked for and kept."""
        value = {"anchor_region": self.anchor_region, "link_mm": self.link,
                 "frame_mm": self.frame}[group]  # fmt: skip
        return value is not None and group not in self.relaxed

    def groups(self) -> list[str]:
        """The constraint groups this task asks for, as the fields that name them."""
        out = [f"targets[{i}]" for i in range(len(self.targets))]
        if self.in_order and len(self.targets) >= MIN_ORDERED:
            out.append("in_order")
        out += [g for g in ("anchor_region", "link_mm", "frame_mm") if self.has(g)]
        return out

    def describe(self, group: str) -> str:
        """``group`` in words, with its numbers (mm), for messages."""
        if group.startswith("targets["):
            t = self.targets[int(group[8:-1])]
            return (
                f"{group} ({t.name!r}: pass within {t.tolerance:g} mm of "
                f"({t.point[0]:g}, {t.point[1]:g}))"
            )
        if group == "in_order":
            return "in_order (pass the targets in the order given)"
        if group == "anchor_region":
            return "anchor_region (both fixed pivots inside the polygon)"
        if group == "link_mm":
            assert self.link is not None
            return f"link_mm (moving links {self.link[0]:g}-{self.link[1]:g} mm)"
        if group == "frame_mm":
            assert self.frame is not None
            return f"frame_mm (fixed link A-B {self.frame[0]:g}-{self.frame[1]:g} mm)"
        if group == "curve":
            return "the curve (the coupler near every sample point)"
        raise ValueError(f"unknown constraint group {group!r}")

    def relax(self, groups: set[str] | frozenset[str]) -> Task:
        return replace(self, relaxed=self.relaxed | frozenset(groups))

    def scaled(self, offset: ArrayLike, scale: float) -> Task:
        """The task in the frame ``x' = (x - offset) / scale`` (lengths / scale)."""
        off = np.asarray(offset, dtype=np.float64)

        def span(v: tuple[float, float] | None) -> tuple[float, float] | None:
            return None if v is None else (v[0] / scale, v[1] / scale)

        return replace(
            self,
            targets=tuple(
                Target((t.point - off) / scale, t.tolerance / scale, t.name) for t in self.targets
            ),
            anchor_region=None
            if self.anchor_region is None
            else (self.anchor_region - off) / scale,
            link=span(self.link),
            frame=span(self.frame),
            mirror_x=None if self.mirror_x is None else (self.mirror_x - off[0]) / scale,
        )

    def extent_points(self) -> FloatArray:
        """``(K, 2)``: the points a frame for this task must cover (targets, anchor region)."""
        pts = [t.point for t in self.targets]
        if self.anchor_region is not None:
            pts.extend(self.anchor_region)
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    def half_planes(self) -> tuple[FloatArray, FloatArray]:
        """The anchor region as ``n . x <= c``: outward unit normals ``(K, 2)``, ``c`` ``(K,)``."""
        assert self.anchor_region is not None
        p = self.anchor_region
        edge = np.roll(p, -1, axis=0) - p
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=-1)
        normal /= np.hypot(normal[:, 0], normal[:, 1])[:, None]
        return normal, np.sum(normal * p, axis=1)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"targets": [t.to_json() for t in self.targets]}
        if self.in_order:
            out["in_order"] = True
        if self.anchor_region is not None:
            out["anchor_region"] = [[float(x), float(y)] for x, y in self.anchor_region]
        if self.link is not None:
            out["link_mm"] = list(self.link)
        if self.frame is not None:
            out["frame_mm"] = list(self.frame)
        if self.mirror_x is not None:
            out["mirror_x"] = self.mirror_x
        return out


def _number(source: str, where: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CurveError(source, where, f"expected a finite number, got {value!r:.40}")
    if not low <= value <= high:
        raise CurveError(source, where, f"expected a number in [{low:g}, {high:g}], got {value:g}")
    return float(value)


def _point(source: str, where: str, value: object) -> FloatArray:
    if not isinstance(value, list) or len(value) != 2:
        raise CurveError(source, where, f"expected [x, y], got {value!r:.40}")
    return np.array([_number(source, f"{where}[{k}]", v, -_MAX_MM, _MAX_MM)
                     for k, v in enumerate(value)])  # fmt: skip


def _span(source: str, where: str, value: object) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise CurveError(source, where, f"expected [min, max] in mm, got {value!r:.40}")
    lo = _number(source, f"{where}[0]", value[0], 0.0, _MAX_MM)
    hi = _number(source, f"{where}[1]", value[1], 0.0, _MAX_MM)
    if hi <= lo:
        raise CurveError(source, where, f"expected min < max, got [{lo:g}, {hi:g}]")
    return lo, hi


def _convex_ccw(source: str, where: str, value: object) -> FloatArray:
    """A convex polygon with at least 3 corners, made counter-clockwise."""
    if not isinstance(value, list) or len(value) < 3:
        raise CurveError(source, where, f"expected a polygon of >= 3 [x, y], got {value!r:.40}")
    p = np.array([_point(source, f"{where}[{i}]", v) for i, v in enumerate(value)])
    edge = np.roll(p, -1, axis=0) - p
    nxt = np.roll(edge, -1, axis=0)
    cross = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]
    size = float(np.max(np.ptp(p, axis=0)))
    if size <= 0.0 or np.any(np.hypot(edge[:, 0], edge[:, 1]) <= 1e-9 * size):
        raise CurveError(source, where, "repeated corners: each corner must be distinct")
    tol = 1e-12 * size * size
    if np.all(cross >= -tol):
        ccw = p
    elif np.all(cross <= tol):
        ccw = p[::-1].copy()
    else:
        raise CurveError(source, where, "the anchor region must be convex")
    x, y = ccw.T
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    if area <= 1e-9 * size * size:
        raise CurveError(source, where, "the polygon encloses no area")
    return ccw


def parse_task(data: object, source: str, where: str = "task") -> Task:
    """Validate a decoded ``task`` object; `CurveError` names the offending field."""
    if not isinstance(data, dict):
        raise CurveError(source, where, f"expected an object, got {type(data).__name__}")
    for key in data:
        if key not in _KEYS:
            raise CurveError(
                source, f"{where}.{key}", f"unknown key; allowed: {', '.join(sorted(_KEYS))}"
            )
    raw = data.get("targets", [])
    if not isinstance(raw, list):
        raise CurveError(source, f"{where}.targets", "expected a list of targets")
    if len(raw) > MAX_TARGETS:
        raise CurveError(
            source, f"{where}.targets", f"expected at most {MAX_TARGETS} targets, got {len(raw)}"
        )
    targets = []
    for i, t in enumerate(raw):
        at = f"{where}.targets[{i}]"
        if not isinstance(t, dict):
            raise CurveError(source, at, "expected {point, tolerance_mm[, name]}")
        for key in t:
            if key not in _TARGET_KEYS:
                allowed = ", ".join(sorted(_TARGET_KEYS))
                raise CurveError(source, f"{at}.{key}", f"unknown key; allowed: {allowed}")
        for key in ("point", "tolerance_mm"):
            if key not in t:
                raise CurveError(source, f"{at}.{key}", "missing required key")
        name = t.get("name", f"target {i}")
        if not isinstance(name, str) or not name:
            raise CurveError(source, f"{at}.name", f"expected a non-empty string, got {name!r}")
        tol = _number(source, f"{at}.tolerance_mm", t["tolerance_mm"], 0.0, _MAX_MM)
        if tol <= 0.0:
            raise CurveError(source, f"{at}.tolerance_mm", "expected a tolerance above 0 mm")
        targets.append(Target(_point(source, f"{at}.point", t["point"]), tol, name))
    in_order = data.get("in_order", False)
    if not isinstance(in_order, bool):
        raise CurveError(source, f"{where}.in_order", f"expected true or false, got {in_order!r}")
    region = data.get("anchor_region")
    mirror = data.get("mirror_x")
    return Task(
        tuple(targets),
        in_order,
        None if region is None else _convex_ccw(source, f"{where}.anchor_region", region),
        None if "link_mm" not in data else _span(source, f"{where}.link_mm", data["link_mm"]),
        None if "frame_mm" not in data else _span(source, f"{where}.frame_mm", data["frame_mm"]),
        None if mirror is None else _number(source, f"{where}.mirror_x", mirror, -_MAX_MM, _MAX_MM),
    )
