"""Depth ordering of links and joint connectors (the multi-pose paper, Sec. 7.1-7.2).

Attaches every joint to its body with a connector, sweeps the motion in 2D to record
which parts pass over which, turns that into the ordering constraints of Eq. 16-19 and
solves them as a small integer program with SCIP (fewest layers, then shortest pins).
numpy, shapely and pyscipopt, with the footprints' gaps from a compiled kernel
(`synthesis.synth.geom.footprint_gaps`): `is_layerable` is usable by synthesis as a hard
constraint.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import nearest_points

from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import AssemblyError, LinkageError, NoSolutionError
from linkwright.synthesis.geometry import FloatArray, transform_points
from linkwright.synthesis.hold import linkage_end_margin_deg
from linkwright.synthesis.kinematics import compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.synth.geom import footprint_gaps

if TYPE_CHECKING:
    from pyscipopt import Model

ComponentKind = Literal["link", "connector", "guide", "ground"]

# Sweep resolution bounds: enough samples that no joint moves more than
# `LayeringSettings.max_step_mm` between two, but never an unbounded batch.
_MIN_SAMPLES = 90
_MAX_SAMPLES = 4000


@dataclass(frozen=True, slots=True)
class LayeringSettings:
    """The 2D footprints the sweep uses, in mm; fabrication builds its solids to match.

    link_width_mm: links and connector arms are capsules this wide along their joints.
    joint_radius_mm: keep-out of a pin with its spacers and snap cap.
    connector_inset_mm: the paper's epsilon: attachment points lie this far inside the body.
    hub_radius_mm: the servo-horn hub on the crank's ground pin (0: no hub); everything
        that passes under it must sit below the crank.
    cap_radius_mm: a snap cap's catch, on the top face of its pin's top plate.
    guide_width_mm, carriage_length_mm, carriage_width_mm: the slider guide plate, and the
        carriage in it (its widest part, the flange over the slot).
    margin_mm: footprints closer than this count as overlapping (printing tolerance).
    max_step_mm: sweep resolution, the largest joint travel between two samples.
    merge_tol_mm: ground joints closer than this share one pin.
    """

    link_width_mm: float = 10.0
    joint_radius_mm: float = 5.0
    connector_inset_mm: float = 5.0
    hub_radius_mm: float = 0.0
    cap_radius_mm: float = 2.6
    guide_width_mm: float = 18.0
    carriage_length_mm: float = 14.0
    carriage_width_mm: float = 12.6
    margin_mm: float = 0.4
    max_step_mm: float = 0.5
    merge_tol_mm: float = 0.01

    def __post_init__(self) -> None:
        for name in ("link_width_mm", "joint_radius_mm", "max_step_mm"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "connector_inset_mm",
            "hub_radius_mm",
            "cap_radius_mm",
            "margin_mm",
            "merge_tol_mm",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True)
class Segment:
    """A thick segment (capsule): points within ``radius_mm`` of the segment a-b (mm)."""

    a: FloatArray  # (2,)
    b: FloatArray  # (2,)
    radius_mm: float


@dataclass(frozen=True)
class Component:
    """One plate of the stack: a link, a joint connector, the slider guide or a ground frame.

    frame: the link of the linkage it moves with (``None``: the ground).
    body: the body it is fused to (connectors, the guide), or ``None``.
    pins: the pins that pass through it (or rise from it).
    segments: its footprint at the first pose, world frame.
    attachment: ``(2,)`` world point where a connector (or the guide) meets its body at the
        first pose: a column stands there from the body up to the plate.
    stroke_mm: for the guide, the range of s (mm along the slider direction from its origin)
        that the slider joint covers in the sweep.
    """

    name: str
    kind: ComponentKind
    frame: str | None
    body: str | None
    pins: tuple[str, ...]
    segments: tuple[Segment, ...]
    attachment: FloatArray | None = None
    stroke_mm: tuple[float, float] | None = None  # the guide: range of s along the slider line

    def fused_with(self, other: Component) -> bool:
        """Plates fused to the same body are one rigid part: they never collide."""
        return self.body is not None and self.body == other.body


@dataclass(frozen=True)
class Pin:
    """A revolute pin: the joints it realises (merged ground joints share one) and its plates."""

    name: str
    joints: tuple[str, ...]
    components: tuple[str, ...]
    ground: bool


@dataclass(frozen=True, slots=True)
class Below:
    """Eq. 16: ``z(lower) < z(upper)``."""

    lower: str
    upper: str
    reason: str

    @property
    def parts(self) -> tuple[str, ...]:
        return (self.lower, self.upper)

    def holds(self, z: Mapping[str, int]) -> bool:
        return z[self.lower] < z[self.upper]

    def __str__(self) -> str:
        return f"{self.lower} below {self.upper} ({self.reason})"


@dataclass(frozen=True, slots=True)
class Differ:
    """Eq. 18-19: ``z(a) != z(b)``."""

    a: str
    b: str
    reason: str

    @property
    def parts(self) -> tuple[str, ...]:
        return (self.a, self.b)

    def holds(self, z: Mapping[str, int]) -> bool:
        return z[self.a] != z[self.b]

    def __str__(self) -> str:
        return f"{self.a} and {self.b} on different layers ({self.reason})"


@dataclass(frozen=True, slots=True)
class Outside:
    """Eq. 17: ``part`` passes over pin ``pin``, so it lies below or above all of ``group``."""

    part: str
    group: tuple[str, ...]
    pin: str
    reason: str
    # A plate fused to the pin's anchor (one body) may also share the anchor's layer: the
    # two merge into one plate, and the pin rises from its top.
    level_with: str | None = None

    @property
    def parts(self) -> tuple[str, ...]:
        return (self.part, *self.group)

    def holds(self, z: Mapping[str, int]) -> bool:
        levels = [z[g] for g in self.group]
        if self.level_with is not None and z[self.part] <= z[self.level_with]:
            return z[self.level_with] == min(levels)
        return z[self.part] < min(levels) or z[self.part] > max(levels)

    def __str__(self) -> str:
        return f"{self.part} below or above all of {', '.join(self.group)} ({self.reason})"


Constraint = Below | Differ | Outside


@dataclass(frozen=True)
class LayeringProblem:
    """The components, pins and ordering constraints of one linkage, from its 2D sweep.

    crank_deg: ``(A,)`` the sampled crank angles; sweep_time_s: how long the sweep took.
    """

    components: tuple[Component, ...]
    pins: tuple[Pin, ...]
    constraints: tuple[Constraint, ...]
    crank_deg: FloatArray = field(default_factory=lambda: np.zeros(0))
    sweep_time_s: float = 0.0
    settings: LayeringSettings | None = None  # the footprints it was swept with
    # What the sweep measured, for a sweep of the same linkage with other settings
    # (`layering_problem`'s ``like``); None for a problem not swept here.
    sweep: _Sweep | None = field(default=None, compare=False, repr=False)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.components)

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(f"no component {name!r}; components are {', '.join(self.names)}")

    def pin(self, name: str) -> Pin:
        for p in self.pins:
            if p.name == name:
                return p
        raise KeyError(f"no pin {name!r}")

    def pin_of_joint(self, joint: str) -> Pin:
        for p in self.pins:
            if joint in p.joints:
                return p
        raise KeyError(f"no pin carries joint {joint!r}")


@dataclass(frozen=True)
class Layering:
    """A solved depth ordering: ``levels[name]`` is 1 (next to the bodies) .. ``n_layers``."""

    levels: Mapping[str, int]
    n_layers: int
    pin_span_levels: int  # sum over pins of (highest - lowest level), the pin-length objective
    solve_time_s: float


class NoLayeringError(NoSolutionError):
    """No depth ordering satisfies the constraints; ``conflicts`` is a minimal infeasible set."""

    def __init__(self, conflicts: Sequence[Constraint], hint: str = "") -> None:
        self.conflicts = tuple(conflicts)
        parts = sorted({p for c in self.conflicts for p in c.parts})
        self.parts = tuple(parts)
        listed = "; ".join(str(c) for c in self.conflicts)
        super().__init__(
            f"no collision-free depth ordering: {', '.join(parts)} conflict: {listed}"
            + (f" ({hint})" if hint else "")
        )


# Connectors (Sec. 7.1) ------------------------------------------------------------


def connector_attachment(polygon: FloatArray, joint_xy: FloatArray, inset_mm: float) -> FloatArray:
    """The closest point to ``joint_xy`` that lies ``inset_mm`` inside ``polygon`` (both mm).

    A joint already that deep inside the body is its own attachment point. When the body is
    too thin for the inset, the inset shrinks to a quarter of the body's smaller side.
    """
    shape = Polygon(np.asarray(polygon, dtype=np.float64))
    if not shape.is_valid:
        shape = shape.buffer(0)
    inner = shape.buffer(-inset_mm) if inset_mm > 0 else shape
    if inner.is_empty:
        x0, y0, x1, y1 = shape.bounds
        inner = shape.buffer(-0.25 * min(x1 - x0, y1 - y0))
    if inner.is_empty:  # a sliver: its centroid is the only sensible anchor
        return np.asarray(shape.centroid.coords[0], dtype=np.float64)
    point = Point(float(joint_xy[0]), float(joint_xy[1]))
    if inner.covers(point):
        return np.asarray(joint_xy, dtype=np.float64).copy()
    nearest = nearest_points(inner, point)[0]
    return np.asarray(nearest.coords[0], dtype=np.float64)


def _distance_to_polygon(polygon: FloatArray, xy: FloatArray) -> float:
    return float(Polygon(polygon).distance(Point(float(xy[0]), float(xy[1]))))


# Building the problem ----------------------------------------------------------------


def layering_problem(
    design: Design,
    linkage: Linkage,
    settings: LayeringSettings | None = None,
    like: LayeringProblem | None = None,
) -> LayeringProblem:
    """Components, pins and the Eq. 16-19 constraints of ``linkage``, from a 2D sweep.

    The crank turns from the first to the last pose angle, and past both as far as the
    search's collision sweep checks the motion (`synthesis.hold.linkage_end_margin_deg`: the
    servo's overshoot, or its sag under the load where farther), where verify's physics turns
    it too, so that two plates that meet only there are not put on one layer (where the
    linkage stops assembling first, as far as it assembles). Recorded, as in the paper: a
    plate over the attachment point of a connector (Eq. 16), a plate over a pin it is not
    on (Eq. 17), plates that share a pin (Eq. 18-19); also two plates that overlap at any
    sampled angle (the paper's "links that cross at the first pose", at every pose: two
    plates on one layer that overlap collide), and the design rule of our pins: a pin
    rises from its connector, so the connector is the lowest plate on it.

    like: a problem of this linkage swept with other settings (the servo hub's, say): its
    sampled motion is taken when it is this very linkage with the same `max_step_mm`, and
    so is every test whose two footprints are the same bit for bit (what the hub leaves
    alone), instead of being measured again: the same problem as without it.
    """
    settings = settings or LayeringSettings()
    start = time.perf_counter()
    before = like.sweep if like is not None else None
    if (
        before is not None
        and before.linkage is linkage
        and before.max_step_mm == settings.max_step_mm
    ):
        crank_deg, joints = before.crank_deg, before.joints
    else:
        past = assembled_past_deg(linkage, linkage_end_margin_deg(design, linkage))
        crank_deg, joints = _sample(linkage, settings, past)
    components, pins = _components(design, linkage, joints, settings)
    world = _world(linkage, components, pins, joints)
    sweep = _Sweep(linkage, settings.max_step_mm, crank_deg, joints, settings.margin_mm, before)
    constraints = _constraints(linkage, components, pins, crank_deg, world, settings, sweep)
    sweep.done()
    return LayeringProblem(
        components, pins, constraints, crank_deg, time.perf_counter() - start, settings, sweep
    )


def _pins(linkage: Linkage, tol_mm: float) -> list[tuple[str, tuple[str, ...], bool]]:
    """Group joints into pins: joints that coincide (within ``tol_mm``) and stay together
    (both on the ground, or on one rigid link) share one pin."""
    rigid = [set(link.joints) for link in linkage.links]
    groups: list[list[str]] = []
    for joint in linkage.joints:
        for group in groups:
            first = linkage.joints[linkage.joint_index(group[0])]
            together = (joint.ground and first.ground) or any(
                {joint.name, first.name} <= members for members in rigid
            )
            if together and np.hypot(*(joint.xy - first.xy)) <= tol_mm:
                group.append(joint.name)
                break
        else:
            groups.append([joint.name])
    out = []
    for group in groups:
        ground = linkage.joints[linkage.joint_index(group[0])].ground
        out.append(("+".join(group), tuple(group), ground))
    return out


def close_pins(linkage: Linkage, distance_mm: float, tol_mm: float = 0.01) -> list[str]:
    """Pairs of pins closer than ``distance_mm`` at the first pose: their eyes overlap."""
    pins = _pins(linkage, tol_mm)
    xy = {j.name: j.xy for j in linkage.joints}
    out = []
    for (a, ja, _), (b, jb, _) in itertools.combinations(pins, 2):
        d = float(np.hypot(*(xy[ja[0]] - xy[jb[0]])))
        if d < distance_mm:
            out.append(f"pins {a} and {b} are {d:.2f} mm apart")
    return out


def merged_joint_warnings(linkage: Linkage, tol_mm: float) -> tuple[str, ...]:
    """Links whose joints all fall on one pin: the print cannot hold their orientation."""
    pins = _pins(linkage, tol_mm)
    pin_of = {j: name for name, joints, _ in pins for j in joints}
    out = []
    for link in linkage.links:
        if len({pin_of[j] for j in link.joints}) == 1:
            out.append(
                f"link {link.name}: joints {', '.join(link.joints)} coincide (within "
                f"{tol_mm:g} mm), so one pin carries it and nothing holds its orientation"
            )
    return tuple(out)


def _capsules(points: Sequence[FloatArray], radius: float) -> tuple[Segment, ...]:
    """A plate joining ``points``: the capsules between every pair (one disc for one point)."""
    if len(points) == 1:
        return (Segment(points[0], points[0], radius),)
    return tuple(Segment(a, b, radius) for a, b in itertools.combinations(points, 2))


def _components(
    design: Design, linkage: Linkage, joints: FloatArray, settings: LayeringSettings
) -> tuple[tuple[Component, ...], tuple[Pin, ...]]:
    """The plates and pins; ``joints`` ``(A, J, 2)`` (the sweep) sizes the slider guide."""
    half = 0.5 * settings.link_width_mm
    pin_groups = _pins(linkage, settings.merge_tol_mm)
    pin_of = {j: name for name, joints, _ in pin_groups for j in joints}
    xy = {j.name: j.xy for j in linkage.joints}
    members: dict[str, list[str]] = {name: [] for name, _, _ in pin_groups}
    components: list[Component] = []
    body_link = linkage.body_links()
    crank = linkage.crank_link

    def add(component: Component) -> None:
        components.append(component)
        for p in component.pins:
            members[p].append(component.name)

    for link in linkage.links:
        if link.body is not None:
            continue
        link_pins = tuple(dict.fromkeys(pin_of[j] for j in link.joints))
        segments = _capsules([xy[j] for j in link.joints], half)
        if link is crank and settings.hub_radius_mm > 0:  # the servo hub widens the crank's root
            hub = xy[linkage.crank.ground]
            segments = (*segments, Segment(hub, hub, settings.hub_radius_mm))
        add(Component(f"link:{link.name}", "link", link.name, None, link_pins, segments))

    fixed = {b.name: b.polygon for b in design.fixed_bodies}
    ground_pins = [(name, joints) for name, joints, ground in pin_groups if ground]
    if not fixed:
        # Nothing to attach ground pins to: a frame plate joins them, for the user to mount.
        points = [xy[joints[0]] for _, joints in ground_pins]
        add(
            Component(
                "ground",
                "ground",
                None,
                None,
                tuple(n for n, _ in ground_pins),
                _capsules(points, half),
            )
        )
    else:
        for name, members_of_pin in ground_pins:
            at = xy[members_of_pin[0]]
            body = min(fixed, key=lambda b: _distance_to_polygon(fixed[b], at))
            attach = connector_attachment(fixed[body], at, settings.connector_inset_mm)
            add(
                Component(
                    f"connector:{body}@{name}",
                    "connector",
                    None,
                    body,
                    (name,),
                    (Segment(attach, at, half),),
                    attach,
                )
            )

    for body_name, link in body_link.items():
        moving = design.moving_body(body_name)
        polygon = moving.poses[0].apply(moving.polygon)
        for name in dict.fromkeys(pin_of[j] for j in link.joints):
            j = name.split("+")[0]
            attach = connector_attachment(polygon, xy[j], settings.connector_inset_mm)
            add(
                Component(
                    f"connector:{body_name}@{name}",
                    "connector",
                    link.name,
                    body_name,
                    (name,),
                    (Segment(attach, xy[j], half),),
                    attach,
                )
            )

    if linkage.slider is not None:
        if not fixed:
            raise LinkageError(
                "design", "fixed_bodies", "a slider guide needs a fixed body to be mounted on"
            )
        add(_guide(fixed, linkage, pin_of[linkage.slider.joint], joints, settings))

    pins = tuple(
        Pin(name, joints, tuple(members[name]), ground) for name, joints, ground in pin_groups
    )
    for pin in pins:
        if not pin.components:
            raise LinkageError("linkage", f"joints.{pin.joints[0]}", "joint belongs to no plate")
    return tuple(components), pins


def _guide(
    fixed: Mapping[str, FloatArray],
    linkage: Linkage,
    pin: str,
    joints: FloatArray,
    settings: LayeringSettings,
) -> Component:
    """The slider guide: a slotted plate along the line, on an arm from the nearest fixed body."""
    slider = linkage.slider
    assert slider is not None
    u = slider.direction
    s = (joints[:, linkage.joint_index(slider.joint)] - slider.origin) @ u
    lo, hi = float(np.min(s)), float(np.max(s))
    reach = 0.5 * settings.carriage_length_mm + 0.5 * settings.link_width_mm
    a, b = slider.origin + (lo - reach) * u, slider.origin + (hi + reach) * u
    axis = LineString([a, b])
    body = min(fixed, key=lambda name: Polygon(fixed[name]).distance(axis))
    inner = Polygon(fixed[body]).buffer(-settings.connector_inset_mm)
    if inner.is_empty:
        inner = Polygon(fixed[body])
    attach_pt, foot_pt = nearest_points(inner, axis)
    attach = np.asarray(attach_pt.coords[0], dtype=np.float64)
    foot = np.asarray(foot_pt.coords[0], dtype=np.float64)
    segments = (
        Segment(a, b, 0.5 * settings.guide_width_mm),
        Segment(attach, foot, 0.5 * settings.link_width_mm),
    )
    return Component("guide", "guide", None, body, (pin,), segments, attach, (lo, hi))


def _frame_motion(linkage: Linkage, joints: FloatArray, link_name: str) -> FloatArray:
    """``(A, 3)`` rigid motions (tx, ty, dtheta) of a link relative to the first pose.

    Uses the link's first two joints, as `kinematics.body_poses` does for bodies, so the
    plates move exactly as the bodies they are fused to.
    """
    link = next(lk for lk in linkage.links if lk.name == link_name)
    i0, i1 = linkage.joint_index(link.joints[0]), linkage.joint_index(link.joints[1])
    xy0 = linkage.xy
    v0 = xy0[i1] - xy0[i0]
    v = joints[:, i1] - joints[:, i0]
    delta = np.arctan2(v[:, 1], v[:, 0]) - math.atan2(v0[1], v0[0])
    c, s = np.cos(delta), np.sin(delta)
    tx = joints[:, i0, 0] - (c * xy0[i0, 0] - s * xy0[i0, 1])
    ty = joints[:, i0, 1] - (s * xy0[i0, 0] + c * xy0[i0, 1])
    return np.stack([tx, ty, delta], axis=-1)


def frame_motions(
    linkage: Linkage, joints: FloatArray, components: Iterable[Component]
) -> dict[str | None, FloatArray]:
    """``(A, 3)`` motion of every component's frame (``None``, the ground, stays put)."""
    motions: dict[str | None, FloatArray] = {None: np.zeros((joints.shape[0], 3))}
    for c in components:
        if c.frame is not None and c.frame not in motions:
            motions[c.frame] = _frame_motion(linkage, joints, c.frame)
    return motions


def sweep_angles_deg(
    linkage: Linkage, n: int, past_deg: tuple[float, float] = (0.0, 0.0)
) -> FloatArray:
    """``(A,)`` crank angles (deg): ``n`` from the first to the last pose angle (a full turn
    without two), and, at the same spacing or finer, ``past_deg`` before the first and after
    the last, each end of them a sample. The pose angles are samples."""
    angles = linkage.pose_angles_deg
    first = float(angles[0]) if angles.size else linkage.first_crank_angle_deg
    last = float(angles[-1]) if angles.size > 1 else first + 360.0
    inner = np.linspace(first, last, n)
    step = abs(last - first) / max(n - 1, 1)
    sign = 1.0 if last >= first else -1.0

    def beyond(past: float) -> FloatArray:
        """``(m,)`` offsets from an end pose outward, the farthest ``past``, 0 excluded."""
        if past <= 0.0 or step <= 0.0:
            return np.zeros(0)
        m = math.ceil(past / step)
        return past * np.arange(1, m + 1) / m

    before, after = beyond(past_deg[0]), beyond(past_deg[1])
    return np.concatenate([first - sign * before[::-1], inner, last + sign * after])


def assembled_past_deg(linkage: Linkage, past_deg: float) -> tuple[float, float]:
    """How far past its first and its last pose angle [deg] ``linkage`` assembles, up to
    ``past_deg`` each (to a 64th of it): a linkage whose loop opens just past an end pose
    cannot turn there, in verify's physics or on the bench."""
    angles = linkage.pose_angles_deg
    if past_deg <= 0.0 or angles.size < 2:
        return 0.0, 0.0
    sign = 1.0 if angles[-1] >= angles[0] else -1.0
    offsets = past_deg * np.arange(1, 65) / 64
    crank = np.concatenate([angles[0] - sign * offsets, angles[-1] + sign * offsets])
    plan = compile_plan(linkage)
    valid = solve(plan, linkage.xy, np.radians(crank), slider_direction(linkage)).valid[0]

    def reach(ok: NDArray[np.bool_]) -> float:
        """The farthest offset before the first one that does not assemble."""
        n = int(np.argmin(ok)) if not ok.all() else ok.size
        return float(offsets[n - 1]) if n else 0.0

    return reach(valid[:64]), reach(valid[64:])


def solve_joints(linkage: Linkage, crank_deg: FloatArray) -> FloatArray:
    """``(A, J, 2)`` joint positions (mm) at crank angles ``(A,)`` deg; `AssemblyError` if stuck."""
    plan = compile_plan(linkage)
    conf = solve(plan, linkage.xy, np.radians(crank_deg), slider_direction(linkage))
    if not np.all(conf.valid):
        bad = float(crank_deg[int(np.argmin(conf.valid[0]))])
        raise AssemblyError(f"the linkage does not assemble at crank angle {bad:.2f} deg")
    return conf.joints[0]


def _sample(
    linkage: Linkage, settings: LayeringSettings, past_deg: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """Crank angles fine enough that no joint moves more than ``max_step_mm`` between two,
    from ``past_deg`` before the first pose to as far after the last."""
    coarse = sweep_angles_deg(linkage, _MIN_SAMPLES)
    joints = solve_joints(linkage, coarse)
    step = np.hypot(*np.diff(joints, axis=0).transpose(2, 0, 1))  # (A-1, J)
    travel = float(np.max(step)) if step.size else 0.0
    n = math.ceil((_MIN_SAMPLES - 1) * travel / settings.max_step_mm) + 1
    n = int(np.clip(n, _MIN_SAMPLES, _MAX_SAMPLES))
    crank_deg = sweep_angles_deg(linkage, n, past_deg)
    return crank_deg, solve_joints(linkage, crank_deg)


@dataclass(frozen=True)
class _World:
    """The sweep in world coordinates at A samples.

    segments[name]: ``(A, S, 2, 2)`` endpoints and ``(S,)`` radii; attachments[name] and
    pins[name]: ``(A, 2)``.
    """

    segments: dict[str, tuple[FloatArray, FloatArray]]
    attachments: dict[str, FloatArray]
    pins: dict[str, FloatArray]


def _world(
    linkage: Linkage,
    components: tuple[Component, ...],
    pins: tuple[Pin, ...],
    joints: FloatArray,
) -> _World:
    n = joints.shape[0]
    motions = frame_motions(linkage, joints, components)
    world = _World({}, {}, {})
    for c in components:
        motion = motions[c.frame]
        ends = np.stack([np.stack([s.a, s.b]) for s in c.segments])  # (S, 2, 2)
        moved = transform_points(motion, ends.reshape(-1, 2))  # (A, 2S, 2)
        world.segments[c.name] = (
            moved.reshape(n, len(c.segments), 2, 2),
            np.array([s.radius_mm for s in c.segments]),
        )
        if c.attachment is not None:
            world.attachments[c.name] = transform_points(motion, c.attachment[None])[:, 0]
    for p in pins:
        world.pins[p.name] = joints[:, linkage.joint_index(p.joints[0])]
    return world


# 2D distances, batched over the sweep ------------------------------------------------------


def _clearance(
    seg_a: tuple[FloatArray, FloatArray], seg_b: tuple[FloatArray, FloatArray]
) -> FloatArray:
    """``(A,)`` gap between two footprints (negative: they overlap): the compiled
    `footprint_gaps`, called on contiguous copies (the layout its build was exported for)."""
    (ends_a, r_a), (ends_b, r_b) = seg_a, seg_b
    return footprint_gaps(
        *(np.ascontiguousarray(x, dtype=np.float64) for x in (ends_a, r_a, ends_b, r_b))
    )


def _near(
    seg_a: tuple[FloatArray, FloatArray],
    seg_b: tuple[FloatArray, FloatArray],
    margin: float,
    travel: FloatArray | None = None,
) -> NDArray[np.bool_]:
    """``(A,)``: at which samples two footprints come nearer than ``margin``, there or
    before the next sample.

    Between two samples the gap can dip below both ends of it (verify, which measures the
    continuous motion, then finds what the sweep missed). It changes no faster than the
    footprints move, so it can dip below ``margin`` only where the mean of the two sampled
    gaps less half their relative travel is below it; there, the gap is measured again at
    a quarter, half and three quarters of the way, the footprints' ends interpolated (a
    joint moves at most `LayeringSettings.max_step_mm` between samples, so the arc and the
    chord differ by micrometres). travel: ``(A - 1,)`` the two footprints' `_travel`
    summed, if the caller has it."""
    gap = _clearance(seg_a, seg_b)
    hits = gap < margin
    if gap.shape[0] < 2:
        return hits
    (ends_a, r_a), (ends_b, r_b) = seg_a, seg_b
    if travel is None:
        travel = _travel(ends_a) + _travel(ends_b)
    maybe = np.flatnonzero(~hits[:-1] & ~hits[1:] & (0.5 * (gap[:-1] + gap[1:] - travel) < margin))
    for t in (0.25, 0.5, 0.75):
        if maybe.size == 0:
            break
        between = _clearance(
            (ends_a[maybe] + t * (ends_a[maybe + 1] - ends_a[maybe]), r_a),
            (ends_b[maybe] + t * (ends_b[maybe + 1] - ends_b[maybe]), r_b),
        )
        dipped = between < margin
        hits[maybe[dipped]] = True
        maybe = maybe[~dipped]
    return hits


def _travel(ends: FloatArray) -> FloatArray:
    """``(A - 1,)``: how far a footprint's segment ends move, at most, between samples."""
    step = np.linalg.norm(np.diff(ends, axis=0), axis=-1)
    return step.reshape(step.shape[0], -1).max(axis=1)


def _disc(centres: FloatArray, radius: float) -> tuple[FloatArray, FloatArray]:
    """A disc as a footprint: ``(A, 1, 2, 2)`` degenerate segment."""
    ends = np.repeat(centres[:, None, None, :], 2, axis=2)
    return ends, np.array([radius])


class _Sweep:
    """What one sweep measured: its sampled motion, and the verdict of each test of two
    footprints (`_near`), by the footprints' names (a component's, ``column:`` and ``pin:``
    discs, the ``carriage``, the ``hub`` and its ``cap:`` discs), with the footprints.

    Each footprint's travel between samples is reckoned once, not once per test. With
    ``before``, another sweep at the same margin, a test whose two footprints are there too,
    the same bit for bit, takes its verdict from it: `_near` is a function of the
    footprints and the margin alone, so the verdict is the one it would measure.
    """

    def __init__(
        self,
        linkage: Linkage,
        max_step_mm: float,
        crank_deg: FloatArray,
        joints: FloatArray,
        margin_mm: float,
        before: _Sweep | None,
    ) -> None:
        self.linkage = linkage
        self.max_step_mm = max_step_mm
        self.crank_deg = crank_deg
        self.joints = joints  # (A, J, 2)
        self.margin_mm = margin_mm
        self.footprints: dict[str, tuple[FloatArray, FloatArray]] = {}
        self.hits: dict[tuple[str, str], NDArray[np.bool_]] = {}
        self._travel: dict[str, FloatArray] = {}
        self._before = before if before is not None and before.margin_mm == margin_mm else None
        self._same: dict[str, bool] = {}

    def near(
        self,
        key_a: str,
        seg_a: tuple[FloatArray, FloatArray],
        key_b: str,
        seg_b: tuple[FloatArray, FloatArray],
    ) -> NDArray[np.bool_]:
        """`_near` of footprints ``key_a`` and ``key_b`` at the sweep's margin; a name
        stands for one footprint throughout a sweep."""
        for key, seg in ((key_a, seg_a), (key_b, seg_b)):
            if key not in self.footprints:
                self.footprints[key] = seg
                self._travel[key] = _travel(seg[0]) if seg[0].shape[0] >= 2 else np.zeros(0)
        before = self._before
        if before is not None and self._unchanged(key_a) and self._unchanged(key_b):
            known = before.hits.get((key_a, key_b))
            if known is not None:
                self.hits[key_a, key_b] = known
                return known
        travel = self._travel[key_a] + self._travel[key_b]
        hits = _near(seg_a, seg_b, self.margin_mm, travel)
        self.hits[key_a, key_b] = hits
        return hits

    def _unchanged(self, key: str) -> bool:
        """Whether footprint ``key`` is the earlier sweep's, bit for bit."""
        if key not in self._same:
            assert self._before is not None
            old = self._before.footprints.get(key)
            ends, radii = self.footprints[key]
            self._same[key] = (
                old is not None and np.array_equal(old[0], ends) and np.array_equal(old[1], radii)
            )
        return self._same[key]

    def done(self) -> None:
        """The constraints are made: let go of the earlier sweep."""
        self._before = None
        self._same = {}


# Constraints -----------------------------------------------------------------------------


def _constraints(
    linkage: Linkage,
    components: tuple[Component, ...],
    pins: tuple[Pin, ...],
    crank_deg: FloatArray,
    world: _World,
    settings: LayeringSettings,
    sweep: _Sweep,
) -> tuple[Constraint, ...]:
    below: dict[tuple[str, str], Below] = {}
    differ: dict[frozenset[str], Differ] = {}
    outside: list[Outside] = []
    column = 0.5 * settings.link_width_mm

    def when(hits: NDArray[np.bool_]) -> str:
        return _when(hits, crank_deg, linkage)

    # A pin rises from its connector (the anchor), so the connector is lowest on it.
    for pin in pins:
        anchors = [n for n in pin.components if n.startswith("connector:")]
        for anchor in anchors:
            for name in pin.components:
                if name != anchor:
                    below.setdefault(
                        (anchor, name), Below(anchor, name, f"pin {pin.name} rises from it")
                    )
        for a, b in itertools.combinations(pin.components, 2):
            differ.setdefault(frozenset((a, b)), Differ(a, b, f"share pin {pin.name}"))

    by_name = {c.name: c for c in components}
    for ca, cb in itertools.combinations(components, 2):
        if ca.fused_with(cb):
            continue
        hits = sweep.near(ca.name, world.segments[ca.name], cb.name, world.segments[cb.name])
        if np.any(hits):
            differ.setdefault(frozenset((ca.name, cb.name)), Differ(ca.name, cb.name, when(hits)))

    # Eq. 16: a plate over a connector's attachment column sits above that connector.
    for c in components:
        if c.attachment is None:
            continue
        column_fp = _disc(world.attachments[c.name], column)
        for other in components:
            if other.name == c.name or other.fused_with(c):
                continue
            hits = sweep.near(other.name, world.segments[other.name], f"column:{c.name}", column_fp)
            if np.any(hits):
                below.setdefault(
                    (c.name, other.name),
                    Below(c.name, other.name, f"passes over its attachment, {when(hits)}"),
                )

    # The carriage slides in the guide's slot, over the columns of the body the guide is
    # fused to: the guide (with it) sits above a connector whose column it passes over.
    guide = by_name.get("guide")
    if guide is not None and linkage.slider is not None:
        carriage = _carriage_footprint(linkage, pins, world, settings)
        for c in components:
            if c.attachment is None or c.name == "guide" or not c.fused_with(guide):
                continue
            column_fp = _disc(world.attachments[c.name], column)
            hits = sweep.near("carriage", carriage, f"column:{c.name}", column_fp)
            if np.any(hits):
                below.setdefault(
                    (c.name, "guide"),
                    Below(c.name, "guide", f"the carriage passes over its column, {when(hits)}"),
                )

    # Eq. 17: a plate over a pin it is not on lies below or above the pin's whole stack.
    for pin in pins:
        pin_fp = _disc(world.pins[pin.name], settings.joint_radius_mm)
        for other in components:
            if other.name in pin.components:
                continue
            hits = sweep.near(other.name, world.segments[other.name], f"pin:{pin.name}", pin_fp)
            if np.any(hits):
                sibling = next((g for g in pin.components if by_name[g].fused_with(other)), None)
                outside.append(
                    Outside(
                        other.name,
                        pin.components,
                        pin.name,
                        f"passes over pin {pin.name}, {when(hits)}",
                        sibling,
                    )
                )

    if settings.hub_radius_mm > 0:
        for con in _hub_constraints(linkage, components, pins, crank_deg, world, settings, sweep):
            below.setdefault((con.lower, con.upper), con)

    ordered = {frozenset(k) for k in below}
    kept = [d for key, d in differ.items() if key not in ordered]
    return (*below.values(), *kept, *outside)


def _hub_constraints(
    linkage: Linkage,
    components: tuple[Component, ...],
    pins: tuple[Pin, ...],
    crank_deg: FloatArray,
    world: _World,
    settings: LayeringSettings,
    sweep: _Sweep,
) -> list[Below]:
    """The servo hub stands on the crank over its ground pin: whatever passes under it lies
    below the crank. So the crank tops its other pins, whose snap caps stand on its top
    face; a cap in the hub (a short crank) asks the crank to lie below another plate on that
    pin, which, as near, passes under the hub: no ordering has room for the hub then, and
    `synthesis.stack.plan_stack` plans the stack without it, saying why."""
    margin = settings.margin_mm
    crank = f"link:{linkage.crank_link.name}"
    hub = world.pins[next(p.name for p in pins if linkage.crank.ground in p.joints)][:1]
    hub_fp = _disc(np.repeat(hub, len(crank_deg), axis=0), settings.hub_radius_mm)
    out = []
    for other in components:
        if other.name == crank:
            continue
        hits = sweep.near(other.name, world.segments[other.name], "hub", hub_fp)
        if np.any(hits):
            when = _when(hits, crank_deg, linkage)
            out.append(Below(other.name, crank, f"passes under the servo hub, {when}"))
    for pin in pins:
        if crank not in pin.components or linkage.crank.ground in pin.joints:
            continue
        at = world.pins[pin.name]
        if not np.any(
            sweep.near(f"cap:{pin.name}", _disc(at, settings.cap_radius_mm), "hub", hub_fp)
        ):
            continue
        from_hub = float(np.hypot(*(at[0] - hub[0])))
        clear = settings.hub_radius_mm + settings.cap_radius_mm + margin
        reason = (
            f"pin {pin.name}'s snap cap would stand in the servo hub: {from_hub:.2f} mm "
            f"from the crank's pivot, the hub needs {clear:.2f}"
        )
        out.extend(Below(crank, name, reason) for name in pin.components if name != crank)
    return out


def _when(hits: NDArray[np.bool_], crank_deg: FloatArray, linkage: Linkage) -> str:
    """Where a sweep's ``(A,)`` ``hits`` begin between the poses, for a constraint's reason,
    or, where they meet only past an end pose, how far past it."""
    angles = linkage.pose_angles_deg
    if angles.size < 2:
        inside = np.ones(crank_deg.shape, dtype=np.bool_)
    else:
        lo, hi = sorted((float(angles[0]), float(angles[-1])))
        inside = (crank_deg >= lo) & (crank_deg <= hi)
    between = hits & inside
    if np.any(between):
        first = int(np.argmax(between))
        if first == int(np.argmax(inside)):
            return "overlap at the first pose"
        return f"overlap at crank {crank_deg[first]:.1f} deg"
    # Only past an end pose: the nearest such sample to that pose.
    at = np.flatnonzero(hits)
    start, end = float(angles[0]), float(angles[-1])
    off_first, off_last = np.abs(crank_deg[at] - start), np.abs(crank_deg[at] - end)
    if off_first.min() <= off_last.min():
        i, pose, past = at[np.argmin(off_first)], "first", float(off_first.min())
    else:
        i, pose, past = at[np.argmin(off_last)], "last", float(off_last.min())
    return f"overlap at crank {crank_deg[i]:.1f} deg, {past:.2f} deg past the {pose} pose"


def _carriage_footprint(
    linkage: Linkage, pins: tuple[Pin, ...], world: _World, settings: LayeringSettings
) -> tuple[FloatArray, FloatArray]:
    """``(A, 1, 2, 2)``, ``(1,)``: the carriage over the sweep, a capsule along the guide
    around the slider's pin that covers its rectangle."""
    slider = linkage.slider
    assert slider is not None
    centre = world.pins[next(p.name for p in pins if slider.joint in p.joints)]
    along = 0.5 * settings.carriage_length_mm * slider.direction
    ends = np.stack([centre - along, centre + along], axis=1)[:, None]
    return ends, np.array([0.5 * settings.carriage_width_mm])


# Solving ---------------------------------------------------------------------------------


def _model(
    names: Sequence[str],
    constraints: Sequence[Constraint],
    pins: Sequence[Sequence[str]],
    optimize: bool,
    time_limit_s: float,
) -> tuple[Model, dict[str, object]]:
    """The integer program: z(c) in 1..n; big-M disjunctions with one binary each."""
    # SCIP is imported here, not with this module: a stage that reads a solved stack, and
    # a synth that finds no linkage, never load its 50 MB of libraries.
    from pyscipopt import Model, quicksum

    m = Model("layering")
    m.hideOutput()
    m.setParam("limits/time", time_limit_s)
    n = max(1, len(names))
    z = {c: m.addVar(f"z[{c}]", vtype="I", lb=1, ub=n) for c in names}
    for k, con in enumerate(constraints):
        if isinstance(con, Below):
            m.addCons(z[con.lower] + 1 <= z[con.upper])
        elif isinstance(con, Differ):
            y = m.addVar(f"d{k}", vtype="B")
            m.addCons(z[con.a] - z[con.b] >= 1 - n * y)
            m.addCons(z[con.b] - z[con.a] >= 1 - n * (1 - y))
        else:
            y = m.addVar(f"o{k}", vtype="B")  # 0: below the stack, 1: above it
            for g in con.group:
                if con.level_with is not None:
                    m.addCons(z[con.part] <= z[con.level_with] + n * y)
                    m.addCons(z[con.level_with] <= z[g] + n * y)
                else:
                    m.addCons(z[con.part] + 1 <= z[g] + n * y)
                m.addCons(z[con.part] >= z[g] + 1 - n * (1 - y))
    if optimize:
        top = m.addVar("layers", vtype="I", lb=1, ub=n)
        for c in names:
            m.addCons(top >= z[c])
        spans = []
        for k, group in enumerate(pins):
            if len(group) < 2:
                continue
            hi = m.addVar(f"hi{k}", vtype="I", lb=1, ub=n)
            lo = m.addVar(f"lo{k}", vtype="I", lb=1, ub=n)
            for g in group:
                m.addCons(hi >= z[g])
                m.addCons(lo <= z[g])
            spans.append(hi - lo)
        # Lexicographic: one layer more costs more than any possible sum of pin spans.
        weight = 1 + sum(len(g) for g in pins) * n
        m.setObjective(weight * top + quicksum(spans), "minimize")
    return m, dict(z)


def _feasible(names: Sequence[str], constraints: Sequence[Constraint], time_limit_s: float) -> bool:
    m, _ = _model(names, constraints, (), False, time_limit_s)
    m.setParam("limits/solutions", 1)
    m.optimize()
    return m.getNSols() > 0


def minimal_conflict(
    names: Sequence[str],
    constraints: Sequence[Constraint],
    time_limit_s: float = 10.0,
    fixed: Sequence[Constraint] = (),
) -> tuple[Constraint, ...]:
    """A minimal subset of ``constraints`` infeasible together with all of ``fixed`` (a
    deletion filter over ``constraints`` only; empty if feasible)."""
    if _feasible(names, [*fixed, *constraints], time_limit_s):
        return ()
    kept = list(constraints)
    i = 0
    while i < len(kept):
        trial = kept[:i] + kept[i + 1 :]
        if _feasible(names, [*fixed, *trial], time_limit_s):
            i += 1  # needed for the conflict
        else:
            kept = trial
    return tuple(kept)


def solve_layering(
    problem: LayeringProblem, time_limit_s: float = 10.0, explain: bool = True
) -> Layering:
    """The ordering with the fewest layers, then the least total pin span (levels 1..n).

    Raises `NoLayeringError` naming a minimal set of conflicting constraints and parts
    (none with ``explain`` False: the deletion filter is a dozen more solves).
    """
    start = time.perf_counter()
    names = problem.names
    m, z = _model(
        names, problem.constraints, [p.components for p in problem.pins], True, time_limit_s
    )
    m.optimize()
    if m.getNSols() == 0:
        if m.getStatus() == "infeasible":
            if not explain:
                raise NoLayeringError(())
            raise NoLayeringError(minimal_conflict(names, problem.constraints, time_limit_s))
        raise NoSolutionError(
            f"depth ordering: SCIP found no ordering within {time_limit_s:g} s "
            f"(status {m.getStatus()})"
        )
    raw = {c: round(m.getVal(z[c])) for c in names}  # type: ignore[call-overload]
    # Close gaps between used levels: every constraint compares levels, so order suffices.
    rank = {v: i + 1 for i, v in enumerate(sorted(set(raw.values())))}
    levels = {c: rank[v] for c, v in raw.items()}
    spans = sum(
        max(levels[g] for g in p.components) - min(levels[g] for g in p.components)
        for p in problem.pins
    )
    return Layering(levels, max(levels.values()), spans, time.perf_counter() - start)


def violations(constraints: Iterable[Constraint], levels: Mapping[str, int]) -> list[Constraint]:
    """The constraints that ``levels`` breaks (empty for a valid ordering)."""
    return [c for c in constraints if not c.holds(levels)]


def is_layerable(
    design: Design,
    linkage: Linkage,
    settings: LayeringSettings | None = None,
    time_limit_s: float = 2.0,
) -> bool:
    """Whether ``linkage`` has a collision-free depth ordering: a hard constraint for synthesis
    (`layerable_sweep`)."""
    return layerable_sweep(design, linkage, settings, time_limit_s) is not None


def layerable_sweep(
    design: Design,
    linkage: Linkage,
    settings: LayeringSettings | None = None,
    time_limit_s: float = 2.0,
) -> LayeringProblem | None:
    """``linkage``'s `layering_problem` if it has a depth ordering (SCIP's first solution,
    no optimum), else None, so that a caller that goes on to solve the ordering need not
    sweep again. A linkage that does not assemble over its sweep has none, nor one that
    cannot be built at all (a slider guide with no fixed body to carry it)."""
    try:
        problem = layering_problem(design, linkage, settings)
    except (AssemblyError, LinkageError):
        return None
    return problem if _feasible(problem.names, problem.constraints, time_limit_s) else None
