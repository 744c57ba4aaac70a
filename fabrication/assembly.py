"""The printed mechanism: every part as a solid at the first pose, and how it moves.

From a solved depth ordering, builds the bodies (extruded, with their connectors, pins and
the slider guide fused on), the links (binary, ternary, the crank with its servo hub), the
carriage and the spacers, each placed at the heights of Eq. 20; `posed` moves them to any
crank angle with the linkage's own kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from manifold3d import CrossSection, Manifold
from numpy.typing import ArrayLike

from linkwright.fabrication import parts as geo
from linkwright.synthesis.design import Design
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.layering import Component, frame_motions, solve_joints
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.stack import FabParams, Stack, column_outlines

PartKind = Literal["body", "link", "carriage", "spacer"]


@dataclass(frozen=True)
class PinGeometry:
    """One snap pin, for checks: where it stands and what it passes through.

    holed: the components it passes through (all on it but its anchor); cap_z_mm: height
    of the cap's flat underside; top: the component the cap holds.
    """

    name: str
    xy: FloatArray  # (2,) first pose
    anchor: str
    holed: tuple[str, ...]
    top: str
    solid: Manifold
    cap_z_mm: float
    recessed: bool  # the cap snaps into the carriage's counterbore


@dataclass(frozen=True)
class PartInstance:
    """One physical part at the first pose (world frame, mm).

    frame: the link it moves with (None: ground); follows: a joint whose translation it
    follows (spacers, the carriage), else None. layer: its plate's level (bodies: 0).
    components: the layering components it realises. flip: printed upside down.
    """

    name: str
    kind: PartKind
    solid: Manifold
    frame: str | None
    follows: str | None
    layer: int
    components: tuple[str, ...] = ()
    flip: bool = False
    supports: bool = False
    note: str = ""


@dataclass(frozen=True)
class Assembly:
    """The parts of one stack (`synthesis.stack.Stack`), at the first pose."""

    parts: tuple[PartInstance, ...]
    pins: tuple[PinGeometry, ...]
    stack: Stack
    linkage: Linkage
    warnings: tuple[str, ...] = field(default=())

    @property
    def params(self) -> FabParams:
        return self.stack.params

    @property
    def servo_hub(self) -> bool:
        return self.stack.servo_hub

    def part(self, name: str) -> PartInstance:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(f"no part {name!r}; parts are {', '.join(p.name for p in self.parts)}")

    def part_of_component(self, component: str) -> PartInstance:
        for p in self.parts:
            if component in p.components:
                return p
        raise KeyError(f"no part realises component {component!r}")


def build_assembly(design: Design, linkage: Linkage, stack: Stack) -> Assembly:
    """All parts of ``stack`` at the first pose."""
    params = stack.params
    servo_hub = stack.servo_hub
    n = params.segments
    z = stack.levels
    comps = {c.name: c for c in stack.components}
    xy = {j.name: j.xy for j in linkage.joints}

    # Pins: anchored on their lowest plate, holes in every other plate on them.
    pins: list[PinGeometry] = []
    holes: dict[str, list[FloatArray]] = {c: [] for c in comps}
    spacers: list[PartInstance] = []
    fused: dict[str, list[Manifold]] = {c: [] for c in comps}
    for p in stack.pins:
        stack_of_pin = p.components
        centre = xy[p.joints[0]]
        if len(stack_of_pin) < 2:
            continue
        h = stack.pin_heights(p, comps[stack_of_pin[-1]].kind == "guide")
        for name in stack_of_pin[1:]:
            holes[name].append(centre)
        solid = geo.pin(centre, h.base_z - geo.FUSE_MM, h.cap_z, h.cap_mm, h.split_from, params)
        fused[h.anchor].append(solid)
        pins.append(
            PinGeometry(
                p.name, centre, h.anchor, tuple(stack_of_pin[1:]), h.top, solid, h.cap_z, h.recessed
            )
        )
        for k, (z0, z1) in enumerate(h.spacers):
            spacers.append(
                PartInstance(
                    f"spacer:{p.name}:{k}",
                    "spacer",
                    geo.spacer(centre, z0, z1, params),
                    None,
                    p.joints[0],
                    0,
                    note=f"{z1 - z0:.2f} mm",
                )
            )

    def plate(c: Component) -> Manifold:
        """A component's plate at its layer, with its holes cut and its pins fused."""
        lo, hi = params.level_bottom_mm(z[c.name]), params.level_top_mm(z[c.name])
        section = geo.union2d([geo.capsule(s.a, s.b, s.radius_mm, n) for s in c.segments])
        cuts: list[CrossSection] = [
            geo.circle(h, params.hole_radius_mm, n, hole=True) for h in holes[c.name]
        ]
        if c.kind == "guide":
            assert c.stroke_mm is not None and linkage.slider is not None
            u, o = linkage.slider.direction, linkage.slider.origin
            reach = 0.5 * params.carriage_length_mm + params.clearance_mm
            lo_s, hi_s = c.stroke_mm[0] - reach, c.stroke_mm[1] + reach
            cuts = [
                geo.rectangle(
                    o + 0.5 * (lo_s + hi_s) * u,
                    u,
                    hi_s - lo_s,
                    params.carriage_width_mm + 2 * params.clearance_mm,
                )
            ]
        if cuts:
            section = section - geo.union2d(cuts)
        solid = geo.slab(section, lo, hi)
        if c.attachment is not None:
            # The column down to the body's face, cut to the body (`column_outlines`).
            rings = column_outlines(design, c, stack.column_radius_mm())
            column = geo.slab(
                CrossSection(rings), params.body_height_mm - geo.FUSE_MM, lo + geo.FUSE_MM
            )
            solid = geo.union([solid, column])
        return geo.union([solid, *fused[c.name]]) if fused[c.name] else solid

    instances: list[PartInstance] = []
    crank = linkage.crank_link.name
    for c in stack.components:
        if c.kind == "link":
            solid = plate(c)
            note = "binary link" if len(c.pins) == 2 else f"{len(c.pins)}-pin link"
            if servo_hub and c.frame == crank:
                centre = xy[linkage.crank.ground]
                hub, cut = geo.servo_hub(centre, params.level_top_mm(z[c.name]), params)
                solid = geo.union([solid, hub]) - cut
                note = "crank with the servo-horn hub"
            instances.append(
                PartInstance(
                    c.name.split(":", 1)[1],
                    "link",
                    solid,
                    c.frame,
                    None,
                    z[c.name],
                    (c.name,),
                    note=note,
                )
            )
        elif c.kind == "ground":
            instances.append(
                PartInstance(
                    "ground-frame",
                    "link",
                    plate(c),
                    None,
                    None,
                    z[c.name],
                    (c.name,),
                    note="ground frame: mount it",
                )
            )

    for body in design.fixed_bodies:
        members = [c for c in stack.components if c.body == body.name]
        solid = geo.slab(CrossSection([np.asarray(body.polygon)]), 0.0, params.body_height_mm)
        solid = geo.union([solid, *(plate(c) for c in members)])
        instances.append(
            PartInstance(
                body.name,
                "body",
                solid,
                None,
                None,
                0,
                tuple(c.name for c in members),
                supports=bool(members),
                note="fixed body",
            )
        )
    body_links = linkage.body_links()
    for mbody in design.moving_bodies:
        members = [c for c in stack.components if c.body == mbody.name]
        outline = mbody.poses[0].apply(mbody.polygon)
        solid = geo.slab(CrossSection([outline]), 0.0, params.body_height_mm)
        solid = geo.union([solid, *(plate(c) for c in members)])
        instances.append(
            PartInstance(
                mbody.name,
                "body",
                solid,
                body_links[mbody.name].name,
                None,
                0,
                tuple(c.name for c in members),
                supports=bool(members),
                note="moving body",
            )
        )

    guide = next((c for c in stack.components if c.kind == "guide"), None)
    if guide is not None and linkage.slider is not None:
        instances.append(_carriage(linkage, guide, z[guide.name], params))
    instances.extend(spacers)
    return Assembly(tuple(instances), tuple(pins), stack, linkage, stack.warnings)


def _carriage(linkage: Linkage, guide: Component, level: int, params: FabParams) -> PartInstance:
    """A block that slides in the guide's slot, a flange over it; the pin snaps in a counterbore."""
    assert linkage.slider is not None
    n = params.segments
    u = linkage.slider.direction
    centre = linkage.joints[linkage.joint_index(linkage.slider.joint)].xy
    lo, hi = params.level_bottom_mm(level), params.level_top_mm(level)
    flange0 = hi + 0.5 * params.gap_mm
    flange1 = flange0 + params.cap_height_mm
    block = geo.slab(
        geo.rectangle(centre, u, params.carriage_length_mm, params.carriage_width_mm),
        lo,
        flange0 + geo.FUSE_MM,
    )
    flange = geo.slab(
        geo.rectangle(centre, u, params.carriage_length_mm, params.carriage_flange_width_mm),
        flange0,
        flange1,
    )
    bore = geo.cylinder(centre, params.hole_radius_mm, lo - 1.0, flange1 + 1.0, n, hole=True)
    counterbore = geo.cylinder(
        centre,
        params.hole_radius_mm + params.lip_mm + params.clearance_mm,
        flange0 + 0.6,
        flange1 + 1.0,
        n,
        hole=True,
    )
    solid = geo.union([block, flange]) - geo.union([bore, counterbore])
    return PartInstance(
        "carriage",
        "carriage",
        solid,
        None,
        linkage.slider.joint,
        level,
        (),
        flip=True,
        note="slides in the guide; print flange down",
    )


def posed(assembly: Assembly, crank_deg: ArrayLike) -> list[list[Manifold]]:
    """The parts (in `Assembly.parts` order) at each crank angle ``(A,)`` deg."""
    linkage = assembly.linkage
    angles = np.asarray(crank_deg, dtype=np.float64)
    joints = solve_joints(linkage, angles)
    motions = frame_motions(linkage, joints, assembly.stack.components)
    for part in assembly.parts:  # bodies move with their link even when no plate names it
        if part.frame is not None and part.frame not in motions:
            motions.update(frame_motions(linkage, joints, [_frame_only(part.frame)]))
    xy0 = linkage.xy
    out: list[list[Manifold]] = []
    for a in range(angles.size):
        row = []
        for part in assembly.parts:
            if part.follows is not None:
                j = linkage.joint_index(part.follows)
                d = joints[a, j] - xy0[j]
                row.append(part.solid.translate((float(d[0]), float(d[1]), 0.0)))
                continue
            tx, ty, dtheta = motions[part.frame][a]
            c, s = np.cos(dtheta), np.sin(dtheta)
            matrix = [[c, -s, 0.0, tx], [s, c, 0.0, ty], [0.0, 0.0, 1.0, 0.0]]
            row.append(part.solid.transform([[float(v) for v in r] for r in matrix]))
        out.append(row)
    return out


def _frame_only(frame: str) -> Component:
    return Component(frame, "link", frame, None, (), ())
