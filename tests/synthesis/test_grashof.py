"""Grashof types against the kinematics: a loop's input turns all the way round exactly
when its type says so (the linkage solved through a whole turn of its crank), for random
four-bars and their inversions (input and output swapped), random slider-cranks, and the
loops the chain's six- and eight-bars are read as."""

from __future__ import annotations

import numpy as np
import pytest
from newton import fourbar, fourbar_from_lengths, fourbar_lengths, random_chain, slider_crank

from linkwright.synthesis.grashof import grashof_type, loops
from linkwright.synthesis.kinematics import compile_plan, slider_direction, solve
from linkwright.synthesis.linkage import Linkage, series_linkage

# Lengths nearer a change point than this are left out of the random cases: its dead
# range of crank angles would be narrower than the 0.1 deg steps that look for it.
CLEAR_MM = 3.0


def turns_fully(linkage: Linkage) -> bool:
    """Whether the crank can be turned a whole turn from the first pose, every loop
    closing on the way (0.1 deg steps)."""
    start = linkage.first_crank_angle_deg
    angles = np.radians(start + np.linspace(0.0, 360.0, 3601))
    conf = solve(compile_plan(linkage), linkage.xy, angles, slider_direction(linkage))
    return bool(conf.valid.all())


def clear_of_change_point(lengths: tuple[float, ...]) -> bool:
    ordered = sorted(lengths)
    return abs(ordered[0] + ordered[3] - ordered[1] - ordered[2]) > CLEAR_MM


def test_a_four_bars_input_turns_fully_exactly_when_its_type_says() -> None:
    rng = np.random.default_rng(29)
    kinds = set()
    for _ in range(200):
        lengths = tuple(rng.uniform(10.0, 100.0, 4))
        if not clear_of_change_point(lengths):
            continue
        try:
            linkage = fourbar_from_lengths(rng, *lengths)
        except ValueError:
            continue  # these lengths never close
        (loop,) = loops(linkage)
        assert (loop.joints, loop.frame, loop.input) == (
            ("q0", "p1", "q1", "r0"),
            "ground",
            "crank",
        )
        ground, crank, coupler, rocker = fourbar_lengths(linkage)
        assert loop.lengths_mm == pytest.approx(
            {"frame": ground, "input": crank, "coupler": coupler, "output": rocker}
        )
        kinds.add(loop.kind)
        assert loop.input_turns == turns_fully(linkage), (loop.kind, lengths)
        # The inversion drives the output: it turns fully for a double-crank and a
        # rocker-crank only.
        q0, r0, p1, q1 = (linkage.xy[linkage.joint_index(n)] for n in ("q0", "r0", "p1", "q1"))
        inverted = fourbar(r0, q0, q1, p1)
        assert turns_fully(inverted) == (loop.kind in ("double-crank", "rocker-crank"))
    # Every Grashof class came up, so each branch of the rule was held to the solver.
    assert kinds >= {
        "crank-rocker",
        "double-crank",
        "rocker-crank",
        "double-rocker",
        "triple-rocker",
    }


def test_a_slider_cranks_crank_turns_fully_exactly_when_its_type_says() -> None:
    rng = np.random.default_rng(6)
    kinds = set()
    for _ in range(100):
        crank, coupler, offset = (
            rng.uniform(10.0, 80.0),
            rng.uniform(10.0, 120.0),
            rng.uniform(-40.0, 40.0),
        )
        if abs(coupler - crank - abs(offset)) < CLEAR_MM:
            continue
        try:
            linkage, _ = slider_crank(
                rng, crank, coupler, offset, rng.uniform(-np.pi, np.pi), bool(rng.integers(2))
            )
        except ValueError:
            continue
        (loop,) = loops(linkage)
        assert loop.lengths_mm == pytest.approx(
            {"input": crank, "coupler": coupler, "offset": abs(offset)}
        )
        kinds.add(loop.kind)
        assert loop.input_turns == turns_fully(linkage), (loop.kind, crank, coupler, offset)
    assert kinds == {"crank-slider", "rocker-slider"}


def test_the_chains_loops_stand_on_the_ground_or_the_body_before() -> None:
    rng = np.random.default_rng(3)
    chain = random_chain(rng, 3)
    found = [(loop.joints, loop.frame, loop.input) for loop in loops(chain)]
    assert found == [
        (("q0", "p1", "q1", "r0"), "ground", "crank"),
        (("q1", "p2", "q2", "r1"), "body1", "rocker1"),  # Watt I: loop 2 on body 1
        (("q2", "p3", "q3", "r2"), "body2", "rocker2"),
    ]
    series = series_linkage(chain.xy, ["body1", "body2", "body3"])
    assert [(loop.joints[0], loop.frame) for loop in loops(series)] == [
        ("q0", "ground"),
        ("r0", "ground"),  # four-bars in series: each loop on the ground
        ("r1", "ground"),
    ]


@pytest.mark.parametrize(
    ("lengths", "kind"),
    [
        ((50.0, 20.0, 50.0, 20.0), "change-point"),  # the parallelogram
        ((60.0, 20.0, 50.0, 40.0), "crank-rocker"),
        ((20.0, 60.0, 50.0, 40.0), "double-crank"),
        ((60.0, 40.0, 20.0, 50.0), "double-rocker"),
        ((60.0, 50.0, 40.0, 20.0), "rocker-crank"),
        ((60.0, 50.0, 40.0, 35.0), "triple-rocker"),
    ],
)
def test_the_textbook_cases(lengths: tuple[float, float, float, float], kind: str) -> None:
    assert grashof_type(*lengths) == kind
