"""A linkage and its design as a MuJoCo model, built with `mujoco.MjSpec`.

The fixed bodies are the world; the links form a kinematic tree of hinges (and a
slide for the slider's carriage) grown from the ground; each independent loop is
closed by one equality ``connect`` at a revolute pin. The model is assembled in
the first pose (every ``qpos0`` is zero there), in metres.

The contact geometry is the printed stack (`synthesis.stack.Stack`, what ``fabricate``
builds its solids from): every plate at its level and height, cut into convex pieces (its
capsules as the printer's polygons), the connector columns down to the bodies, the pins
with their spacers and snap caps, the servo hub, the slider's guide and carriage. The
holes are not modelled: the parts that share a pin never collide with each other.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np
import trimesh

from linkwright.sim.servo import DEFAULT_SERVO, SERVOS, ServoRating
from linkwright.sim.settings import GRAVITY_MODES
from linkwright.sim.shapes import capsule_outline, convex_pieces, prism
from linkwright.sim.units import mm_to_m
from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.hold_rule import PLA_DENSITY_KG_M3 as PLA_DENSITY_KG_M3
from linkwright.synthesis.layering import Component
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.stack import Stack, column_outlines, linkage_digest, plan_stack

WORLD = "world"
# The MuJoCo body of the servo-horn hub on the crank.
HUB = "servo-hub"


# The integrator and step: implicitfast integrates the servo's velocity gain and any
# joint damping implicitly, so the stiff position loop cannot go unstable; 0.5 ms keeps
# the loop-closure time constant (2 steps, below) short next to the crank's motion.
TIMESTEP_S = 0.0005
# Loop closures: MuJoCo's default solref (0.02 s, a spring that lets a pin open by
# millimetres under load) is far too soft for a linkage. The time constant is the
# smallest that stays stable (`LOOP_SOLREF_STEPS` timesteps) and solimp's impedance is
# close to 1 over the whole width, so the pin behaves as a hard joint that drifts by
# micrometres.
LOOP_SOLREF_STEPS = 2
LOOP_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)

_GROUPS = {"body": 0, "link": 1, "pin": 2, "avoid": 3, "site": 4}
_MESH = mujoco.mjtGeom.mjGEOM_MESH


@dataclass(frozen=True, slots=True)
class ModelOptions:
    """stack: the printed depth stack of the linkage (None: planned with the default print
    settings, `synthesis.stack.plan_stack`); timestep_s: the physics' step [s] (None:
    `TIMESTEP_S`; `verify` refines it where a motion needs a finer one)."""

    servo: ServoRating = SERVOS[DEFAULT_SERVO]
    gravity: str = "plane"
    payloads_g: Mapping[str, float] = field(default_factory=dict)
    stack: Stack | None = None
    timestep_s: float | None = None

    def step_s(self) -> float:
        """The physics' timestep [s]: ``timestep_s``, or `TIMESTEP_S` when it is None."""
        return TIMESTEP_S if self.timestep_s is None else self.timestep_s


@dataclass(frozen=True, slots=True)
class LoopClosure:
    """The equality ``connect`` that closes one loop at revolute pin ``joint``."""

    joint: str
    body1: str
    body2: str


@dataclass(frozen=True, slots=True)
class TreeJoint:
    """The MuJoCo joint ``name`` that attaches part ``child`` to ``parent`` at ``pin``."""

    name: str
    parent: str
    child: str
    pin: str
    kind: str  # "hinge" or "slide"


@dataclass(frozen=True)
class BuiltModel:
    """The spec, its compiled model, and the names that tie them back to the linkage.

    parts: MuJoCo body name of every part (links, ``slider``), world excluded.
    geom_labels: for every geom id, the part a report names (a moving or fixed body of
    the design, a link, ``avoid_regions[i]``), or None for visual-only geoms.
    sites: ``(joint, part) -> site name``, the pin as seen by each member part.
    unchecked: pairs of MuJoCo bodies that may overlap (both orders): a moving body's own
    avoid regions against the parts not held to them (`_Builder._add_avoid`).
    excluded: pairs of MuJoCo bodies (both orders) that never collide: the parts on one
    pin (its holes are not modelled), the slider's carriage and its guide.
    stack: the printed stack the geometry is; geom_layers: the z range [mm] of each geom.
    """

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    parts: tuple[str, ...]
    tree: tuple[TreeJoint, ...]
    loops: tuple[LoopClosure, ...]
    crank_joint: str
    sites: dict[tuple[str, str], str]
    geom_labels: tuple[str | None, ...]
    geom_layers: tuple[tuple[float, float], ...]  # z range [mm] of every geom
    members: dict[str, tuple[str, ...]]  # joint -> parts sharing it
    meshes: dict[str, tuple[FloatArray, np.ndarray]]  # mesh name -> vertices [m], faces
    unchecked: frozenset[tuple[str, str]] = frozenset()
    excluded: frozenset[tuple[str, str]] = frozenset()
    stack: Stack | None = None

    def part_of_body(self, body_id: int) -> str:
        return str(self.model.body(body_id).name)


def members_parts(members: dict[str, tuple[str, ...]]) -> list[str]:
    """Every part of the linkage named in ``members`` (links, the slider), world excluded."""
    return sorted({p for parts in members.values() for p in parts} - {WORLD})


def build_model(
    design: Design, linkage: Linkage, options: ModelOptions | None = None
) -> BuiltModel:
    """The MuJoCo model of ``linkage`` carrying the bodies of ``design``, in its first pose."""
    return _Builder(design, linkage, options or ModelOptions()).build()


class _Builder:
    def __init__(self, design: Design, linkage: Linkage, options: ModelOptions) -> None:
        if options.gravity not in GRAVITY_MODES:
            raise InputError(
                "--gravity",
                None,
                f"unknown gravity {options.gravity!r}; allowed: {', '.join(GRAVITY_MODES)}",
            )
        linkage.check_against_design([b.name for b in design.moving_bodies])
        self.design = design
        self.linkage = linkage
        self.options = options
        self.stack = options.stack or plan_stack(design, linkage)
        if self.stack.linkage_sha256 != linkage_digest(linkage):
            raise InputError("stack.json", "linkage_sha256", "solved for another linkage")
        self.params = self.stack.params
        self.spec = mujoco.MjSpec()
        self.bodies: dict[str, mujoco.MjsBody] = {WORLD: self.spec.worldbody}
        self.origin_mm: dict[str, FloatArray] = {WORLD: np.zeros(2)}
        self.geom_labels: dict[str, str | None] = {}
        self.geom_layers: dict[str, tuple[float, float]] = {}
        self.meshes: dict[str, tuple[FloatArray, np.ndarray]] = {}
        self.sites: dict[tuple[str, str], str] = {}
        self.unchecked: frozenset[tuple[str, str]] = frozenset()
        self.excluded: set[tuple[str, str]] = set()

    # The whole build -------------------------------------------------------

    def build(self) -> BuiltModel:
        self._options()
        members = self._members()
        tree, loops = self._topology(members)
        for tj in tree:
            self._add_part(tj)
        for fixed in self.design.fixed_bodies:
            self._add_fixed(fixed.name, fixed.polygon)
        self._add_stack()
        for i, region in enumerate(self.design.avoid_regions):
            self._add_avoid(f"avoid:{i}", f"avoid_regions[{i}]", region)
        for k, moving in enumerate(self.design.moving_bodies):
            for i, region in enumerate(moving.avoid_regions):
                name = f"avoid:{moving.name}:{i}"
                self._add_avoid(name, f"moving_bodies[{k}].avoid_regions[{i}]", region)
                moving_connectors = [
                    c.name
                    for c in self.stack.components
                    if c.kind == "connector" and c.frame is not None
                ]
                hub = [HUB] if HUB in self.bodies else []
                for part in members_parts(members) + moving_connectors + hub:
                    if self._owner(part) != moving.name:
                        self.spec.add_exclude(bodyname1=name, bodyname2=part)
                        self.unchecked |= {(name, part), (part, name)}
        self._add_pins(members)
        for parts in members.values():
            for i, a in enumerate(parts):
                for b in parts[i + 1 :]:
                    self._exclude(a, b)
        for loop in loops:
            self._add_loop(loop)
        self._add_payloads()
        crank_joint = self._add_servo(tree)
        model = self.spec.compile()
        labels = tuple(self.geom_labels.get(model.geom(g).name) for g in range(model.ngeom))
        layers = tuple(
            self.geom_layers.get(model.geom(g).name, (0.0, 0.0)) for g in range(model.ngeom)
        )
        return BuiltModel(
            spec=self.spec,
            model=model,
            parts=tuple(tj.child for tj in tree),
            tree=tuple(tree),
            loops=tuple(loops),
            crank_joint=crank_joint,
            sites=self.sites,
            geom_labels=labels,
            geom_layers=layers,
            members=members,
            meshes=self.meshes,
            unchecked=self.unchecked,
            excluded=frozenset(self.excluded),
            stack=self.stack,
        )

    def _exclude(self, a: str, b: str) -> None:
        if a == b or (a, b) in self.excluded:
            return
        self.spec.add_exclude(bodyname1=a, bodyname2=b)
        self.excluded |= {(a, b), (b, a)}

    def _options(self) -> None:
        spec = self.spec
        spec.modelname = f"linkwright {self.design.name}"
        spec.option.timestep = self.options.step_s()
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
        # A tight tolerance: the loop closures are nearly hard constraints and the
        # torque read back must not carry solver noise.
        spec.option.iterations = 100
        spec.option.tolerance = 1e-10
        g = {"plane": (0.0, -9.81, 0.0), "down": (0.0, 0.0, -9.81), "none": (0.0, 0.0, 0.0)}
        spec.option.gravity = g[self.options.gravity]
        # Only the explicit exclusions (parts that share a joint) may skip contact:
        # MuJoCo's own parent-child filter would also hide a body hitting its parent.
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
        spec.compiler.degree = False
        # A light, flat background for renders (MuJoCo clears to black without a skybox).
        spec.add_texture(
            name="background",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
            rgb1=[1.0, 1.0, 1.0],
            rgb2=[1.0, 1.0, 1.0],
            width=16,
            height=16,
        )
        spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
        spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
        spec.worldbody.add_light(
            name="key", pos=[0.0, 0.0, 2.0], dir=[0.0, 0.0, -1.0], diffuse=[0.3, 0.3, 0.3]
        )

    def _members(self) -> dict[str, tuple[str, ...]]:
        """For every joint, the parts that share it: links, the world for a ground joint,
        and the slider's block for the sliding joint."""
        members: dict[str, list[str]] = {
            j.name: [WORLD] if j.ground else [] for j in self.linkage.joints
        }
        for link in self.linkage.links:
            for name in link.joints:
                members[name].append(link.name)
        if self.linkage.slider is not None:
            members[self.linkage.slider.joint].append("slider")
        return {name: tuple(parts) for name, parts in members.items()}

    def _topology(
        self, members: dict[str, tuple[str, ...]]
    ) -> tuple[list[TreeJoint], list[LoopClosure]]:
        """A spanning tree grown breadth-first from the world, and one connect per extra loop.

        At each joint, the parts already pinned together through the tree form groups;
        k groups need k - 1 connects, each closing one independent loop.
        """
        joints_of: dict[str, list[str]] = {WORLD: []}
        crank_ground = self.linkage.crank.ground
        ground = [j.name for j in self.linkage.joints if j.ground]
        joints_of[WORLD] = [crank_ground] + [j for j in ground if j != crank_ground]
        for link in self.linkage.links:
            joints_of[link.name] = list(link.joints)
        tree: list[TreeJoint] = []
        visited = {WORLD}
        queue = [WORLD]
        if self.linkage.slider is not None:
            joints_of["slider"] = [self.linkage.slider.joint]
        while queue:
            part = queue.pop(0)
            for pin in joints_of[part]:
                for other in members[pin]:
                    if other not in visited:
                        visited.add(other)
                        queue.append(other)
                        tree.append(TreeJoint(f"{pin}@{other}", part, other, pin, "hinge"))
            if part == WORLD and self.linkage.slider is not None and "slider" not in visited:
                visited.add("slider")
                queue.append("slider")
                pin = self.linkage.slider.joint
                tree.append(TreeJoint(f"slide@{pin}", WORLD, "slider", pin, "slide"))
        loops = []
        for pin, parts in members.items():
            group = {p: p for p in parts}
            for tj in tree:
                if tj.pin == pin and tj.kind == "hinge":
                    group[_find(group, tj.child)] = _find(group, tj.parent)
            roots = list(dict.fromkeys(_find(group, p) for p in parts))
            for other in roots[1:]:
                first = roots[0]
                # body1 carries the anchor; keep the world as body2 so the anchor is in a
                # moving link's frame.
                body1, body2 = (other, first) if first == WORLD else (first, other)
                loops.append(LoopClosure(pin, body1, body2))
        return tree, loops

    # Parts ---------------------------------------------------------------------

    def _xy(self, joint: str) -> FloatArray:
        return self.linkage.joints[self.linkage.joint_index(joint)].xy

    def _add_part(self, tj: TreeJoint) -> None:
        parent = self.bodies[tj.parent]
        origin = self._xy(tj.pin)
        rel = mm_to_m(origin - self.origin_mm[tj.parent])
        body = parent.add_body(name=tj.child, pos=[float(rel[0]), float(rel[1]), 0.0])
        self.bodies[tj.child] = body
        self.origin_mm[tj.child] = origin
        if tj.kind == "hinge":
            body.add_joint(name=tj.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0])
        else:
            assert self.linkage.slider is not None
            u = self.linkage.slider.direction
            body.add_joint(
                name=tj.name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[float(u[0]), float(u[1]), 0.0]
            )
        if tj.child == "slider":
            self._add_carriage(body)
            return
        link = next(link for link in self.linkage.links if link.name == tj.child)
        if link.body is not None:
            moving = self.design.moving_body(link.body)
            world = moving.poses[0].apply(moving.polygon)
            pieces = convex_pieces(world)
            colour = _body_colour(self.design.moving_bodies.index(moving))
            z = (0.0, self.params.body_height_mm)
            self._add_prisms(
                body, tj.child, f"body:{link.body}", link.body, pieces, z, colour, "body"
            )

    def _add_fixed(self, name: str, polygon: FloatArray) -> None:
        # A static child of the world (no joint): part of the world, yet its own body, so
        # the exclusions of the ground pins (world <-> link) do not hide it.
        body = self.spec.worldbody.add_body(name=f"fixed:{name}")
        self.bodies[f"fixed:{name}"] = body
        self.origin_mm[f"fixed:{name}"] = np.zeros(2)
        z = (0.0, self.params.body_height_mm)
        self._add_prisms(
            body,
            f"fixed:{name}",
            f"fixed:{name}",
            name,
            convex_pieces(polygon),
            z,
            (0.55, 0.55, 0.55, 1.0),
            "body",
        )

    # The printed stack ---------------------------------------------------------------

    def _holder(self, component: Component) -> str:
        """The MuJoCo body of a plate: a link's plate is its link; a connector (the guide, a
        ground frame) is a body of its own without a joint, a child of the part it is printed
        fused to (a moving body's link, a fixed body, the world), so that excluding the parts
        on one pin leaves its other pins and the body it stands on in the check."""
        if component.kind == "link":
            assert component.frame is not None
            return component.frame
        if component.frame is not None:  # a connector of a moving body
            parent = component.frame
        elif component.body is not None:  # a connector of a fixed body, the guide
            parent = f"fixed:{component.body}"
        else:
            parent = WORLD
        name = component.name
        if name not in self.bodies:
            self.bodies[name] = self.bodies[parent].add_body(name=name)
            self.origin_mm[name] = self.origin_mm[parent]
            if parent != WORLD:
                self._exclude(name, parent)  # its column stands on the body
        return name

    def _add_stack(self) -> None:
        """Every plate, column, pin, spacer, cap and the hub, as `fabricate` prints them."""
        stack, prm = self.stack, self.params
        n = prm.segments
        comps = {c.name: c for c in stack.components}
        holder = {c.name: self._holder(c) for c in stack.components}
        by_body: dict[str, list[str]] = {}
        for c in stack.components:
            if c.kind != "link" and c.body is not None:
                by_body.setdefault(c.body, []).append(holder[c.name])
        for fused in by_body.values():  # one printed part: the body and its connectors
            for a, b in itertools.combinations(fused, 2):
                self._exclude(a, b)
        crank = self.linkage.crank_link.name
        for c in stack.components:
            part = holder[c.name]
            z = stack.z_mm(c.name)
            label = c.frame if c.kind == "link" else c.name
            assert label is not None
            level = stack.levels[c.name]
            colour = _colour(level - 1, alpha=1.0) if c.kind == "link" else (0.6, 0.6, 0.62, 1.0)
            pieces = [capsule_outline(seg.a, seg.b, seg.radius_mm, n) for seg in c.segments]
            self._add_prisms(self.bodies[part], part, c.name, label, pieces, z, colour, "link")
            if c.attachment is not None:
                # The column down to the body's face, cut to the body (as printed).
                rings = column_outlines(self.design, c, stack.column_radius_mm())
                column = [piece for ring in rings for piece in convex_pieces(ring)]
                zc = (prm.body_height_mm, z[0])
                self._add_prisms(
                    self.bodies[part], part, f"{c.name}:column", label, column, zc, colour, "link"
                )
            if c.kind == "link" and c.frame == crank and stack.servo_hub:
                # A body of its own fused to the crank, as a connector is to its body: the
                # parts on the crank's tip pin pass through the crank's holes, not the hub's.
                self.bodies[HUB] = self.bodies[part].add_body(name=HUB)
                self.origin_mm[HUB] = self.origin_mm[part]
                self._exclude(HUB, part)
                hub = self._xy(self.linkage.crank.ground)
                top = z[1]
                self._add_cylinder(
                    HUB,
                    "servo-hub",
                    label,
                    hub,
                    prm.hub_radius_mm - 0.5,
                    (top, top + prm.hub_height_mm),
                    (0.2, 0.2, 0.22, 1.0),
                )
        for pin in stack.pins:
            if len(pin.components) < 2:
                continue
            h = stack.pin_heights(pin, comps[pin.components[-1]].kind == "guide")
            anchor = comps[h.anchor]
            owner = "slider" if anchor.kind == "guide" else holder[h.anchor]
            xy = self._xy(pin.joints[0])
            gold = (0.85, 0.7, 0.2, 1.0)
            label = f"pin {pin.name}"
            self._add_cylinder(
                owner, f"pin:{pin.name}", label, xy, prm.pin_radius_mm, (h.base_z, h.cap_z), gold
            )
            self._add_cylinder(
                owner,
                f"pin:{pin.name}:cap",
                label,
                xy,
                prm.cap_radius_mm,
                (h.cap_z, h.cap_z + h.cap_mm),
                gold,
            )
            for k, zz in enumerate(h.spacers):
                self._add_cylinder(
                    owner,
                    f"pin:{pin.name}:spacer{k}",
                    label,
                    xy,
                    prm.spacer_outer_radius_mm,
                    zz,
                    (0.9, 0.9, 0.9, 1.0),
                )
            # The parts on one pin pass through each other's holes: never a contact. The
            # hub's bore holds the cap of the crank's ground pin.
            on = {holder[c] for c in pin.components} | {owner}
            if HUB in self.bodies and self.linkage.crank.ground in pin.joints:
                on.add(HUB)
            if self.linkage.slider is not None and any(
                j == self.linkage.slider.joint for j in pin.joints
            ):
                on.add("slider")
            for a, b in itertools.combinations(sorted(on), 2):
                self._exclude(a, b)
        guide = comps.get("guide")
        if guide is not None:
            self._exclude("slider", holder["guide"])  # the carriage runs in its slot

    def _add_carriage(self, body: mujoco.MjsBody) -> None:
        """The carriage in the guide's slot, its flange over it (`fabrication.assembly`)."""
        assert self.linkage.slider is not None
        prm = self.params
        u = self.linkage.slider.direction
        centre = self._xy(self.linkage.slider.joint)
        lo, hi = self.stack.z_mm("guide")
        flange0 = hi + 0.5 * prm.gap_mm
        colour = (0.35, 0.35, 0.4, 1.0)
        for key, width, z in (
            ("block", prm.carriage_width_mm, (lo, flange0)),
            ("flange", prm.carriage_flange_width_mm, (flange0, flange0 + prm.cap_height_mm)),
        ):
            piece = _rectangle(centre, u, prm.carriage_length_mm, width)
            self._add_prisms(
                body, "slider", f"carriage:{key}", "slider", [piece], z, colour, "link"
            )

    def _add_avoid(self, name: str, label: str, region: FloatArray) -> None:
        # No link may enter an avoid region: a static solid through every link layer.
        body = self.spec.worldbody.add_body(name=name)
        self.bodies[name] = body
        self.origin_mm[name] = np.zeros(2)
        prm = self.params
        top = prm.level_top_mm(max(self.stack.n_layers, 1)) + prm.cap_height_mm
        z = (prm.body_height_mm + 0.5 * prm.gap_mm, top)
        self._add_prisms(
            body, name, name, label, convex_pieces(region), z, (0.9, 0.2, 0.2, 0.25), "avoid"
        )

    def _add_cylinder(
        self,
        part: str,
        name: str,
        label: str,
        xy_mm: FloatArray,
        radius_mm: float,
        z_mm: tuple[float, float],
        rgba: tuple[float, float, float, float],
    ) -> None:
        """A contact cylinder about z on ``part`` (pins, caps, spacers, columns, the hub)."""
        if z_mm[1] - z_mm[0] <= 0.0:
            return
        rel = mm_to_m(np.asarray(xy_mm) - self.origin_mm[part])
        self.bodies[part].add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[mm_to_m(radius_mm), mm_to_m(0.5 * (z_mm[1] - z_mm[0])), 0.0],
            pos=[float(rel[0]), float(rel[1]), mm_to_m(0.5 * (z_mm[0] + z_mm[1]))],
            density=PLA_DENSITY_KG_M3,
            rgba=list(rgba),
            group=_GROUPS["pin"],
            friction=[0.3, 0.005, 0.0001],
        )
        self.geom_labels[name] = label
        self.geom_layers[name] = z_mm

    def _owner(self, part: str) -> str | None:
        """The moving body whose own avoid regions hold part: the one body its joints are on
        (besides the ground), as synthesis holds a link's bars; None for a part that joins
        two bodies."""
        body_of = {
            joint: body for body, link in self.linkage.body_links().items() for joint in link.joints
        }
        connector = next((c for c in self.stack.components if c.name == part), None)
        if connector is not None:  # printed with its body: that body's own
            return connector.body
        if part == HUB:  # the crank's
            part = self.linkage.crank_link.name
        if part == "slider":
            assert self.linkage.slider is not None
            joints: tuple[str, ...] = (self.linkage.slider.joint,)
        else:
            joints = next(link.joints for link in self.linkage.links if link.name == part)
        on = {body_of[j] for j in joints if j in body_of}
        return on.pop() if len(on) == 1 else None

    def _add_prisms(
        self,
        body: mujoco.MjsBody,
        part: str,
        prefix: str,
        label: str,
        pieces: list[FloatArray],
        z_mm: tuple[float, float],
        rgba: tuple[float, float, float, float],
        group: str,
    ) -> None:
        """One convex mesh geom per piece (world-frame outlines in mm at the first pose)."""
        origin = self.origin_mm[part]
        for k, piece in enumerate(pieces):
            name = f"{prefix}#{k}"
            vertices, faces = prism(mm_to_m(piece - origin), mm_to_m(z_mm[0]), mm_to_m(z_mm[1]))
            self.meshes[name] = (vertices, faces)
            self.spec.add_mesh(
                name=name,
                uservert=vertices.reshape(-1).tolist(),
                userface=faces.reshape(-1).tolist(),
            )
            body.add_geom(
                name=name,
                type=_MESH,
                meshname=name,
                density=PLA_DENSITY_KG_M3,
                rgba=list(rgba),
                group=_GROUPS[group],
                friction=[0.3, 0.005, 0.0001],
            )
            self.geom_labels[name] = label
            self.geom_layers[name] = z_mm

    def _add_pins(self, members: dict[str, tuple[str, ...]]) -> None:
        """A site per (pin, part), to measure the pin from each side."""
        for pin, parts in members.items():
            xy = self._xy(pin)
            for part in parts:
                if part == WORLD:
                    continue
                rel = mm_to_m(xy - self.origin_mm[part])
                name = f"{pin}@{part}"
                self.bodies[part].add_site(
                    name=name,
                    pos=[float(rel[0]), float(rel[1]), 0.0],
                    group=_GROUPS["site"],
                    size=[mm_to_m(self.params.pin_radius_mm), 0.0, 0.0],
                )
                self.sites[(pin, part)] = name
            if WORLD in parts:
                self.spec.worldbody.add_site(
                    name=f"{pin}@{WORLD}",
                    pos=[float(mm_to_m(xy[0])), float(mm_to_m(xy[1])), 0.0],
                    group=_GROUPS["site"],
                )
                self.sites[(pin, WORLD)] = f"{pin}@{WORLD}"

    def _add_loop(self, loop: LoopClosure) -> None:
        anchor = mm_to_m(self._xy(loop.joint) - self.origin_mm[loop.body1])
        data = np.zeros(12)
        data[0:2] = anchor
        self.spec.add_equality(
            name=f"loop:{loop.joint}",
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            name1=loop.body1,
            name2=loop.body2,
            data=data.tolist(),
            solref=[LOOP_SOLREF_STEPS * self.options.step_s(), 1.0],
            solimp=list(LOOP_SOLIMP),
        )

    def _add_payloads(self) -> None:
        carried = self.linkage.body_links()
        for name, grams in self.options.payloads_g.items():
            if name in carried:
                part = carried[name].name
                moving = self.design.moving_body(name)
                centre = np.mean(moving.poses[0].apply(moving.polygon), axis=0)
                z = 0.5 * self.params.body_height_mm
            elif (
                name in self.bodies and name != WORLD and not name.startswith(("fixed:", "avoid:"))
            ):
                part = name
                centre = self.origin_mm[part]
                plate = f"link:{part}"
                z = (
                    self.stack.z_mm(plate)[1]
                    if plate in self.stack.levels
                    else self.params.body_height_mm
                )
            else:
                allowed = ", ".join([*carried, *(link.name for link in self.linkage.links)])
                raise InputError(
                    "--payload", None, f"no moving body or link {name!r}; allowed: {allowed}"
                )
            if not grams > 0 or not math.isfinite(grams):
                raise InputError("--payload", None, f"{name}: grams must be positive, got {grams}")
            rel = mm_to_m(centre - self.origin_mm[part])
            radius = mm_to_m(4.0)
            self.bodies[part].add_geom(
                name=f"payload:{name}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[radius, 0.0, 0.0],
                pos=[float(rel[0]), float(rel[1]), mm_to_m(z)],
                mass=grams * 1e-3,
                contype=0,
                conaffinity=0,
                rgba=[0.1, 0.1, 0.1, 1.0],
                group=_GROUPS["pin"],
            )

    def _add_servo(self, tree: list[TreeJoint]) -> str:
        crank = self.linkage.crank_link.name
        joint = next(tj for tj in tree if tj.child == crank and tj.parent == WORLD)
        if joint.pin != self.linkage.crank.ground:
            raise InputError("linkage", "crank", "the crank link must turn about crank.ground")
        servo = self.options.servo
        self.spec.joint(joint.name).armature = servo.rotor_inertia_kg_m2
        act = self.spec.add_actuator(
            name="servo", target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        act.set_to_position(kp=servo.kp_nm_per_rad, kv=servo.kv_nm_s_per_rad(0.0))
        # The motor can give no more than its stall torque, whatever the position error.
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-servo.stall_torque_nm, servo.stall_torque_nm]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        return joint.name

    # Export ---------------------------------------------------------------------


def save_model(built: BuiltModel, out: Path) -> Path:
    """Write ``out/model.xml`` with its meshes as STL files in ``out/meshes/``.

    The saved model loads by itself (``python -m mujoco.viewer --mjcf out/model.xml``).
    """
    out = Path(out)
    mesh_dir = out / "meshes"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    spec = built.spec.copy()
    used: set[str] = set()
    for name, (vertices, faces) in built.meshes.items():
        # A mesh is named after a body or a link, which the design names: its file name
        # keeps only a safe set of characters (no "/" or "..": it stays in meshes/), and a
        # number makes it unique.
        stem = re.sub(r"[^A-Za-z0-9_-]", "_", name)[:80] or "mesh"
        file, n = f"{stem}.stl", 1
        while file in used:
            n += 1
            file = f"{stem}_{n}.stl"
        used.add(file)
        trimesh.Trimesh(vertices, faces, process=False).export(mesh_dir / file)
        mesh = spec.mesh(name)
        mesh.uservert = []
        mesh.userface = []
        mesh.file = file
    # Relative, so the folder can move: MJCF resolves meshdir against the XML's folder.
    spec.meshdir = "meshes"
    spec.modelfiledir = str(out)
    xml = spec.to_xml()
    path = out / "model.xml"
    path.write_text(xml, encoding="utf-8")
    return path


def _rectangle(centre: FloatArray, u: FloatArray, length: float, width: float) -> FloatArray:
    n = np.array([-u[1], u[0]])
    return np.array(
        [
            centre + sx * 0.5 * length * u + sy * 0.5 * width * n
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
    )


def _find(group: dict[str, str], part: str) -> str:
    """The representative of ``part``'s group in a union-find forest."""
    while group[part] != part:
        part = group[part]
    return part


def _colour(index: int, alpha: float) -> tuple[float, float, float, float]:
    palette = [
        (0.16, 0.44, 0.71), (0.85, 0.37, 0.01), (0.46, 0.44, 0.70), (0.11, 0.62, 0.47),
        (0.90, 0.67, 0.01), (0.40, 0.65, 0.12), (0.65, 0.46, 0.11), (0.91, 0.16, 0.54),
    ]  # fmt: skip
    r, g, b = palette[index % len(palette)]
    return r, g, b, alpha


def _body_colour(index: int) -> tuple[float, float, float, float]:
    palette = [(0.30, 0.69, 0.29), (0.60, 0.31, 0.64), (0.89, 0.10, 0.11), (0.22, 0.49, 0.72)]
    r, g, b = palette[index % len(palette)]
    return r, g, b, 0.85
