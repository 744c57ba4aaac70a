"""Synthesis's verdict on one given linkage (one whose joints a person moved): the hard
constraints checked by the same compiled kernels a sampled candidate meets
(`synth.evaluate`), its soft costs, and the linkage matched to the design's key poses.

Nothing here searches: the linkage is taken as it is, fitted to the input poses
themselves, so what it is told is what synthesis would say of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import AssemblyError, LinkageError
from linkwright.synthesis.kinematics import solve
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.motion import Motion, simulate_motion
from linkwright.synthesis.synth.evaluate import Evaluation, evaluate
from linkwright.synthesis.synth.mechanisms import MECHANISMS, Family
from linkwright.synthesis.synth.pfo import Scored
from linkwright.synthesis.synth.problem import SCENE_UNITS_PER_D, Problem, make_problem
from linkwright.synthesis.synth.regions import outside_record
from linkwright.synthesis.synth.run import build_linkage
from linkwright.synthesis.synth.sampling import Candidates
from linkwright.synthesis.synth.sweep import CONSTRAINTS, COSTS

Check = Literal["ok", "failed", "unchecked"]
# What failing each constraint of `CONSTRAINTS` means for a linkage someone holds.
FAILURE = {
    "degenerate": "two joints are closer than a pin and its spacers need",
    "order": "the crank does not turn one way through the key poses in their order "
    "(an order defect)",
    "circuit": "a loop changes circuit between key poses: it would have to be taken apart "
    "(a circuit defect)",
    "branch": "a loop passes a dead centre between key poses (a branch defect)",
    "assembly": "a loop does not close between key poses: the linkage cannot be assembled there",
    "reach": "on its branch the linkage does not come near the key poses",
    "transmission": "the transmission angle falls below the design's bound",
    "collision": "a body hits a fixed body or another body, or a link enters an avoid "
    "region, along the motion",
    "layering": "its links' stacking has a cycle: no depth ordering keeps them apart",
}
# The constraints the kinematic pass judges before the sweep reaches the poses: a linkage
# that fails one of them has no pose angles worth showing.
_BEFORE_SWEEP = CONSTRAINTS.index("transmission")


@dataclass(frozen=True)
class Assessment:
    """What synthesis says of one linkage for a design.

    family: the mechanism type it is an instance of; failed: the first hard constraint
    of `CONSTRAINTS` that it fails, or None; checks: per constraint "ok", "failed" or
    "unchecked" (those after a failure of the kinematic pass are never reached); matched:
    the linkage with the crank angles at which it meets each key pose best and the poses
    it reaches there, and motion: its sweep from the first pose to the last
    (``search.step_deg`` apart), both None when it does not move through every pose;
    min_transmission_deg: the worst transmission angle of that motion; cost: Eq. 14's
    terms and total (None unless every constraint is met); mean_link_mm: E_size's mean
    link (None without a cost); outside_regions: how far its joints leave their linkage
    regions (`regions.outside_record`).
    """

    family: Family
    failed: str | None
    checks: dict[str, Check]
    matched: Linkage | None
    motion: Motion | None
    min_transmission_deg: float | None
    cost: dict[str, float] | None
    mean_link_mm: float | None
    outside_regions: dict[str, Any]


def family_of(design: Design, linkage: Linkage) -> Family:
    """The mechanism type ``linkage`` is an instance of, for the design's bodies: the same
    joints, ground pivots, links and slider; `LinkageError` naming what differs otherwise."""
    names = tuple(b.name for b in design.moving_bodies)
    shape = _shape(linkage)
    for mechanism in MECHANISMS.values():
        if mechanism.supports(len(names)):
            family = mechanism.family(names)
            if _shape(family.template) == shape:
                return family
    raise LinkageError(
        "linkage",
        "links",
        "is none of the mechanism types synthesis builds for this design's "
        f"{len(names)} moving bodies (its joints, ground pivots and links must be one's)",
    )


def _shape(linkage: Linkage) -> tuple[Any, ...]:
    links = frozenset((frozenset(link.joints), link.body) for link in linkage.links)
    ground = frozenset(linkage.ground_joints)
    slider = None if linkage.slider is None else linkage.slider.joint
    crank = (linkage.crank.ground, linkage.crank.tip)
    return linkage.mechanism, frozenset(linkage.joint_names), ground, links, slider, crank


def assess(design: Design, linkage: Linkage) -> Assessment:
    """Check ``linkage`` against every hard constraint of synthesis for ``design``, score
    it, match it to the key poses and sweep it through them.

    The kernels sweep on below the transmission bound, so that a linkage near a dead
    centre is still told whether it collides and what it costs; the bound is judged on the
    motion (`synthesis.motion`), as the kernel would judge it.

    Raises `LinkageError` for a linkage that does not carry the design's bodies or is no
    mechanism type of synthesis.
    """
    linkage.check_against_design([b.name for b in design.moving_bodies])
    problem = make_problem(design)
    family = family_of(design, linkage)
    xy = np.stack([linkage.xy[linkage.joint_index(n)] for n in family.joint_names])
    phi = 0.0
    if linkage.slider is not None:
        phi = float(np.arctan2(linkage.slider.direction[1], linkage.slider.direction[0]))
    cand = Candidates(xy[None], problem.poses[None].copy(), np.array([phi]))
    checks = problem.checks(design.search, design.weights)
    # A bound below any angle: the kinematic pass never stops at it.
    swept = checks._replace(min_transmission_rad=-1.0)
    ev = evaluate(problem, family, cand, swept, jobs=1)
    code = int(ev.failed[0])
    matched = motion = None
    if code < 0 or code > _BEFORE_SWEEP:  # the kernels swept it through every pose
        matched, motion = _through_the_poses(design, problem, family, cand, ev)
        if matched is None:
            code = CONSTRAINTS.index("assembly")
    worst = None if motion is None else float(np.min(motion.transmission_deg))
    states = _checks(code)
    if worst is None:
        states["transmission"] = "unchecked"
    elif worst < design.search.min_transmission_deg:
        states["transmission"] = "failed"
        code = _BEFORE_SWEEP
    cost = mean_link = None
    if code < 0:
        cost = dict(zip(COSTS, map(float, ev.costs[0]), strict=True))
        cost["total"] = float(ev.total[0])
        mean_link = float(ev.costs[0, 3]) * problem.d_ref_mm / SCENE_UNITS_PER_D
    failed = None if code < 0 else CONSTRAINTS[code]
    outside = outside_record(problem, family, xy)
    return Assessment(family, failed, states, matched, motion, worst, cost, mean_link, outside)


def _through_the_poses(
    design: Design, problem: Problem, family: Family, cand: Candidates, ev: Evaluation
) -> tuple[Linkage | None, Motion | None]:
    """The linkage of the one candidate matched to the key poses at the kernels' pose
    angles, and its motion through them; (None, None) where a loop does not close at one
    of them or between them at our kinematics' steps (the kernels' are others)."""
    xy = cand.xy[0]
    direction = cand.direction()[0] if family.has_slider else None
    if not bool(np.all(solve(family.plan, xy, ev.pose_angles_rad[0], direction).valid)):
        return None, None
    scored = Scored(
        cand,
        ev.total,
        ev.costs,
        ev.pose_angles_rad,
        ev.pose_error,
        ev.min_transmission_rad,
        ev.stroke_mm,
    )
    matched = build_linkage(problem, family, scored)
    try:
        return matched, simulate_motion(design, matched, design.search.step_deg)
    except AssemblyError:
        return None, None


def _checks(code: int) -> dict[str, Check]:
    """Each constraint's state after the kernels stopped at ``code`` (-1: none failed)."""
    out: dict[str, Check] = {}
    for i, name in enumerate(CONSTRAINTS):
        if code < 0 or i < code:
            out[name] = "ok"
        elif i == code:
            out[name] = "failed"
        else:
            out[name] = "unchecked"
    # The kernels never fail the transmission bound here (`assess` judges it).
    out["transmission"] = "ok"
    return out
