"""The printed depth stack: one frozen description that synth, verify and fabricate share.

`FabParams` (in the light `fab_params`, re-exported here) are the printing parameters of
the parametric linkage model (the multi-pose paper's Eq. 20), in mm. Defaults suit a 0.4 mm
FDM nozzle at 0.2 mm layers; every value can be overridden from the command line. Heights
are snapped to whole layers when the parameters are made.

`Stack` is the solved depth ordering with those parameters: every plate (link, joint
connector, slider guide, ground frame) with its footprint, its level and its heights, and
every pin with the plates on it from the bottom up. `synth` writes it as ``stack.json``
beside ``linkage.json``; `verify` builds MuJoCo's contact geometry from it and `fabricate`
its solids, so the physics checks the very stack that is printed.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fab_params import (
    MAX_LENGTH_MM,
    PARAM_FIELDS,
    FabParams,
    ParamError,
)
from linkwright.synthesis.fileio import read_json, write_json_atomic
from linkwright.synthesis.layering import (
    Component,
    LayeringProblem,
    LayeringSettings,
    NoLayeringError,
    Pin,
    Segment,
    close_pins,
    layering_problem,
    merged_joint_warnings,
    minimal_conflict,
    solve_layering,
)
from linkwright.synthesis.linkage import Linkage

# The stack ----------------------------------------------------------------------------

STACK_FORMAT = "linkwright/stack@1"
STACK_FILE = "stack.json"
# Bounds of what a stack.json may say: the curves' and designs' coordinate bound, and far
# more levels than any linkage of 16 bodies needs.
MAX_COORDINATE_MM = 1e6
MAX_LEVELS = 1000
# A plate's half-width: narrower than this no nozzle prints it.
MIN_RADIUS_MM = 0.1


class StackError(InputError):
    """stack.json is malformed, or was solved for another linkage (exit status 2)."""


def linkage_digest(linkage: Linkage) -> str:
    """A fingerprint of ``linkage`` (its JSON, canonical): ties a stack to the linkage it
    was solved for."""
    text = json.dumps(linkage.to_json(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class PinHeights:
    """Where a snap pin stands in the stack (mm): it rises from ``anchor``'s top face
    (``base_z``) through the other plates to its cap, whose flat underside is at ``cap_z``
    and which is ``cap_mm`` tall; ``recessed``: the cap snaps into the slider carriage's
    counterbore (the guide is the top plate). spacers: ``(z0, z1)`` of the rings between
    consecutive plates on the pin, where there is room for one."""

    anchor: str
    top: str
    base_z: float
    cap_z: float
    cap_mm: float
    split_from: float
    recessed: bool
    spacers: tuple[tuple[float, float], ...]


@dataclass(frozen=True)
class Stack:
    """A solved depth stack: the plates and pins of one linkage, their levels and heights.

    levels: component name -> level, 1 (next to the bodies) .. ``n_layers``; the bodies are
    level 0, ``[0, params.body_height_mm]``. pins: each with its plates bottom-up (the
    lowest is the one it rises from). servo_hub: the crank carries the horn hub (the
    ordering made room for it). constraints: the ordering constraints it satisfies, as
    text. warnings: what the planning noticed (a hub left off, pins merged).
    """

    params: FabParams
    servo_hub: bool
    levels: Mapping[str, int]
    components: tuple[Component, ...]
    pins: tuple[Pin, ...]
    linkage_sha256: str
    constraints: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    sweep_s: float = 0.0
    solve_s: float = 0.0

    @property
    def n_layers(self) -> int:
        return max(self.levels.values(), default=0)

    def z_mm(self, component: str) -> tuple[float, float]:
        """Bottom and top of a component's plate."""
        level = self.levels[component]
        return self.params.level_bottom_mm(level), self.params.level_top_mm(level)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        names = ", ".join(c.name for c in self.components)
        raise KeyError(f"no component {name!r}; components are {names}")

    def pin_heights(self, pin: Pin, guide: bool) -> PinHeights:
        """The heights of ``pin`` (its plates bottom-up in ``pin.components``); ``guide``:
        its top plate is the slider guide."""
        p = self.params
        anchor, top = pin.components[0], pin.components[-1]
        top_face = p.level_top_mm(self.levels[top])
        if guide:
            cap_z = top_face + 0.5 * p.gap_mm + 0.6 + p.clearance_mm
            cap_mm = top_face + 0.5 * p.gap_mm + p.cap_height_mm - cap_z - 0.2
        else:
            cap_z, cap_mm = top_face + p.clearance_mm, p.cap_mm
        spacers = []
        for lower, upper in zip(pin.components, pin.components[1:], strict=False):
            z0 = p.level_top_mm(self.levels[lower]) + 0.5 * p.gap_mm
            z1 = p.level_bottom_mm(self.levels[upper]) - 0.5 * p.gap_mm
            if z1 - z0 >= p.layer_height_mm:
                spacers.append((z0, z1))
        return PinHeights(
            anchor,
            top,
            p.level_top_mm(self.levels[anchor]),
            cap_z,
            cap_mm,
            p.level_bottom_mm(self.levels[top]),
            guide,
            tuple(spacers),
        )

    def column_radius_mm(self) -> float:
        """The column from a body up to its connector's plate: a little thinner than the
        arm's round end (coincident walls would pinch the printed mesh)."""
        return 0.5 * self.params.link_width_mm - 0.3

    def digest(self) -> str:
        """A fingerprint of the stack (its JSON, canonical), for the records that use it."""
        text = json.dumps(self.to_json(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def to_json(self) -> dict[str, Any]:
        p = self.params
        return {
            "format": STACK_FORMAT,
            "units": "mm",
            "linkage_sha256": self.linkage_sha256,
            "params": p.to_json(),
            "servo_hub": self.servo_hub,
            "layers": self.n_layers,
            "layer_heights_mm": {
                str(k): [round(p.level_bottom_mm(k), 6), round(p.level_top_mm(k), 6)]
                for k in range(1, self.n_layers + 1)
            },
            "components": [
                {
                    "name": c.name,
                    "kind": c.kind,
                    "frame": c.frame,
                    "body": c.body,
                    "level": self.levels[c.name],
                    "pins": list(c.pins),
                    "segments": [
                        [*map(float, s.a), *map(float, s.b), float(s.radius_mm)] for s in c.segments
                    ],
                    "attachment": None
                    if c.attachment is None
                    else [float(v) for v in c.attachment],
                    "stroke_mm": None if c.stroke_mm is None else [float(v) for v in c.stroke_mm],
                }
                for c in self.components
            ],
            "pins": [
                {
                    "name": pin.name,
                    "joints": list(pin.joints),
                    "ground": pin.ground,
                    "components": list(pin.components),
                }
                for pin in self.pins
            ],
            "constraints": list(self.constraints),
            "warnings": list(self.warnings),
        }


# How far inside its body's outline a column's footprint stays.
COLUMN_INSET_MM = 0.1


def column_outlines(design: Design, component: Component, radius_mm: float) -> list[np.ndarray]:
    """The footprint of a connector's (or the guide's) column at the first pose: the disc
    about its attachment point, cut to the body it stands on, so that no column overhangs
    its body (a thin panel's would reach over whatever passes beside it), by
    `COLUMN_INSET_MM`. CCW rings, mm; the circle as a 48-gon with its vertices on it."""
    import shapely

    assert component.attachment is not None and component.body is not None
    names = [b.name for b in design.moving_bodies]
    if component.body in names:
        moving = design.moving_body(component.body)
        polygon = moving.poses[0].apply(moving.polygon)
    else:
        polygon = next(b.polygon for b in design.fixed_bodies if b.name == component.body)
    body = shapely.make_valid(shapely.Polygon(np.asarray(polygon, dtype=np.float64)))
    t = 2.0 * np.pi * np.arange(48) / 48
    disc = shapely.Polygon(
        component.attachment + radius_mm * np.column_stack([np.cos(t), np.sin(t)])
    )
    # 0.1 mm inside the body's outline: walls that coincide would pinch the printed mesh.
    inner = body.buffer(-COLUMN_INSET_MM)
    cut = shapely.intersection(disc, inner if not inner.is_empty else body)
    parts = [g for g in getattr(cut, "geoms", [cut]) if isinstance(g, shapely.Polygon)]
    rings = []
    for part in parts:
        if part.area <= 1e-6:
            continue
        ring = np.asarray(shapely.geometry.polygon.orient(part, 1.0).exterior.coords)[:-1]
        rings.append(ring)
    return rings


def hubless_settings(params: FabParams | None = None) -> LayeringSettings:
    """The footprints `plan_stack` sweeps ``params`` (default: the default print settings)
    with when the servo hub is left out."""
    return replace((params or FabParams()).snapped().layering_settings(), hub_radius_mm=0.0)


def plan_stack(
    design: Design,
    linkage: Linkage,
    params: FabParams | None = None,
    hubless: LayeringProblem | None = None,
) -> Stack:
    """Solve the depth ordering of ``linkage`` with ``params`` (snapped to whole layers).

    The servo hub adds constraints (everything passing under it sits below the crank); if
    they leave no ordering, the stack is planned without the hub and says so in warnings,
    naming the hub's constraints that cannot all hold. Raises `NoLayeringError` when no
    ordering exists even then. ``hubless``: this linkage's sweep with `hubless_settings`,
    if the caller has it (synthesis does), so that it is not swept again, and the hub's
    sweep measures only what the hub changes.
    """
    params = (params or FabParams()).snapped()
    settings = params.layering_settings()
    warnings = list(merged_joint_warnings(linkage, settings.merge_tol_mm))
    hub = params.servo_hub
    if hubless is not None and hubless.settings != replace(settings, hub_radius_mm=0.0):
        hubless = None  # swept for other print settings
    if not hub and hubless is not None:
        problem = hubless
    else:
        # The hub changes the crank's footprint alone: every other test is the hub-less
        # sweep's own, taken from it rather than measured again.
        problem = layering_problem(design, linkage, settings, like=hubless)
    sweep_s = problem.sweep_time_s
    try:
        layering = solve_layering(problem, explain=not hub)
    except NoLayeringError:
        if not hub:
            raise
        bare = hubless or layering_problem(design, linkage, replace(settings, hub_radius_mm=0.0))
        sweep_s += bare.sweep_time_s
        try:
            layering = solve_layering(bare)
        except NoLayeringError as none:
            close = close_pins(linkage, params.link_width_mm)
            hint = f"{'; '.join(close)}, closer than a link width" if close else ""
            raise NoLayeringError(none.conflicts, hint) from None
        # What the hub asks beyond the bare ordering and cannot have: a deletion filter over
        # the hub problem's own constraints, the ones it shares with the bare one held.
        shared = set(bare.constraints)
        own = [c for c in problem.constraints if c not in shared]
        conflict = minimal_conflict(problem.names, own, fixed=bare.constraints)
        problem, hub = bare, False
        warnings.append(
            "no room for the servo-horn hub on the crank ("
            + "; ".join(str(c) for c in conflict)
            + "): built without it; drive the crank's ground pin another way"
        )
    levels = dict(layering.levels)
    pins = tuple(
        replace(pin, components=tuple(sorted(pin.components, key=lambda c: levels[c])))
        for pin in problem.pins
    )
    return Stack(
        params=params,
        servo_hub=hub,
        levels=levels,
        components=problem.components,
        pins=pins,
        linkage_sha256=linkage_digest(linkage),
        constraints=tuple(str(c) for c in problem.constraints),
        warnings=tuple(warnings),
        sweep_s=sweep_s,
        solve_s=layering.solve_time_s,
    )


def save_stack(stack: Stack, path: str | os.PathLike[str]) -> None:
    write_json_atomic(stack.to_json(), path)


def load_stack(path: str | os.PathLike[str], linkage: Linkage | None = None) -> Stack:
    """Read ``stack.json``; with ``linkage``, check that it was solved for that linkage.

    `StackError` names the file and the field at fault.
    """
    source = str(path)
    data = read_json(path, StackError)
    try:
        stack = _parse_stack(data, source)
    except StackError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, OverflowError, AttributeError) as exc:
        what = f"no field {exc}" if isinstance(exc, KeyError) else str(exc)
        raise StackError(source, None, f"not a stack file: {what}") from None
    if linkage is not None and stack.linkage_sha256 != linkage_digest(linkage):
        raise StackError(
            source,
            "linkage_sha256",
            "solved for another linkage.json (edited since synth?); delete it, and verify "
            "and fabricate solve the depth ordering again",
        )
    return stack


def _parse_stack(data: object, source: str) -> Stack:
    def fail(field: str | None, message: str) -> StackError:
        return StackError(source, field, message)

    if not isinstance(data, dict):
        raise fail(None, "expected a JSON object")
    if data.get("format") != STACK_FORMAT:
        raise fail("format", f"expected {STACK_FORMAT!r}, got {data.get('format')!r}")
    raw_params = data["params"]
    if not isinstance(raw_params, dict) or set(raw_params) != set(PARAM_FIELDS):
        raise fail("params", f"expected the fields {', '.join(PARAM_FIELDS)}")
    try:
        params = FabParams(**raw_params)
    except ParamError as exc:
        raise fail(f"params.{exc.field}", str(exc)) from None
    except TypeError as exc:
        raise fail("params", str(exc)) from None
    components: list[Component] = []
    levels: dict[str, int] = {}
    for i, c in enumerate(data["components"]):
        where = f"components[{i}]"
        level = c["level"]
        if not isinstance(level, int) or isinstance(level, bool) or not 1 <= level <= MAX_LEVELS:
            raise fail(f"{where}.level", f"expected a level in [1, {MAX_LEVELS}], got {level!r}")
        segments = []
        for k, seg in enumerate(c["segments"]):
            values = [float(v) for v in seg]
            if (
                len(values) != 5
                or not all(abs(v) <= MAX_COORDINATE_MM for v in values)
                or not MIN_RADIUS_MM <= values[4] <= MAX_LENGTH_MM
            ):
                raise fail(
                    f"{where}.segments[{k}]",
                    f"expected [ax, ay, bx, by, radius]: points within +-{MAX_COORDINATE_MM:g} "
                    f"mm, a radius in [{MIN_RADIUS_MM:g}, {MAX_LENGTH_MM:g}] mm",
                )
            segments.append(Segment(np.array(values[:2]), np.array(values[2:4]), values[4]))
        for key in ("frame", "body"):
            if c[key] is not None and not isinstance(c[key], str):
                raise fail(f"{where}.{key}", f"expected a name or null, got {c[key]!r}")
        attachment = c["attachment"]
        stroke = c["stroke_mm"]
        for key, value in (("attachment", attachment), ("stroke_mm", stroke)):
            if value is not None and (
                len(value) != 2 or not all(abs(float(v)) <= MAX_COORDINATE_MM for v in value)
            ):
                raise fail(f"{where}.{key}", "expected two finite numbers or null")
        component = Component(
            str(c["name"]),
            c["kind"],
            c["frame"],
            c["body"],
            tuple(str(p) for p in c["pins"]),
            tuple(segments),
            None if attachment is None else np.array([float(v) for v in attachment]),
            None if stroke is None else (float(stroke[0]), float(stroke[1])),
        )
        if component.kind not in ("link", "connector", "guide", "ground"):
            raise fail(f"{where}.kind", f"unknown kind {component.kind!r}")
        if component.name in levels:
            raise fail(f"{where}.name", f"component {component.name!r} given twice")
        levels[component.name] = level
        components.append(component)
    pins = []
    for i, pin in enumerate(data["pins"]):
        on = tuple(str(c) for c in pin["components"])
        unknown = [c for c in on if c not in levels]
        if unknown:
            raise fail(f"pins[{i}].components", f"no component {unknown[0]!r}")
        on = tuple(sorted(on, key=lambda c: levels[c]))  # bottom-up, whatever the file's order
        pins.append(
            Pin(str(pin["name"]), tuple(str(j) for j in pin["joints"]), on, bool(pin["ground"]))
        )
    return Stack(
        params=params,
        servo_hub=bool(data["servo_hub"]),
        levels=levels,
        components=tuple(components),
        pins=tuple(pins),
        linkage_sha256=str(data["linkage_sha256"]),
        constraints=tuple(str(c) for c in data.get("constraints", ())),
        warnings=tuple(str(w) for w in data.get("warnings", ())),
    )


def check_stack(stack: Stack, design: Design, linkage: Linkage, source: str) -> None:
    """`StackError` unless every plate and pin of ``stack`` names parts of ``linkage`` and
    ``design`` as a planned stack does (a hand-edited stack.json can keep the linkage's
    fingerprint and still name a link that is not there)."""
    links = {link.name: link for link in linkage.links}
    joints = set(linkage.joint_names)
    moving = {b.name for b in design.moving_bodies}
    fixed = {b.name for b in design.fixed_bodies}
    carriers = {body: link.name for body, link in linkage.body_links().items()}
    pins = {pin.name for pin in stack.pins}
    for i, c in enumerate(stack.components):
        where = f"components[{i}]"
        if c.kind == "link":
            ok = c.frame in links and links[c.frame].body is None and c.body is None
        elif c.kind == "connector":
            ok = (c.body in moving and c.frame == carriers.get(c.body)) or (
                c.body in fixed and c.frame is None
            )
        elif c.kind == "guide":
            ok = c.body in fixed and c.frame is None and linkage.slider is not None
        else:
            ok = c.frame is None and c.body is None
        if not ok:
            raise StackError(
                source, where, f"{c.kind} {c.name!r} names no such part of the linkage"
            )
        if c.kind in ("connector", "guide") and c.attachment is None:
            raise StackError(source, f"{where}.attachment", "a connector needs its attachment")
        missing = [p for p in c.pins if p not in pins]
        if missing:
            raise StackError(source, f"{where}.pins", f"no pin {missing[0]!r}")
    for i, pin in enumerate(stack.pins):
        if not pin.joints or any(j not in joints for j in pin.joints):
            raise StackError(source, f"pins[{i}].joints", "names a joint the linkage lacks")
    frames = [c.frame for c in stack.components if c.kind == "link"]
    if len(set(frames)) != len(frames):
        raise StackError(source, "components", "a link has two plates")
    if len(pins) != len(stack.pins):
        raise StackError(source, "pins", "two pins have one name")
    if (linkage.slider is not None) != any(c.kind == "guide" for c in stack.components):
        raise StackError(source, "components", "a slider needs its guide, and only a slider")


def stack_for(
    folder: str | os.PathLike[str],
    design: Design,
    linkage: Linkage,
    params: FabParams | None = None,
) -> tuple[Stack, str]:
    """The stack of a stage folder: its ``stack.json`` when that was solved for this
    linkage (and, when ``params`` are given, with them), else a freshly planned one.

    Returns the stack and where it came from: ``"stack.json"``, or why it was planned
    (``"planned: no stack.json"``, ``"planned: other print settings"``...). A malformed
    stack.json is `StackError`; `NoLayeringError` when a plan finds no ordering.
    """
    path = Path(folder) / STACK_FILE
    wanted = None if params is None else params.snapped()
    if not path.is_file():
        return plan_stack(design, linkage, wanted), f"planned: no {STACK_FILE}"
    stack = load_stack(path)
    check_stack(stack, design, linkage, str(path))
    if stack.linkage_sha256 != linkage_digest(linkage):
        return plan_stack(design, linkage, wanted), f"planned: {STACK_FILE} is for another linkage"
    if wanted is not None and wanted != stack.params:
        return plan_stack(design, linkage, wanted), "planned: other print settings"
    return stack, STACK_FILE
