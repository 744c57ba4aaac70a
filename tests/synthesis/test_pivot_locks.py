"""Pivot locks (design.json's ``pivot_locks``): a ground pivot held at a point or on a
segment through every stage of synthesis, on problems read off a known four-bar, and the
design errors of a lock that is malformed or cannot be met."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from linkwright.cli import main
from linkwright.synthesis.design import Design, PivotLock, parse_design
from linkwright.synthesis.errors import DesignError
from linkwright.synthesis.linkage import Linkage, load_linkage, series_linkage
from linkwright.synthesis.synth.accuracy import fit_to_poses
from linkwright.synthesis.synth.evaluate import evaluate
from linkwright.synthesis.synth.pfo import perturb
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.run import families_for, synthesize
from linkwright.synthesis.synth.sampling import sample_candidates
from tests.synthesis.test_synth import _design_from, _random_chain, _recheck

# The winner's locked pivot is where its lock puts it to this [mm] (the bound).
ON_LOCK_MM = 1e-6


def _known() -> tuple[Linkage, Design]:
    """A four-bar and the three-pose design read off it (an exact answer exists)."""
    linkage, angles = _random_chain(3, 1, 70.0)
    return linkage, _design_from(linkage, angles)


def _locked(design: Design, *locks: PivotLock) -> Design:
    return replace(design, pivot_locks=locks)


def _xy(linkage: Linkage, joint: str) -> np.ndarray:
    return linkage.xy[linkage.joint_index(joint)]


def _segment_distance(point: np.ndarray, ends: np.ndarray) -> float:
    span = ends[1] - ends[0]
    t = np.clip((point - ends[0]) @ span / (span @ span), 0.0, 1.0)
    return float(np.hypot(*(point - (ends[0] + t * span))))


def test_a_pivot_locked_where_the_known_answer_has_it_stays_there_and_meets_the_poses() -> None:
    linkage, design = _known()
    true_r0 = _xy(linkage, "r0")
    design = _locked(design, PivotLock("r0", true_r0[None]))
    result = synthesize(design, jobs=2)
    assert np.hypot(*(_xy(result.linkage, "r0") - true_r0)) <= ON_LOCK_MM
    errors = _recheck(design, result.linkage)
    assert errors[..., 0].max() < 0.05 and errors[..., 1].max() < 0.05, errors


def test_a_pivot_locked_elsewhere_moves_the_winners_pivot_there() -> None:
    """Three poses leave a four-bar's ground pivot free: any point is the centre of some
    circle point, so a lock away from the known pivot is still met exactly."""
    linkage, design = _known()
    free = synthesize(design, jobs=2).linkage
    target = _xy(linkage, "q0") + np.array([12.0, -8.0])
    assert np.hypot(*(_xy(free, "q0") - target)) > 1.0  # unlocked, the winner is elsewhere
    locked = _locked(design, PivotLock("q0", target[None]))
    result = synthesize(locked, jobs=2)
    assert np.hypot(*(_xy(result.linkage, "q0") - target)) <= ON_LOCK_MM
    _recheck(locked, result.linkage)
    assert result.record["pivot_locks"] == [{"joint": "q0", "at": target.tolist()}]


def test_a_pivot_on_a_segment_stays_on_it() -> None:
    """A segment that misses the known pivot by 6 mm: the winner's pivot is on it, and
    still meets the poses (three poses: any pivot can)."""
    linkage, design = _known()
    true_r0 = _xy(linkage, "r0")
    direction = np.array([np.cos(0.7), np.sin(0.7)])
    normal = np.array([-direction[1], direction[0]])
    centre = true_r0 + 6.0 * normal
    ends = np.stack([centre - 20.0 * direction, centre + 20.0 * direction])
    locked = _locked(design, PivotLock("r0", ends))
    result = synthesize(locked, jobs=2)
    assert _segment_distance(_xy(result.linkage, "r0"), ends) <= ON_LOCK_MM
    _recheck(locked, result.linkage)


@pytest.mark.parametrize("on_segment", [False, True])
def test_every_fit_keeps_a_locked_pivot_on_its_lock(on_segment: bool) -> None:
    """Sampling puts the pivot on its lock; the E_rigid fit, the particle filter's
    perturbation and the fit to the key poses keep it there (their outputs finite), while
    the free joints move."""
    linkage, design = _known()
    true_q0 = _xy(linkage, "q0")
    rail = np.array([[-15.0, -5.0], [10.0, 5.0]])
    ends = true_q0 + rail if on_segment else None
    lock = PivotLock("q0", ends if ends is not None else true_q0[None])
    design = _locked(replace(design, search=replace(design.search, sigma=0.5)), lock)
    problem = make_problem(design)
    (family,) = [f for f in families_for(design) if f.topology == "chain"]
    q0 = family.joint_names.index("q0")
    checks = problem.checks(design.search, design.weights)
    rng = np.random.default_rng(7)
    cand, cost, _ = sample_candidates(problem, family, rng, 256, 0.5, 2, checks)

    def on_lock(xy: np.ndarray) -> None:
        assert np.all(np.isfinite(xy))
        if ends is None:
            np.testing.assert_array_equal(xy[:, q0], np.broadcast_to(true_q0, xy[:, q0].shape))
        else:
            gaps = [_segment_distance(p, ends) for p in xy[:, q0]]
            assert max(gaps) <= 1e-9

    on_lock(cand.xy)
    assert np.all(np.isfinite(cost))
    if ends is not None:  # spread along the segment, not stuck at one place
        assert np.ptp(cand.xy[:, q0], axis=0).max() > 10.0
    perturbed = perturb(problem, family, cand, rng, 0.5)
    on_lock(perturbed.xy)
    others = [j for j in range(family.n_joints) if j != q0]
    assert np.abs(perturbed.xy[:, others] - cand.xy[:, others]).max() > 0.1
    ev = evaluate(problem, family, cand, checks, 2)
    valid = np.flatnonzero(ev.valid)[:16]
    assert valid.size > 0
    xy, phi, _ = fit_to_poses(
        problem.scene,
        family.arrays,
        cand.xy[valid],
        cand.phi[valid],
        ev.pose_angles_rad[valid],
        2,
    )
    on_lock(xy)
    assert np.all(np.isfinite(phi))


def test_synth_reads_the_locks_from_the_file_and_skips_a_family_without_the_pivot(
    tmp_path: Path,
) -> None:
    """``linkwright synth`` with nothing on the command line: a lock on r0 leaves the
    slider-crank out (its one ground pivot is q0), said in synthesis.json."""
    linkage, design = _known()
    true_r0 = _xy(linkage, "r0")
    data = design.to_json() | {"mechanism": "auto"}
    data["pivot_locks"] = [{"joint": "r0", "at": true_r0.tolist()}]
    path = tmp_path / "design.json"
    path.write_text(json.dumps(data))
    assert main(["synth", str(path), "-o", str(tmp_path / "out")]) == 0
    record = json.loads((tmp_path / "out" / "synthesis.json").read_text())
    assert record["pivot_locks"] == data["pivot_locks"]
    skipped = [f for f in record["families"] if "skipped" in f]
    assert [f["topology"] for f in skipped] == ["slider-crank"]
    assert "r0" in skipped[0]["skipped"]
    winner = load_linkage(tmp_path / "out" / "linkage.json")
    assert np.hypot(*(_xy(winner, "r0") - true_r0)) <= ON_LOCK_MM


def _with_locks(locks: Any, **top: Any) -> dict[str, Any]:
    _, design = _known()
    return design.to_json() | top | {"pivot_locks": locks}


@pytest.mark.parametrize(
    ("locks", "top", "field", "says"),
    [
        ([{"joint": "q0", "at": [1.0, "x"]}], {}, "pivot_locks[0].at[1]", "finite number"),
        ([{"joint": "q0", "at": [1.0]}], {}, "pivot_locks[0].at", "point [x, y]"),
        ([{"joint": "q0", "segment": [[5, 5], [5, 5]]}], {}, "pivot_locks[0].segment", "0 mm"),
        ([{"joint": "q0", "segment": [[5, 5]]}], {}, "pivot_locks[0].segment", "two points"),
        ([{"joint": "q0"}], {}, "pivot_locks[0]", "exactly one of 'at'"),
        ([{"joint": "q0", "at": [0, 0], "segment": [[0, 0], [1, 1]]}], {}, "pivot_locks[0]", "one"),
        ([{"joint": "p1", "at": [0, 0]}], {}, "pivot_locks[0].joint", "'q0', 'r0'"),
        ([{"joint": "r1", "at": [0, 0]}], {}, "pivot_locks[0].joint", "no ground pivot 'r1'"),
        (
            [{"joint": "q0", "at": [0, 0]}, {"joint": "q0", "at": [9, 9]}],
            {},
            "pivot_locks[1].joint",
            "locked already by pivot_locks[0]",
        ),
        (
            [{"joint": j, "at": [i, 0]} for i, j in enumerate(["q0", "r0", "q0"])],
            {},
            "pivot_locks",
            "at most 2 can be locked",
        ),
        (
            [{"joint": "r0", "at": [0, 0]}],
            {"mechanism": "slider_crank"},
            "pivot_locks[0].joint",
            "slider-crank has one ground pivot",
        ),
        (
            [{"joint": "q0", "at": [0, 0]}],
            {"avoid_regions": [[[-5, -5], [5, -5], [5, 5], [-5, 5]]]},
            "pivot_locks[0].at",
            "inside avoid_regions[0]",
        ),
        ([{"joint": "q0", "at": [0, 0], "body": "x"}], {}, "pivot_locks[0].body", "unknown key"),
        ({"joint": "q0"}, {}, "pivot_locks", "a list of locks"),
    ],
)
def test_a_bad_lock_is_a_design_error_naming_the_field(
    locks: Any, top: dict[str, Any], field: str, says: str
) -> None:
    with pytest.raises(DesignError) as caught:
        parse_design(_with_locks(locks, **top), "design.json")
    assert caught.value.field == field
    assert says in str(caught.value)


def test_a_bad_lock_is_exit_2_from_synth(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "design.json"
    path.write_text(json.dumps(_with_locks([{"joint": "q0", "segment": [[1, 2], [1, 2]]}])))
    assert main(["synth", str(path), "-o", str(tmp_path / "out")]) == 2
    assert "pivot_locks[0].segment" in capsys.readouterr().err


def test_locks_round_trip_and_bind_by_body_count() -> None:
    """Two bodies: the Watt-II's r1 can be locked (the chain, which lacks it, is skipped),
    and the design writes back what it read."""
    linkage, angles = _random_chain(4, 2, 70.0)
    design = _design_from(linkage, angles)
    data = design.to_json() | {"mechanism": "auto"}
    data["pivot_locks"] = [
        {"joint": "r1", "segment": [[0.0, 0.0], [30.0, 10.0]]},
        {"joint": "q0", "at": [3.0, 4.0]},
    ]
    read = parse_design(data, "design.json")
    assert read.to_json()["pivot_locks"] == data["pivot_locks"]
    assert parse_design(read.to_json(), "again") == read
    assert [f.topology for f in families_for(read)] == ["series"]


def test_a_lock_on_the_second_bodys_pivot_of_a_six_bar_keeps_it_and_skips_the_chain() -> None:
    """Poses read off a Watt-II six-bar, its r1 (the pivot of the rocker that carries body
    2) locked where it is: only the four-bars in series have r1, and their winner keeps it
    there and meets the poses."""
    linkage, angles = _random_chain(11, 2, 70.0, make=series_linkage)
    true_r1 = _xy(linkage, "r1")
    design = _locked(_design_from(linkage, angles), PivotLock("r1", true_r1[None]))
    result = synthesize(design, jobs=2)
    assert result.record["topology"] == "series"
    skipped = [f for f in result.record["families"] if "skipped" in f]
    assert [f["topology"] for f in skipped] == ["chain"]
    assert np.hypot(*(_xy(result.linkage, "r1") - true_r1)) <= ON_LOCK_MM
    _recheck(design, result.linkage)
