"""The input of path synthesis: a closed planar curve, from ``curve.json`` or an SVG path.

Owns reading and validating curves (a `CurveError` naming the file and field on
any problem), arc-length resampling, and the normalised frame the solvers work
in (the curve scaled into the paper's 4 x 4 box centred at the origin).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from linkwright.synthesis.errors import CurveError
from linkwright.synthesis.fileio import MAX_FILE_BYTES, read_json, write_json_atomic
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.path.task import Task, parse_task

CURVE_FORMAT = "linkwright/curve@1"
_KEYS = {"format", "points", "closed", "units", "name", "task"}
_MIN_POINTS = 4
# Consecutive points closer than this fraction of the curve's size are one point:
# a drawn curve often repeats its last point, and a zero-length segment has no direction.
_DUPLICATE_FRACTION = 1e-9
# An SVG path whose end is this close (fraction of its size) to its start is closed.
_SVG_CLOSE_FRACTION = 0.02
# Points taken along an SVG path; far finer than any feature the sampling looks for.
_SVG_SAMPLES = 1000
# Bounds, so that one number cannot ask for unbounded work or overflow the solvers.
MAX_COORD_MM = 1e6
MAX_CURVE_POINTS = 100_000
MIN_EXTENT_MM = 1e-3
# The solvers' frame: the paper's benchmark curves fit a 4 x 4 box centred at the origin.
NORMALISED_SIZE = 4.0


@dataclass(frozen=True, slots=True)
class Curve:
    """A closed curve: ``points`` ``(P, 2) float64`` in order [mm], the first not repeated,
    and the task's constraints, if any (`synthesis.path.task`).

    A task with targets may come without a curve: ``points`` is then ``(0, 2)`` and
    `traced` false.
    """

    points: FloatArray
    name: str = "curve"
    task: Task | None = None

    def __post_init__(self) -> None:
        pts = np.array(self.points, dtype=np.float64).reshape(-1, 2)
        points_only = self.task is not None and len(self.task.targets) > 0
        if pts.shape[0] < _MIN_POINTS and not (points_only and pts.shape[0] == 0):
            raise ValueError(f"expected shape (P >= {_MIN_POINTS}, 2), got {pts.shape}")
        pts.setflags(write=False)
        object.__setattr__(self, "points", pts)

    @property
    def traced(self) -> bool:
        """Whether there is a curve to trace (false for a task of target points only)."""
        return self.points.shape[0] > 0

    @property
    def size(self) -> float:
        """max(dx, dy) of the curve's bounding box [mm]: the normaliser of Q (Sec. 4.1).

        Without a curve, of the task's targets and anchor region."""
        pts = self.points if self.traced else self.extent_points()
        return float(np.max(np.ptp(pts, axis=0)))

    def extent_points(self) -> FloatArray:
        """``(K, 2)``: the curve's points and the task's targets and anchor region."""
        if self.task is None:
            return self.points
        return np.vstack([self.points, self.task.extent_points()])

    def resampled(self, n: int) -> FloatArray:
        """``(n, 2)``: n points evenly spaced in arc length around the closed curve."""
        return resample_closed(self.points, n)

    def signed_area(self) -> float:
        """Shoelace area [mm^2], positive counter-clockwise (a loop crossing itself nets out)."""
        x, y = self.points.T
        return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": CURVE_FORMAT, "name": self.name, "units": "mm"}
        if self.traced:
            out["closed"] = True
            out["points"] = [[float(x), float(y)] for x, y in self.points]
        if self.task is not None:
            out["task"] = self.task.to_json()
        return out


@dataclass(frozen=True, slots=True)
class Frame:
    """A similarity ``world = offset + scale * normalised`` (scale > 0, no rotation)."""

    offset: FloatArray  # (2,) mm
    scale: float  # mm per normalised unit

    @classmethod
    def for_curve(cls, curve: Curve) -> Frame:
        """The frame that puts the curve's bounding box, centred, 4 units at its widest.

        Without a curve, the box of the task's targets and anchor region; a single target
        with no region gets a box 20 tolerances wide."""
        pts = curve.points if curve.traced else curve.extent_points()
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        size = float(np.max(hi - lo))
        if size <= 0.0:
            assert curve.task is not None
            size = 20.0 * max(t.tolerance for t in curve.task.targets)
        return cls((lo + hi) / 2.0, size / NORMALISED_SIZE)

    def to_normalised(self, xy: ArrayLike) -> FloatArray:
        return (np.asarray(xy, dtype=np.float64) - self.offset) / self.scale

    def to_world(self, xy: ArrayLike) -> FloatArray:
        return self.offset + self.scale * np.asarray(xy, dtype=np.float64)


def resample_closed(points: ArrayLike, n: int) -> FloatArray:
    """``(n, 2)``: ``n`` points evenly spaced in arc length on the closed polyline ``(P, 2)``.

    The first output point is the first input point.
    """
    pts = np.asarray(points, dtype=np.float64)
    loop = np.vstack([pts, pts[:1]])
    seg = np.hypot(*np.diff(loop, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.stack([np.interp(targets, s, loop[:, 0]), np.interp(targets, s, loop[:, 1])], -1)


def curve_from_points(points: ArrayLike, source: str, field: str, name: str = "curve") -> Curve:
    """Validate raw points: finite, >= 4 distinct, not all on one point or one line.

    A repeated closing point and repeated consecutive points are dropped.
    """
    pts = np.asarray(points, dtype=np.float64)
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(pts), axis=1))[0])
        raise CurveError(source, f"{field}[{bad}]", "expected finite coordinates")
    if len(pts) > MAX_CURVE_POINTS:
        raise CurveError(
            source, field, f"expected at most {MAX_CURVE_POINTS} points, got {len(pts)}"
        )
    if len(pts) and np.max(np.abs(pts)) > MAX_COORD_MM:
        bad = int(np.flatnonzero(np.max(np.abs(pts), axis=1) > MAX_COORD_MM)[0])
        raise CurveError(
            source, f"{field}[{bad}]", f"expected coordinates within +-{MAX_COORD_MM:g} mm"
        )
    extent = float(np.max(np.ptp(pts, axis=0))) if len(pts) else 0.0
    if extent <= 0.0:
        raise CurveError(source, field, "all points coincide: a curve needs some extent")
    if extent < MIN_EXTENT_MM:
        raise CurveError(
            source, field, f"the curve is {extent:.3g} mm across, less than {MIN_EXTENT_MM:g} mm"
        )
    step = np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)
    pts = pts[step > _DUPLICATE_FRACTION * extent]
    if len(pts) < _MIN_POINTS:
        raise CurveError(
            source, field, f"expected at least {_MIN_POINTS} distinct points, got {len(pts)}"
        )
    centred = pts - pts.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    if singular[1] <= 1e-9 * singular[0]:
        raise CurveError(source, field, "the points lie on one line: the curve encloses nothing")
    return Curve(pts, name)


def parse_curve(data: object, source: str) -> Curve:
    """Validate decoded ``curve.json`` content; `CurveError` names the offending field."""
    if not isinstance(data, dict):
        raise CurveError(source, None, f"expected a JSON object, got {type(data).__name__}")
    for key in data:
        if key not in _KEYS:
            raise CurveError(source, key, f"unknown key; allowed: {', '.join(sorted(_KEYS))}")
    if "format" not in data:
        raise CurveError(source, "format", "missing required key")
    if data["format"] != CURVE_FORMAT:
        raise CurveError(source, "format", f"expected {CURVE_FORMAT!r}, got {data['format']!r}")
    if data.get("units", "mm") != "mm":
        raise CurveError(source, "units", f"only 'mm' is supported, got {data['units']!r}")
    task = parse_task(data["task"], source) if "task" in data else None
    if task is not None and task.targets and "points" not in data:
        # A task of target points only: the four-bar need not trace a curve.
        if "closed" in data:
            raise CurveError(source, "closed", "a task without points has no curve to close")
        return Curve(np.zeros((0, 2)), _name(data, source), task)
    for key in ("points", "closed"):
        if key not in data:
            raise CurveError(
                source,
                key,
                "missing required key (a task of targets alone may leave out points and closed)"
                if key == "points"
                else "missing required key",
            )
    if data["closed"] is not True:
        raise CurveError(
            source, "closed", f"path synthesis needs a closed curve (true), got {data['closed']!r}"
        )
    name = _name(data, source)
    raw = data["points"]
    if not isinstance(raw, list):
        raise CurveError(source, "points", f"expected a list of [x, y], got {type(raw).__name__}")
    if len(raw) > MAX_CURVE_POINTS:
        raise CurveError(
            source, "points", f"expected at most {MAX_CURVE_POINTS} points, got {len(raw)}"
        )
    for i, p in enumerate(raw):
        if not isinstance(p, list) or len(p) != 2:
            raise CurveError(source, f"points[{i}]", f"expected [x, y], got {p!r}")
        for k, v in enumerate(p):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CurveError(
                    source, f"points[{i}][{k}]", f"expected a finite number, got {v!r}"
                )
    raw_points = np.array(raw, dtype=np.float64).reshape(-1, 2)
    curve = curve_from_points(raw_points, source, "points", name)
    return curve if task is None else Curve(curve.points, name, task)


def _name(data: dict[str, Any], source: str) -> str:
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise CurveError(source, "name", f"expected a non-empty string, got {name!r}")
    return name


def read_svg(path: str | os.PathLike[str]) -> Curve:
    """The one path of an SVG file as a closed curve (transforms applied, y flipped up).

    SVG user units are taken as mm. The y axis is flipped so the curve reads as
    drawn (SVG's y points down, ours up). Any shape element svgpathtools converts
    (path, polygon, polyline, circle, ellipse, rect) counts as a path.
    """
    # Imported here: only SVG input needs it, and it is slow to import.
    from svgpathtools import Document

    source = str(path)
    size = Path(source).stat().st_size
    if size > MAX_FILE_BYTES:
        raise CurveError(
            source, None, f"{size} bytes is more than the {MAX_FILE_BYTES} a file may have"
        )
    try:
        doc = Document(source)
        paths = [p for p in doc.paths() if len(p) > 0]
    except Exception as exc:  # svgpathtools raises whatever its XML and path parsers raise
        raise CurveError(source, None, f"not a readable SVG file: {exc}") from exc
    if len(paths) != 1:
        raise CurveError(source, "path", f"expected exactly one path element, found {len(paths)}")
    svg_path = paths[0]
    t = np.linspace(0.0, 1.0, _SVG_SAMPLES + 1)
    try:
        z = np.array([svg_path.point(float(v)) for v in t], dtype=np.complex128)
    except Exception as exc:
        raise CurveError(source, "path.d", f"cannot evaluate the path: {exc}") from exc
    pts = np.stack([z.real, -z.imag], axis=-1)
    extent = float(np.max(np.ptp(pts, axis=0)))
    gap = float(np.hypot(*(pts[-1] - pts[0])))
    if not svg_path.isclosed() and gap > _SVG_CLOSE_FRACTION * max(extent, 1e-300):
        raise CurveError(
            source,
            "path.d",
            f"the path is open (its ends are {gap:.3g} units apart); close it with 'Z'",
        )
    return curve_from_points(pts[:-1], source, "path.d", Path(source).stem)


def load_curve(path: str | os.PathLike[str]) -> Curve:
    """Read a ``curve.json`` or an ``.svg``; `CurveError` (exit 2) names the file and field."""
    source = str(path)
    if Path(source).suffix.lower() == ".svg":
        if not Path(source).is_file():
            raise CurveError(source, None, "cannot read: no such file")
        return read_svg(source)
    data = read_json(path, CurveError)
    return parse_curve(data, source)


def save_curve(curve: Curve, path: str | os.PathLike[str]) -> None:
    write_json_atomic(curve.to_json(), path)
