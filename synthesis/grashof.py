"""The four-bar loops of a `Linkage` and their Grashof types: which links of each loop can
turn all the way round, read off its lengths by Grashof's rule (and for a slider-crank,
whether its crank turns fully past the guide's offset).

A loop is found where the kinematic plan closes one (a dyad or the slider): its pivot is
the joint where its input link meets its frame, the ground if the loop stands on it, else
the link that carries a body (a Watt-I six-bar's second loop stands on body 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from linkwright.synthesis.kinematics import compile_plan
from linkwright.synthesis.linkage import Linkage

GrashofType = Literal[
    "crank-rocker",  # the input turns fully, the output rocks
    "double-crank",  # both turn fully: the frame is the shortest link (drag link)
    "rocker-crank",  # the output turns fully, the input rocks
    "double-rocker",  # Grashof, the coupler the shortest: it turns, input and output rock
    "change-point",  # s + l = p + q: the loop folds flat once a turn, where it may switch
    "triple-rocker",  # not Grashof: no link turns fully
    "crank-slider",  # a slider-crank whose crank turns fully (coupler >= crank + offset)
    "rocker-slider",  # one whose crank rocks
]
GROUND = "ground"
# s + l and p + q nearer than this are a change point: far below any printed length, far
# above the round-off of lengths computed from coordinates in mm.
CHANGE_POINT_MM = 1e-6

_TEXT: dict[GrashofType, str] = {
    "crank-rocker": "Grashof crank-rocker: the input turns fully, the output rocks",
    "double-crank": "Grashof double-crank: input and output both turn fully",
    "rocker-crank": "Grashof rocker-crank: the output turns fully, the input rocks",
    "double-rocker": "Grashof double-rocker: the coupler turns fully, input and output rock",
    "change-point": "change point (s + l = p + q): the loop folds flat once a turn",
    "triple-rocker": "non-Grashof triple-rocker: no link turns fully",
    "crank-slider": "slider-crank whose crank turns fully (coupler >= crank + offset)",
    "rocker-slider": "slider-crank whose crank rocks (coupler < crank + offset)",
}


@dataclass(frozen=True, slots=True)
class Loop:
    """One loop: ``joints`` (pivot, input tip, solved joint, frame's other joint; for a
    slider loop the last is the slider's joint too), the names of its ``frame`` and
    ``input`` links, its ``lengths_mm`` (frame, input, coupler, output; a slider loop:
    input, coupler, offset of the pivot from the guide) and its Grashof ``kind``."""

    joints: tuple[str, str, str, str]
    frame: str
    input: str
    lengths_mm: dict[str, float]
    kind: GrashofType

    @property
    def text(self) -> str:
        return _TEXT[self.kind]

    @property
    def input_turns(self) -> bool:
        """Whether the loop's input link can turn all the way round against its frame."""
        return self.kind in ("crank-rocker", "double-crank", "crank-slider")

    def to_json(self) -> dict[str, object]:
        return {
            "joints": list(self.joints),
            "frame": self.frame,
            "input": self.input,
            "lengths_mm": {k: round(v, 6) for k, v in self.lengths_mm.items()},
            "type": self.kind,
            "text": self.text,
        }


def grashof_type(frame: float, input: float, coupler: float, output: float) -> GrashofType:
    """The Grashof type of a four-bar with these link lengths [mm], ``input`` and
    ``output`` the links jointed to ``frame``."""
    lengths = {"frame": frame, "input": input, "coupler": coupler, "output": output}
    shortest_mm, longest_mm = min(lengths.values()), max(lengths.values())
    sl = shortest_mm + longest_mm
    pq = sum(lengths.values()) - sl
    if sl > pq + CHANGE_POINT_MM:
        return "triple-rocker"
    if sl >= pq - CHANGE_POINT_MM:
        return "change-point"
    shortest = min(lengths, key=lambda k: lengths[k])
    return {
        "frame": "double-crank",
        "input": "crank-rocker",
        "output": "rocker-crank",
        "coupler": "double-rocker",
    }[shortest]  # type: ignore[return-value]


def slider_type(input: float, coupler: float, offset: float) -> GrashofType:
    """A slider-crank's type: its crank of length ``input`` turns fully when the coupler
    reaches the guide from every crank angle (``coupler >= input + |offset|``) [mm]."""
    margin = coupler - input - abs(offset)
    if abs(margin) <= CHANGE_POINT_MM:
        return "change-point"
    return "crank-slider" if margin > 0 else "rocker-slider"


def loops(linkage: Linkage) -> tuple[Loop, ...]:
    """The linkage's loops in solve order; a loop whose input does not meet its frame at
    one joint (not a four-bar loop) is left out."""
    plan = compile_plan(linkage)
    names = plan.joint_names
    xy = {j.name: j.xy for j in linkage.joints}
    ground = frozenset(linkage.ground_joints)
    members: list[tuple[str, frozenset[str], bool]] = [
        (link.name, frozenset(link.joints), link.body is not None) for link in linkage.links
    ]
    members.append((GROUND, ground, False))

    def length(a: str, b: str) -> float:
        return float(math.dist(xy[a], xy[b]))

    def through(joint: str, other: str) -> list[tuple[str, frozenset[str], bool]]:
        # The links at ``joint`` other than the loop's own link to ``other``.
        return [m for m in members if joint in m[1] and other not in m[1]]

    out = []
    for step in plan.steps:
        if step.kind not in ("dyad", "slider"):
            continue
        j, a = names[step.joint], names[step.a]
        if step.kind == "slider":
            assert linkage.slider is not None
            pivot = next((c for m in through(a, j) if m[0] != GROUND for c in m[1] & ground), None)
            if pivot is None:
                continue
            crank = next(m[0] for m in through(a, j) if pivot in m[1])
            guide = linkage.slider
            d = xy[pivot] - guide.origin
            offset = float(abs(d[0] * guide.direction[1] - d[1] * guide.direction[0]))
            lengths = {"input": length(pivot, a), "coupler": length(a, j), "offset": offset}
            kind = slider_type(lengths["input"], lengths["coupler"], offset)
            out.append(Loop((pivot, a, j, j), GROUND, crank, lengths, kind))
            continue
        b = names[step.b]
        found = _pivot(through(a, j), through(b, j), a, b)
        if found is None:
            continue
        pivot, side_a, side_b = found
        if _frame_rank(side_a) < _frame_rank(side_b):  # the input is the side through a
            a, b, side_a, side_b = b, a, side_b, side_a
        lengths = {
            "frame": length(pivot, b),
            "input": length(pivot, a),
            "coupler": length(a, j),
            "output": length(b, j),
        }
        kind = grashof_type(*lengths.values())
        out.append(Loop((pivot, a, j, b), side_b[0], side_a[0], lengths, kind))
    return tuple(out)


def _pivot(
    at_a: list[tuple[str, frozenset[str], bool]],
    at_b: list[tuple[str, frozenset[str], bool]],
    a: str,
    b: str,
) -> tuple[str, tuple[str, frozenset[str], bool], tuple[str, frozenset[str], bool]] | None:
    """The joint where a link through ``a`` meets one through ``b``, and those links."""
    for la in at_a:
        for lb in at_b:
            if la[0] == lb[0]:
                continue
            common = sorted(la[1] & lb[1] - {a, b})
            if common:
                return common[0], la, lb
    return None


def _frame_rank(link: tuple[str, frozenset[str], bool]) -> int:
    """Which of a loop's two links at its pivot is its frame: the ground, else a body's."""
    name, _, carries_body = link
    return 0 if name == GROUND else 1 if carries_body else 2
