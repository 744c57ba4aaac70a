"""The original tool's design files (gnishida/KinematicDesign's XML), read as a `Design`.

Owns that format: each element is checked as it is read, the file is converted to a
``design.json`` object and validated by `parse_design`, and every error names the file
and the element (``design/moving_body[1]/shape[2]/pose``, 1-based like XPath).
"""

from __future__ import annotations

import math
import os
import re
import stat
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from xml.parsers import expat

import numpy as np

from linkwright.synthesis.design import _THETA_DEG_DECIMALS, DESIGN_FORMAT, Design, parse_design
from linkwright.synthesis.errors import DesignError
from linkwright.synthesis.geometry import FloatArray, Pose, wrap_angle
from linkwright.synthesis.limits import DEFAULT_MM_PER_UNIT

SHAPE_TYPES = ("polygon", "rectangle", "circle")
# The nine published files are 1-6 KB; anything this large is not a design and would only
# cost memory to parse.
MAX_FILE_BYTES = 20 * 1024 * 1024
# Circle.cpp draws an ellipse as this many points (its 3.141592653 for pi moves them by
# 1e-10 of the radius; we use pi).
_CIRCLE_POINTS = 36
# Lengths are written rounded to a nanometre, far below any print tolerance, so the file
# says 305.0 where the scene's 30.50000000000001 units would give 305.0000000000001.
_LENGTH_DECIMALS = 6
# Every <shape> of a moving body is the same rigid outline at another pose; the tool clones
# it, so the points agree exactly, but a hand edit may round them. Relative to the
# outline's bounding-box diagonal.
_OUTLINE_TOLERANCE = 1e-6
_MAX_NUMBER = 1e6
# A decimal number as Qt writes it (QString::number) and as a person types it; float()
# alone would also take '1_000' and non-ASCII digits. inf and nan match so that they are
# reported as non-finite rather than as not numbers.
_NUMBER = re.compile(
    r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|infinity|nan)", re.I | re.ASCII
)
# ElementTree's messages end with the position, its column counted from 0.

_ROOT_CHILDREN = ("fixed_body", "moving_body")
_SINGLE = ("pose", "params", "linkage_region")
_BODY_CHILDREN = ("shape", "linkage_region", "linkage_avoidance")
_SHAPE_CHILDREN = {
    "polygon": ("pose", "point"),
    "rectangle": ("pose", "params"),
    "circle": ("pose", "params"),
}


@dataclass(frozen=True, slots=True, eq=False)
class _Shape:
    """One shape element, read and scaled.

    path: the element, e.g. ``design/moving_body[1]/shape[2]``.
    pose: where its local frame sits in the world [mm, rad, the angle as written].
    local: ``(P, 2) float64`` outline in its own frame [mm], repeated points dropped.
    """

    path: str
    pose: Pose
    local: FloatArray

    def world(self) -> FloatArray:
        """``(P, 2) float64``: the outline in the world frame [mm]."""
        return _rounded(self.pose.apply(self.local))


def _rounded(values: FloatArray) -> FloatArray:
    # + 0.0 turns -0.0 into 0.0, which JSON would otherwise keep as "-0.0".
    return np.round(values, _LENGTH_DECIMALS) + 0.0


def _distinct(points: FloatArray) -> FloatArray:
    """``points`` without consecutive repeats and without a last point equal to the first.

    Polygon.cpp drops both when it loads a file (a double click while drawing leaves one),
    so the files it accepts may hold them; `parse_design` would reject them.
    """
    keep = [0, *(i for i in range(1, len(points)) if not np.array_equal(points[i], points[i - 1]))]
    unique = points[keep]
    while len(unique) > 1 and np.array_equal(unique[-1], unique[0]):
        unique = unique[:-1]
    return unique


class _Reader:
    """Reads the element tree of one file; every failure names `source` and an element."""

    def __init__(self, source: str, mm_per_unit: float) -> None:
        self.source = source
        self.mm_per_unit = mm_per_unit

    def fail(self, path: str, message: str) -> DesignError:
        return DesignError(self.source, path, message)

    def children(
        self, element: ET.Element, path: str, allowed: Sequence[str], where: str
    ) -> Iterator[tuple[str, ET.Element]]:
        """Each child element with its path: ``tag[i]``, i counted per tag from 1, or ``tag``
        for the first of an element there is one of (a second one is ``tag[2]``)."""
        counts: dict[str, int] = {}
        for child in element:
            n = counts[child.tag] = counts.get(child.tag, 0) + 1
            bare = child.tag in _SINGLE and n == 1
            child_path = f"{path}/{child.tag}" if bare else f"{path}/{child.tag}[{n}]"
            if child.tag not in allowed:
                raise self.fail(
                    child_path,
                    f"unexpected element <{child.tag}>; allowed in {where}: {', '.join(allowed)}",
                )
            yield child_path, child

    def number(self, element: ET.Element, path: str, name: str, needs: Sequence[str]) -> float:
        """The attribute ``name`` of ``element`` as a finite float."""
        text = element.get(name)
        if text is None:
            raise self.fail(
                path, f"attribute {name!r} is missing; <{element.tag}> needs {', '.join(needs)}"
            )
        if not _NUMBER.fullmatch(text.strip()):
            raise self.fail(path, f"attribute {name!r}: expected a number, got {text!r}")
        value = float(text)
        if not math.isfinite(value):  # inf, nan, or a literal too large like 1e999
            raise self.fail(path, f"attribute {name!r}: expected a finite number, got {text!r}")
        if abs(value) > _MAX_NUMBER:  # (design.json's own bounds apply after scaling)
            raise self.fail(
                path, f"attribute {name!r}: expected a number within +-{_MAX_NUMBER:g}, got {text}"
            )
        return value

    def numbers(self, element: ET.Element, path: str, names: Sequence[str]) -> list[float]:
        return [self.number(element, path, name, names) for name in names]

    def shape(self, element: ET.Element, path: str) -> _Shape:
        """A shape element (fixed_body, shape, linkage_region, linkage_avoidance)."""
        kind = element.get("type")
        if kind not in SHAPE_TYPES:
            options = ", ".join(repr(t) for t in SHAPE_TYPES)
            found = "is missing" if kind is None else f"is {kind!r}"
            raise self.fail(path, f"attribute 'type' {found}; expected one of {options}")
        poses: list[tuple[str, ET.Element]] = []
        params: list[tuple[str, ET.Element]] = []
        points: list[tuple[str, ET.Element]] = []
        found_in = {"pose": poses, "params": params, "point": points}
        for child_path, child in self.children(element, path, _SHAPE_CHILDREN[kind], f"a {kind}"):
            found_in[child.tag].append((child_path, child))
        if not poses:
            raise self.fail(path, "missing <pose x y theta>; every shape needs one")
        if len(poses) > 1:
            raise self.fail(poses[1][0], "a second <pose>; a shape has exactly one")
        x, y, theta = self.numbers(poses[0][1], poses[0][0], ("x", "y", "theta"))
        s = self.mm_per_unit
        if kind == "polygon":
            if not points:
                raise self.fail(path, "missing <point x y> elements; a polygon needs at least 3")
            local = np.array([self.numbers(p, p_path, ("x", "y")) for p_path, p in points])
        else:
            if not params:
                raise self.fail(path, f"missing <params width height>; a {kind} needs one")
            if len(params) > 1:
                raise self.fail(params[1][0], f"a second <params>; a {kind} has exactly one")
            params_path = params[0][0]
            width, height = self.numbers(params[0][1], params_path, ("width", "height"))
            for name, value in (("width", width), ("height", height)):
                if value == 0.0:
                    raise self.fail(
                        params_path, f"attribute {name!r}: expected a nonzero size, got 0"
                    )
            local = _box_outline(kind, width, height)
        # Scale first, then round, so the outline is what the file will say.
        local_mm = _distinct(_rounded(np.asarray(local, dtype=np.float64) * s))
        pose = Pose(
            round(x * s, _LENGTH_DECIMALS) + 0.0, round(y * s, _LENGTH_DECIMALS) + 0.0, theta
        )
        return _Shape(path, pose, local_mm)


def _box_outline(kind: str, width: float, height: float) -> FloatArray:
    """``(P, 2) float64`` local outline of a rectangle or circle (Rectangle.cpp, Circle.cpp).

    A negative width or height draws the other way from the pose, and the outline then
    runs clockwise; `parse_design` turns such polygons counter-clockwise.
    """
    if kind == "rectangle":
        return np.array([[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]])
    a = 2.0 * np.pi * np.arange(_CIRCLE_POINTS) / _CIRCLE_POINTS
    return np.stack([width / 2 * (1 + np.cos(a)), height / 2 * (1 + np.sin(a))], axis=-1)


@dataclass(frozen=True, slots=True, eq=False)
class _MovingBody:
    """One moving_body element: its shapes (one per key pose) and its regions.

    region: its ``<linkage_region>``, None when the file has none (`default_region`).
    """

    path: str
    shapes: tuple[_Shape, ...]
    region: _Shape | None
    avoid: tuple[_Shape, ...]


def default_region(fixed: Sequence[FloatArray], first_pose: FloatArray) -> FloatArray:
    """``(4, 2) float64``, counter-clockwise: the linkage region the multi-body tools give
    a moving body that has none (``Canvas::calculateSolutions``), the axis-aligned bounding
    box of every fixed body's points and the body's outline at its first pose [mm].

    fixed: each ``(P, 2)`` a fixed body in the world frame; first_pose: ``(P, 2)`` the
    body's outline there, in the world frame.
    """
    points = np.concatenate([*fixed, first_pose])
    (x0, y0), (x1, y1) = points.min(axis=0), points.max(axis=0)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def _moving_body(read: _Reader, element: ET.Element, path: str) -> _MovingBody:
    found: dict[str, list[_Shape]] = {tag: [] for tag in _BODY_CHILDREN}
    for child_path, child in read.children(element, path, _BODY_CHILDREN, "a moving_body"):
        found[child.tag].append(read.shape(child, child_path))
    shapes, regions, avoid = (found[tag] for tag in _BODY_CHILDREN)
    if len(shapes) < 2:
        raise read.fail(
            path, f"expected a <shape> per key pose, at least 2, got {len(shapes)} <shape>"
        )
    if len(regions) > 1:
        raise read.fail(regions[1].path, "a second <linkage_region>; a moving body has one")
    first = shapes[0]
    tolerance = _OUTLINE_TOLERANCE * float(np.hypot(*np.ptp(first.local, axis=0)))
    for shape in shapes[1:]:
        same = shape.local.shape == first.local.shape and bool(
            np.all(np.abs(shape.local - first.local) <= tolerance)
        )
        if not same:
            raise read.fail(
                shape.path,
                f"its outline differs from {first.path.rsplit('/', 1)[1]}'s; a moving body is "
                "rigid, so every <shape> must be the same outline (points or params) at "
                "another pose",
            )
    return _MovingBody(path, tuple(shapes), regions[0] if regions else None, tuple(avoid))


def _unwrapped(thetas: Sequence[float]) -> list[float]:
    """Angles [rad] each within 180 degrees of the one before, the first in [-180, 180).

    The tool writes whatever angle its rotation handle reached: bed.xml's third pose says
    -4.708 rad, the orientation of +1.575 rad, and the bed turns +90 degrees, not -270.
    """
    out = [float(wrap_angle(thetas[0]))]
    for theta in thetas[1:]:
        out.append(out[-1] + float(wrap_angle(theta - out[-1])))
    return out


def _read_root(path: str | os.PathLike[str]) -> ET.Element:
    source = str(path)
    try:
        info = Path(path).stat()
        if not stat.S_ISREG(info.st_mode):
            raise DesignError(source, None, "cannot read the file: not a regular file")
        if info.st_size > MAX_FILE_BYTES:
            raise DesignError(
                source,
                None,
                f"the file is {info.st_size / 2**20:.1f} MB, more than the "
                f"{MAX_FILE_BYTES // 2**20} MB a design file may be; it was not read",
            )
        with Path(path).open("rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)  # the file may have grown since stat
    except OSError as exc:
        raise DesignError(source, None, f"cannot read the file: {exc.strerror or exc}") from exc
    if len(data) > MAX_FILE_BYTES:
        limit = f"{MAX_FILE_BYTES // 2**20} MB"
        raise DesignError(source, None, f"more than the {limit} a design file may be")
    try:
        # expat (2.4 and later) refuses entity expansion bombs, and ElementTree never
        # fetches external entities, so a hostile file fails here as not valid XML.
        return ET.fromstring(data)
    except ET.ParseError as exc:
        line, column = exc.position
        reason = expat.ErrorString(exc.code)  # the reason without ElementTree's position
        message = f"not valid XML: {reason} at line {line}, column {column + 1}"
        raise DesignError(source, None, message) from exc


def _convert(
    path: str | os.PathLike[str], mm_per_unit: float
) -> tuple[dict[str, Any], dict[str, str]]:
    """The design.json object and, for each of its fields, the element it came from."""
    if not (math.isfinite(mm_per_unit) and mm_per_unit > 0.0):
        raise ValueError(f"mm_per_unit: expected a finite number > 0, got {mm_per_unit}")
    source = str(path)
    root = _read_root(path)
    read = _Reader(source, mm_per_unit)
    if root.tag != "design":
        raise read.fail(root.tag, f"expected the root element <design>, got <{root.tag}>")
    layer = root.find("layer")
    if layer is not None:
        raise read.fail(
            "design/layer[1]",
            "<layer> is the 2017 format of the original tools (one <layer> of shapes per key "
            "pose, no <moving_body>); the tools themselves no longer read it at the commits "
            "this importer follows (KinematicDesign 200e69d, the multi-body tools of "
            "2018-09), nor does linkwright: draw the design again as <fixed_body> and "
            "<moving_body> elements",
        )
    fixed: list[_Shape] = []
    moving: list[_MovingBody] = []
    for child_path, child in read.children(root, "design", _ROOT_CHILDREN, "<design>"):
        if child.tag == "fixed_body":
            fixed.append(read.shape(child, child_path))
        else:
            moving.append(_moving_body(read, child, child_path))
    if not moving:
        raise read.fail("design", "no <moving_body>; a design needs at least one")
    for body in moving[1:]:
        if len(body.shapes) != len(moving[0].shapes):
            raise read.fail(
                body.path,
                f"{len(body.shapes)} <shape> elements but {moving[0].path} has "
                f"{len(moving[0].shapes)}; every moving body needs one per key pose",
            )

    origins: dict[str, str] = {"": "design"}  # design.json field -> XML element
    fixed_json: list[dict[str, Any]] = []
    for i, shape in enumerate(fixed):
        origins[f"fixed_bodies[{i}]"] = shape.path
        fixed_json.append({"name": f"fixed{i + 1}", "polygon": shape.world().tolist()})
    moving_json: list[dict[str, Any]] = []
    for i, body in enumerate(moving):
        field = f"moving_bodies[{i}]"
        origins[field] = body.path
        origins[f"{field}.polygon"] = body.shapes[0].path
        if body.region is not None:
            origins[f"{field}.linkage_region"] = body.region.path
            region_mm = body.region.world()
        else:
            region_mm = default_region([shape.world() for shape in fixed], body.shapes[0].world())
        thetas = _unwrapped([shape.pose.theta_rad for shape in body.shapes])
        poses = []
        for j, (shape, theta) in enumerate(zip(body.shapes, thetas, strict=True)):
            origins[f"{field}.poses[{j}]"] = f"{shape.path}/pose"
            # Rounded as save_design rounds it, so that import, save and load give back
            # the same Design.
            theta_deg = round(math.degrees(theta), _THETA_DEG_DECIMALS)
            poses.append({"x": shape.pose.x_mm, "y": shape.pose.y_mm, "theta_deg": theta_deg})
        avoid_json = []
        for j, region in enumerate(body.avoid):
            origins[f"{field}.avoid_regions[{j}]"] = region.path
            avoid_json.append(region.world().tolist())
        moving_json.append(
            {
                "name": f"body{i + 1}",
                "polygon": body.shapes[0].local.tolist(),
                "poses": poses,
                "linkage_region": region_mm.tolist(),
                **({"avoid_regions": avoid_json} if avoid_json else {}),
                **({"region_defaulted": True} if body.region is None else {}),
            }
        )
    data = {
        "format": DESIGN_FORMAT,
        "name": Path(path).stem,
        "units": "mm",
        "fixed_bodies": fixed_json,
        "moving_bodies": moving_json,
        "avoid_regions": [],
        "mechanism": "auto",
    }
    return data, origins


def load_xml_design(
    path: str | os.PathLike[str], mm_per_unit: float = DEFAULT_MM_PER_UNIT
) -> Design:
    """Read one of the original tool's design files as a `Design`.

    mm_per_unit: the length of one scene unit [mm] (default 10: desk-prototype size).

    Fixed bodies become ``fixed1``, ``fixed2``, ... and moving bodies ``body1``, ... in
    file order; the design is named after the file's stem, with mechanism ``auto`` and the
    default weights and search. A moving body's polygon is the outline of its shapes in
    their own frame and its pose i is its i-th shape's pose, the angles unwrapped so each
    turns at most 180 degrees from the one before. A body's ``<linkage_avoidance>``
    polygons are its own ``avoid_regions``: the tool keeps that body's linkage out of
    them. A body without a ``<linkage_region>`` gets the multi-body tools' default
    (`default_region`), marked ``region_defaulted``. A file of the 2017 ``<layer>`` format
    is refused. Attributes the reader does not use (author, date, subtype) are ignored, as the
    tool ignores them; every attribute it uses is required.

    Raises `DesignError` naming the file and the element (``design/fixed_body[2]``), also
    for what `parse_design` rejects in the converted design (a self-intersecting polygon).
    """
    data, origins = _convert(path, mm_per_unit)
    try:
        return parse_design(data, str(path))
    except DesignError as exc:
        raise DesignError(exc.source, _element_of(exc.field or "", origins), exc.reason) from exc


def _element_of(field: str, origins: dict[str, str]) -> str:
    """The element a design.json field came from: its longest known prefix's."""
    best = ""
    for prefix in origins:
        inside = field == prefix or field.startswith((f"{prefix}.", f"{prefix}["))
        if inside and len(prefix) > len(best):
            best = prefix
    return origins[best]
