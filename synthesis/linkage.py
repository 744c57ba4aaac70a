"""The one model of a mechanism: joints, rigid links, an optional slider, a crank.

Every mechanism linkwright handles (4R four-bar, Watt-I six-bar, the K-body
chain of the multi-pose paper's Fig. 3, the RRRP slider-crank) is a `Linkage`;
this module reads, writes and validates it and builds the chain and the
slider-crank from joint coordinates at the first pose.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast, get_args

import numpy as np
from numpy.typing import ArrayLike

from linkwright.synthesis.errors import LinkageError
from linkwright.synthesis.fileio import read_json, write_json_atomic
from linkwright.synthesis.geometry import FloatArray, Pose

LINKAGE_FORMAT = "linkwright/linkage@1"
# The mechanism types of linkage.json: the K-body chain (4R four-bar, Watt-I, ...) and the
# RRRP slider-crank. One spelling for every stage: each has one module in synthesis/synth.
MechanismName = Literal["multibar", "slider_crank"]
MECHANISMS: tuple[MechanismName, ...] = get_args(MechanismName)

# A slider direction this short is degenerate: the kinematics divides by it.
_MIN_LENGTH_MM = 1e-6
# Two joints of one link closer than this cannot both be printed (each needs
# its own pin) and leave the link's rotation ill-defined: rejected.
MIN_JOINT_SPACING_MM = 1.0
# Bounds, so that one number cannot ask for unbounded work: crank angles within ten turns
# (a sweep of 1e6 deg ran verify for minutes), every number within a kilometre in mm.
MAX_CRANK_DEG = 3600.0
MAX_POSE_ANGLES = 100  # as many as a design may have poses
MAX_LINKAGE_NUMBER = 1e6
# The first entry of pose_angles_deg must be the crank angle of the joint
# coordinates (they are both "the first pose"); files carry about 6 digits.
_ANGLE_TOL_DEG = 1e-3


def _frozen(values: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    array = np.array(values, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"expected shape {shape}, got {array.shape}")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class Joint:
    """A revolute joint: its position ``xy`` (mm) at the first pose; ``ground`` if fixed."""

    name: str
    xy: FloatArray  # (2,) float64, mm
    ground: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "xy", _frozen(self.xy, (2,)))


@dataclass(frozen=True, slots=True)
class Link:
    """A rigid link: the distances between all its joints stay constant.

    ``body`` names the moving body of the design that this link carries, if any.
    """

    name: str
    joints: tuple[str, ...]
    body: str | None = None


@dataclass(frozen=True, slots=True)
class Slider:
    """A prismatic pair: ``joint`` slides on the ground line ``origin + s * direction``.

    ``stroke_mm`` is the range of ``s`` the motion uses (the guide's end points).
    """

    joint: str
    origin: FloatArray  # (2,) mm
    direction: FloatArray  # (2,) unit vector
    stroke_mm: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", _frozen(self.origin, (2,)))
        direction = np.asarray(self.direction, dtype=np.float64)
        norm = float(np.hypot(*direction)) if direction.shape == (2,) else 0.0
        if norm < _MIN_LENGTH_MM:
            raise ValueError(f"slider direction must be a non-zero 2-vector, got {direction}")
        object.__setattr__(self, "direction", _frozen(direction / norm, (2,)))


@dataclass(frozen=True, slots=True)
class Crank:
    """The input: the link from ground joint ``ground`` to moving joint ``tip`` turns."""

    ground: str
    tip: str


@dataclass(frozen=True)
class Linkage:
    """A one-degree-of-freedom linkage, with joint coordinates at the first pose.

    ``pose_angles_deg`` ``(N,)`` are the crank angles (atan2 of tip - ground,
    unwrapped) at which the N input poses are reached; ``achieved_poses`` maps a
    body name to where the body really is at those angles. Both may be empty for
    a linkage not yet matched to a design.
    """

    mechanism: MechanismName
    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    crank: Crank
    slider: Slider | None = None
    pose_angles_deg: FloatArray = field(default_factory=lambda: np.zeros(0))
    achieved_poses: Mapping[str, tuple[Pose, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        angles = np.array(self.pose_angles_deg, dtype=np.float64).reshape(-1)
        angles.setflags(write=False)
        object.__setattr__(self, "pose_angles_deg", angles)

    # Views of the graph -------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint_index(self, name: str) -> int:
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise KeyError(f"no joint {name!r}; joints are {', '.join(self.joint_names)}")

    @property
    def xy(self) -> FloatArray:
        """``(J, 2) float64``: joint positions at the first pose, in `joints` order."""
        return np.stack([j.xy for j in self.joints])

    @property
    def ground_joints(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints if j.ground)

    @property
    def crank_link(self) -> Link:
        """The link the servo turns: the one, carrying no body, that joins the crank's
        ground and tip joints."""
        ends = {self.crank.ground, self.crank.tip}
        for link in self.links:
            if link.body is None and ends <= set(link.joints):
                return link
        raise LinkageError("linkage", "crank", "the crank is not a link of its own")

    def body_links(self) -> dict[str, Link]:
        """The link that carries each body, by body name."""
        return {link.body: link for link in self.links if link.body is not None}

    @property
    def first_crank_angle_deg(self) -> float:
        ground = self.joints[self.joint_index(self.crank.ground)].xy
        tip = self.joints[self.joint_index(self.crank.tip)].xy
        return math.degrees(math.atan2(tip[1] - ground[1], tip[0] - ground[0]))

    def degrees_of_freedom(self) -> int:
        """Gruebler-Kutzbach count ``3 (n - 1) - 2 j`` of the graph.

        Links are the listed ones plus the ground (plus the slider's block, with
        its prismatic pair). A joint shared by m links counts as m - 1 pairs.
        """
        members = {j.name: int(j.ground) for j in self.joints}
        for link in self.links:
            for name in link.joints:
                members[name] += 1
        n_links = len(self.links) + 1
        n_pairs = sum(m - 1 for m in members.values())
        if self.slider is not None:
            n_links += 1
            n_pairs += 2  # the revolute pin on the block, and the block's prismatic pair
        return 3 * (n_links - 1) - 2 * n_pairs

    def with_xy(self, xy: ArrayLike) -> Linkage:
        """The same topology with joints at new first-pose positions ``(J, 2)``."""
        xy = np.asarray(xy, dtype=np.float64)
        joints = tuple(Joint(j.name, xy[i], j.ground) for i, j in enumerate(self.joints))
        return Linkage(
            self.mechanism,
            joints,
            self.links,
            self.crank,
            self.slider,
            self.pose_angles_deg,
            self.achieved_poses,
        )

    # Validation ----------------------------------------------------------

    def validate(self, source: str = "linkage") -> None:
        """Raise `LinkageError` naming the field unless this is a well-formed 1-DOF linkage."""
        if self.mechanism not in MECHANISMS:
            raise LinkageError(
                source,
                "mechanism",
                f"unknown mechanism {self.mechanism!r}; allowed: {', '.join(MECHANISMS)}",
            )
        names = self.joint_names
        if not names:
            raise LinkageError(source, "joints", "a linkage needs joints")
        seen: set[str] = set()
        for name in names:
            if name in seen:
                raise LinkageError(source, f"joints.{name}", "joint name used twice")
            seen.add(name)
        in_links: set[str] = set()
        link_names: set[str] = set()
        bodies: set[str] = set()
        for i, link in enumerate(self.links):
            where = f"links[{i}]"
            if link.name in link_names:
                raise LinkageError(source, f"{where}.name", f"link name {link.name!r} used twice")
            link_names.add(link.name)
            if len(link.joints) < 2:
                raise LinkageError(
                    source,
                    f"{where}.joints",
                    f"a link needs at least 2 joints, got {len(link.joints)}",
                )
            if len(set(link.joints)) != len(link.joints):
                raise LinkageError(source, f"{where}.joints", "a joint is listed twice")
            for k, name in enumerate(link.joints):
                if name not in seen:
                    raise LinkageError(
                        source,
                        f"{where}.joints[{k}]",
                        f"unknown joint {name!r}; joints are {', '.join(names)}",
                    )
            in_links.update(link.joints)
            if link.body is not None:
                if link.body in bodies:
                    raise LinkageError(
                        source, f"{where}.body", f"body {link.body!r} is carried by two links"
                    )
                bodies.add(link.body)
            xy = np.stack([self.joints[self.joint_index(n)].xy for n in link.joints])
            gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
            np.fill_diagonal(gaps, np.inf)
            a, b = (int(i) for i in np.unravel_index(np.argmin(gaps), gaps.shape))
            if gaps[a, b] < MIN_JOINT_SPACING_MM:
                raise LinkageError(
                    source,
                    f"{where}.joints",
                    f"joints {link.joints[a]!r} and {link.joints[b]!r} are {gaps[a, b]:.3g} mm "
                    f"apart; joints of one link must be at least {MIN_JOINT_SPACING_MM} mm apart",
                )
        for name in names:
            if name not in in_links:
                raise LinkageError(source, f"joints.{name}", "joint belongs to no link")
        ground_names = self.ground_joints
        if not ground_names:
            raise LinkageError(source, "joints", "no ground joint: mark at least one with ground")
        ground_xy = np.stack([j.xy for j in self.joints if j.ground])
        for a, b in itertools.combinations(range(len(ground_xy)), 2):
            gap = float(np.hypot(*(ground_xy[a] - ground_xy[b])))
            if gap < MIN_JOINT_SPACING_MM:
                raise LinkageError(
                    source,
                    f"joints.{ground_names[b]}",
                    f"ground joints {ground_names[a]!r} and {ground_names[b]!r} are {gap:.3g} mm "
                    f"apart; they must be at least {MIN_JOINT_SPACING_MM} mm apart",
                )
        for field_name, name in (
            ("crank.ground", self.crank.ground),
            ("crank.tip", self.crank.tip),
        ):
            if name not in seen:
                raise LinkageError(
                    source, field_name, f"unknown joint {name!r}; joints are {', '.join(names)}"
                )
        if self.crank.ground not in ground_names:
            raise LinkageError(
                source, "crank.ground", f"joint {self.crank.ground!r} is not a ground joint"
            )
        if self.crank.tip in ground_names:
            raise LinkageError(source, "crank.tip", f"joint {self.crank.tip!r} is a ground joint")
        if not any({self.crank.ground, self.crank.tip} <= set(link.joints) for link in self.links):
            raise LinkageError(
                source,
                "crank",
                f"no link joins {self.crank.ground!r} and {self.crank.tip!r}: "
                "the crank must be a link",
            )
        if self.slider is not None:
            self._validate_slider(source)
        elif self.mechanism == "slider_crank":
            raise LinkageError(source, "slider", "a slider_crank needs a slider")
        dof = self.degrees_of_freedom()
        if dof != 1:
            raise LinkageError(
                source,
                "links",
                f"the mechanism has {dof} degrees of freedom by the Gruebler count; it must have 1",
            )
        n = self.pose_angles_deg.size
        if n > MAX_POSE_ANGLES:
            raise LinkageError(
                source, "pose_angles_deg", f"expected at most {MAX_POSE_ANGLES} angles, got {n}"
            )
        if n:
            far = np.flatnonzero(~(np.abs(self.pose_angles_deg) <= MAX_CRANK_DEG))
            if far.size:
                i = int(far[0])
                raise LinkageError(
                    source,
                    f"pose_angles_deg[{i}]",
                    f"expected a crank angle within +-{MAX_CRANK_DEG:g} deg (ten turns), got "
                    f"{self.pose_angles_deg[i]:g}",
                )
            steps = np.diff(self.pose_angles_deg)
            if not (np.all(steps >= 0) or np.all(steps <= 0)):
                raise LinkageError(source, "pose_angles_deg", "crank angles must be monotonic")
            offset = (self.pose_angles_deg[0] - self.first_crank_angle_deg + 180.0) % 360.0 - 180.0
            if abs(offset) > _ANGLE_TOL_DEG:
                raise LinkageError(
                    source,
                    "pose_angles_deg[0]",
                    f"{self.pose_angles_deg[0]:.4f} deg is not the crank angle of the joints "
                    f"({self.first_crank_angle_deg:.4f} deg)",
                )
        for body, poses in self.achieved_poses.items():
            if body not in bodies:
                raise LinkageError(source, f"achieved_poses.{body}", "no link carries this body")
            if n and len(poses) != n:
                raise LinkageError(
                    source,
                    f"achieved_poses.{body}",
                    f"expected {n} poses (one per pose angle), got {len(poses)}",
                )

    def _validate_slider(self, source: str) -> None:
        slider = self.slider
        assert slider is not None
        if slider.joint not in self.joint_names:
            raise LinkageError(source, "slider.joint", f"unknown joint {slider.joint!r}")
        joint = self.joints[self.joint_index(slider.joint)]
        if joint.ground:
            raise LinkageError(source, "slider.joint", "a ground joint cannot slide")
        offset = joint.xy - slider.origin
        off_line = abs(float(offset[0] * slider.direction[1] - offset[1] * slider.direction[0]))
        if off_line > 1e-6 * max(1.0, float(np.hypot(*offset))):
            raise LinkageError(
                source,
                "slider.origin",
                f"joint {slider.joint!r} is {off_line:.3g} mm off the slider line "
                "at the first pose",
            )
        lo, hi = slider.stroke_mm
        if not lo <= hi:
            raise LinkageError(source, "slider.stroke_mm", f"expected [min, max], got [{lo}, {hi}]")

    def check_against_design(self, bodies: Sequence[str], source: str = "linkage") -> None:
        """Raise unless every moving body of the design is carried, and only those are."""
        carried = self.body_links()
        for name in bodies:
            if name not in carried:
                raise LinkageError(source, "links", f"moving body {name!r} is carried by no link")
        for i, link in enumerate(self.links):
            if link.body is not None and link.body not in bodies:
                raise LinkageError(
                    source,
                    f"links[{i}].body",
                    f"unknown body {link.body!r}; "
                    f"the design's moving bodies are {', '.join(bodies)}",
                )

    # JSON ----------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        slider = None
        if self.slider is not None:
            slider = {
                "joint": self.slider.joint,
                "origin": [float(v) for v in self.slider.origin],
                "direction": [float(v) for v in self.slider.direction],
                "stroke_mm": [float(v) for v in self.slider.stroke_mm],
            }
        joints: dict[str, Any] = {}
        for j in self.joints:
            entry: dict[str, Any] = {"xy": [float(j.xy[0]), float(j.xy[1])]}
            if j.ground:
                entry["ground"] = True
            joints[j.name] = entry
        links = []
        for link in self.links:
            entry = {"name": link.name, "joints": list(link.joints)}
            if link.body is not None:
                entry["body"] = link.body
            links.append(entry)
        return {
            "format": LINKAGE_FORMAT,
            "units": "mm",
            "mechanism": self.mechanism,
            "joints": joints,
            "links": links,
            "slider": slider,
            "crank": {"ground": self.crank.ground, "tip": self.crank.tip},
            "pose_angles_deg": [float(a) for a in self.pose_angles_deg],
            "achieved_poses": {
                b: [p.to_json() for p in ps] for b, ps in self.achieved_poses.items()
            },
        }


# Reading ------------------------------------------------------------------


class _Reader:
    """Typed access to decoded JSON that raises `LinkageError` with the field path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str | None, message: str) -> LinkageError:
        return LinkageError(self.source, path, message)

    def obj(
        self, value: object, path: str | None, required: set[str], optional: set[str]
    ) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(path, f"expected an object, got {_kind(value)}")
        prefix = f"{path}." if path else ""
        for key in value:
            if key not in required | optional:
                allowed = ", ".join(sorted(required | optional))
                raise self.fail(f"{prefix}{key}", f"unknown key {key!r}; allowed: {allowed}")
        for key in sorted(required):
            if key not in value:
                raise self.fail(f"{prefix}{key}", "missing required key")
        return value

    def mapping(self, value: object, path: str) -> dict[str, Any]:
        """An object whose keys are names chosen by the user (joints, bodies)."""
        if not isinstance(value, dict):
            raise self.fail(path, f"expected an object, got {_kind(value)}")
        return value

    def number(self, value: object, path: str) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
        ):
            raise self.fail(path, f"expected a finite number, got {value!r}")
        if abs(value) > MAX_LINKAGE_NUMBER:
            raise self.fail(
                path, f"expected a number within +-{MAX_LINKAGE_NUMBER:g}, got {float(value):g}"
            )
        return float(value)

    def string(self, value: object, path: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(path, f"expected a non-empty string, got {value!r}")
        if any(ord(ch) < 32 or ord(ch) == 127 for ch in value):
            # MuJoCo's names are C strings (a NUL ends one), and messages are one line.
            raise self.fail(path, f"control characters are not allowed, got {value!r}")
        return value

    def point(self, value: object, path: str) -> FloatArray:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(path, f"expected [x, y], got {value!r}")
        return np.array([self.number(v, f"{path}[{i}]") for i, v in enumerate(value)])

    def array(self, value: object, path: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(path, f"expected a list, got {_kind(value)}")
        return value


def _kind(value: object) -> str:
    return {dict: "an object", list: "a list", str: "a string", type(None): "null"}.get(
        type(value), repr(value)
    )


def parse_linkage(data: object, source: str) -> Linkage:
    """Build and validate a `Linkage` from decoded ``linkage.json`` content."""
    r = _Reader(source)
    top = r.obj(
        data,
        None,
        {"format", "joints", "links", "crank"},
        {"units", "mechanism", "slider", "pose_angles_deg", "achieved_poses"},
    )
    if top["format"] != LINKAGE_FORMAT:
        raise r.fail("format", f"expected {LINKAGE_FORMAT!r}, got {top['format']!r}")
    if top.get("units", "mm") != "mm":
        raise r.fail("units", f"only 'mm' is supported, got {top['units']!r}")
    joints = []
    for name, entry in r.mapping(top["joints"], "joints").items():
        e = r.obj(entry, f"joints.{name}", {"xy"}, {"ground"})
        ground = e.get("ground", False)
        if not isinstance(ground, bool):
            raise r.fail(f"joints.{name}.ground", f"expected true or false, got {ground!r}")
        joints.append(Joint(name, r.point(e["xy"], f"joints.{name}.xy"), ground))
    links = []
    for i, entry in enumerate(r.array(top["links"], "links")):
        e = r.obj(entry, f"links[{i}]", {"name", "joints"}, {"body"})
        names = r.array(e["joints"], f"links[{i}].joints")
        link_joints = tuple(r.string(n, f"links[{i}].joints[{k}]") for k, n in enumerate(names))
        body = e.get("body")
        links.append(
            Link(
                r.string(e["name"], f"links[{i}].name"),
                link_joints,
                None if body is None else r.string(body, f"links[{i}].body"),
            )
        )
    c = r.obj(top["crank"], "crank", {"ground", "tip"}, set())
    crank = Crank(r.string(c["ground"], "crank.ground"), r.string(c["tip"], "crank.tip"))
    slider = None
    if top.get("slider") is not None:
        s = r.obj(top["slider"], "slider", {"joint", "origin", "direction"}, {"stroke_mm"})
        direction = r.point(s["direction"], "slider.direction")
        if np.hypot(*direction) < _MIN_LENGTH_MM:
            raise r.fail("slider.direction", "the direction must be a non-zero vector")
        stroke = r.point(s.get("stroke_mm", [0.0, 0.0]), "slider.stroke_mm")
        slider = Slider(
            r.string(s["joint"], "slider.joint"),
            r.point(s["origin"], "slider.origin"),
            direction,
            (float(stroke[0]), float(stroke[1])),
        )
    angles = [
        r.number(a, f"pose_angles_deg[{i}]")
        for i, a in enumerate(r.array(top.get("pose_angles_deg", []), "pose_angles_deg"))
    ]
    achieved: dict[str, tuple[Pose, ...]] = {}
    for body, poses in r.mapping(top.get("achieved_poses", {}), "achieved_poses").items():
        parsed = []
        for i, p in enumerate(r.array(poses, f"achieved_poses.{body}")):
            path = f"achieved_poses.{body}[{i}]"
            e = r.obj(p, path, {"x", "y", "theta_deg"}, set())
            parsed.append(
                Pose(
                    r.number(e["x"], f"{path}.x"),
                    r.number(e["y"], f"{path}.y"),
                    math.radians(r.number(e["theta_deg"], f"{path}.theta_deg")),
                )
            )
        achieved[body] = tuple(parsed)
    mechanism = top.get("mechanism", "slider_crank" if slider is not None else "multibar")
    if mechanism not in MECHANISMS:
        raise r.fail(
            "mechanism", f"unknown mechanism {mechanism!r}; allowed: {', '.join(MECHANISMS)}"
        )
    linkage = Linkage(
        cast(MechanismName, mechanism),
        tuple(joints),
        tuple(links),
        crank,
        slider,
        np.array(angles),
        achieved,
    )
    linkage.validate(source)
    return linkage


def load_linkage(path: str | os.PathLike[str]) -> Linkage:
    """Read and validate a ``linkage.json``; `LinkageError` names the file and field."""
    return parse_linkage(read_json(path, LinkageError), str(path))


def save_linkage(linkage: Linkage, path: str | os.PathLike[str]) -> None:
    write_json_atomic(linkage.to_json(), path)


# Constructors ---------------------------------------------------------------


def chain_joint_names(n_bodies: int) -> tuple[str, ...]:
    """Joint names of the K-body chain in solve order: q0, r0, p1, q1, r1, p2, q2, ..., pK, qK."""
    names = ["q0", "r0"]
    for k in range(1, n_bodies + 1):
        names += [f"p{k}", f"q{k}"] + ([f"r{k}"] if k < n_bodies else [])
    return tuple(names)


def chain_linkage(
    xy: Mapping[str, ArrayLike] | ArrayLike,
    body_names: Sequence[str],
    pose_angles_deg: ArrayLike = (),
    achieved_poses: Mapping[str, tuple[Pose, ...]] | None = None,
) -> Linkage:
    """The K-body chain of the multi-pose paper's Fig. 3, K = ``len(body_names)``.

    Joints p_k (k = 1..K), q_k (k = 0..K), r_k (k = 0..K-1); q0 and r0 are on the
    ground. Links (the terms of Eq. 3): the crank q0-p1; body k, the rigid
    p_k q_k r_k (p_K q_K for the last); and rocker k, r_{k-1} q_k extended to the
    ternary r_{k-1} q_k p_{k+1} that drives the next loop. K = 1 is the 4R
    four-bar, K = 2 the Watt-I six-bar: loop k's frame is body k - 1.

    xy: a mapping joint name -> (2,) mm, or a ``(3K+1, 2)`` array in
    `chain_joint_names` order.
    """
    return _chain(xy, body_names, pose_angles_deg, achieved_poses, series=False)


def series_linkage(
    xy: Mapping[str, ArrayLike] | ArrayLike,
    body_names: Sequence[str],
    pose_angles_deg: ArrayLike = (),
    achieved_poses: Mapping[str, tuple[Pose, ...]] | None = None,
) -> Linkage:
    """The K-body chain with every loop on the ground: four-bars in series.

    The joints and rockers of `chain_linkage`, but r_k (k >= 1) is a ground pivot, not a
    joint of body k: body k is the binary p_k q_k, the coupler of loop k, which rocker
    k - 1 drives from the ground (K = 2: the Watt-II six-bar). Body k then turns against
    the ground, not against body k - 1, which a chain of bodies that turn against each
    other needs.
    """
    return _chain(xy, body_names, pose_angles_deg, achieved_poses, series=True)


def _chain(
    xy: Mapping[str, ArrayLike] | ArrayLike,
    body_names: Sequence[str],
    pose_angles_deg: ArrayLike,
    achieved_poses: Mapping[str, tuple[Pose, ...]] | None,
    series: bool,
) -> Linkage:
    k_bodies = len(body_names)
    if k_bodies < 1:
        raise ValueError("a chain needs at least one body")
    names = chain_joint_names(k_bodies)
    if isinstance(xy, Mapping):
        coords = np.array([xy[n] for n in names], dtype=np.float64)
    else:
        coords = np.asarray(xy, dtype=np.float64)
    if coords.shape != (len(names), 2):
        raise ValueError(
            f"expected {len(names)} joints (shape ({len(names)}, 2)), got {coords.shape}"
        )
    ground = {"q0", "r0"} | ({f"r{k}" for k in range(k_bodies)} if series else set())
    joints = tuple(Joint(n, coords[i], n in ground) for i, n in enumerate(names))
    links = [Link("crank", ("q0", "p1"))]
    for k in range(1, k_bodies + 1):
        body_joints = (f"p{k}", f"q{k}") + ((f"r{k}",) if k < k_bodies and not series else ())
        links.append(Link(body_names[k - 1], body_joints, body_names[k - 1]))
        rocker = (f"r{k - 1}", f"q{k}") + ((f"p{k + 1}",) if k < k_bodies else ())
        links.append(Link(f"rocker{k}", rocker))
    linkage = Linkage(
        "multibar",
        joints,
        tuple(links),
        Crank("q0", "p1"),
        None,
        np.asarray(pose_angles_deg, dtype=np.float64),
        dict(achieved_poses or {}),
    )
    linkage.validate("series_linkage" if series else "chain_linkage")
    return linkage


def slider_crank_linkage(
    p1: ArrayLike,
    q0: ArrayLike,
    q1: ArrayLike,
    direction: ArrayLike,
    body_name: str,
    stroke_mm: tuple[float, float] = (0.0, 0.0),
    pose_angles_deg: ArrayLike = (),
    achieved_poses: Mapping[str, tuple[Pose, ...]] | None = None,
) -> Linkage:
    """The RRRP slider-crank of the paper's Sec. 4.3.

    Crank q0-p1 (q0 on the ground); the body is the coupler p1-q1; q1 slides on
    the ground line through its first-pose position along ``direction``.
    ``stroke_mm`` is measured along ``direction`` from q1's first-pose position.
    """
    joints = (
        Joint("q0", np.asarray(q0, dtype=np.float64), True),
        Joint("p1", np.asarray(p1, dtype=np.float64)),
        Joint("q1", np.asarray(q1, dtype=np.float64)),
    )
    links = (Link("crank", ("q0", "p1")), Link(body_name, ("p1", "q1"), body_name))
    slider = Slider("q1", np.asarray(q1, dtype=np.float64), np.asarray(direction), stroke_mm)
    linkage = Linkage(
        "slider_crank",
        joints,
        links,
        Crank("q0", "p1"),
        slider,
        np.asarray(pose_angles_deg, dtype=np.float64),
        dict(achieved_poses or {}),
    )
    linkage.validate("slider_crank_linkage")
    return linkage
