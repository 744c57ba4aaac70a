"""Task constraints of path synthesis (issue 14): targets with tolerances, their order,
the anchor region, link and frame bounds; the gripper example.

Tasks are read off known four-bars (targets on their coupler curve, an anchor box round
their pivots), so a four-bar meeting each exists; infeasible ones are made so by bounds
that contradict the geometry.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from linkwright.cli import main
from linkwright.synthesis.errors import CurveError
from linkwright.synthesis.path.constraints import (
    MET_TOLERANCE_MM,
    Scorer,
    in_cyclic_order,
    nearest_approach,
    report,
    violations,
)
from linkwright.synthesis.path.curve import Curve, Frame, load_curve, parse_curve, save_curve
from linkwright.synthesis.path.fourbar import FourBar, load_fourbar
from linkwright.synthesis.path.portfolio import (
    CPU_SHARE_FLOOR,
    CPU_SHARE_MIN_S,
    TARGETS_MODEL_S,
    TARGETS_RESTARTS,
    PathSettings,
    _variants,
    cpu_share,
    restart_count,
    synthesize,
)
from linkwright.synthesis.path.scip_model import (
    add_solution,
    build_model,
    solution_values,
    solve_global,
)
from linkwright.synthesis.path.task import Target, Task, parse_task

GRIPPER = Path(__file__).resolve().parents[3] / "linkwright" / "examples" / "gripper" / "curve.json"
# A crank-rocker in mm (the test suite's kidney, 20x): crank A at (10, 5), rocker B.
KNOWN = FourBar.from_params([10.0, 5.0, 70.0, 15.0, 20.0, 50.0, 60.0, 90.0], 1)


def _targets_on(fb: FourBar, crank_deg: list[float], tolerances: list[float]) -> tuple[Target, ...]:
    e = fb.points(np.radians(crank_deg)).E[0]
    return tuple(Target(e[i], tol, f"t{i}") for i, tol in enumerate(tolerances))


def _box(lo: tuple[float, float], hi: tuple[float, float]) -> np.ndarray:
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def _known_task(**extra: object) -> Task:
    """Four targets on KNOWN's coupler curve in crank order, the last held tight; the
    anchor box round its pivots."""
    targets = _targets_on(KNOWN, [20.0, 70.0, 120.0, 170.0], [2.0, 2.0, 2.0, 0.2])
    region = _box((0.0, -5.0), (80.0, 25.0))
    return Task(targets, True, region, **extra)  # type: ignore[arg-type]


# Reading ----------------------------------------------------------------------------


def test_a_task_round_trips_through_curve_json(tmp_path: Path) -> None:
    task = _known_task(link=(5.0, 120.0), frame=(10.0, 90.0), mirror_x=-3.0)
    path = tmp_path / "task.json"
    save_curve(Curve(np.zeros((0, 2)), "grip", task), path)
    back = load_curve(path)
    assert not back.traced and back.task is not None
    assert back.task.to_json() == task.to_json()
    assert back.task.in_order and back.task.link == (5.0, 120.0) and back.task.frame == (10.0, 90.0)
    # A clockwise region is stored counter-clockwise, the same polygon.
    data = json.loads(path.read_text())
    data["task"]["anchor_region"] = data["task"]["anchor_region"][::-1]
    again = parse_curve(data, "x")
    assert again.task is not None and again.task.anchor_region is not None
    x, y = again.task.anchor_region.T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"colour": 1}, "task.colour", "unknown key"),
        ({"targets": [{"point": [0, 0]}]}, "task.targets[0].tolerance_mm", "missing"),
        ({"targets": [{"point": [0, 0], "tolerance_mm": 0}]}, "task.targets[0].tolerance_mm",
         "above 0"),
        ({"targets": [{"point": [0, "a"], "tolerance_mm": 1}]}, "task.targets[0].point[1]",
         "finite number"),
        ({"anchor_region": [[0, 0], [10, 0], [2, 2], [0, 10]]}, "task.anchor_region", "convex"),
        ({"anchor_region": [[0, 0], [1, 1], [2, 2]]}, "task.anchor_region", "no area"),
        ({"link_mm": [50, 10]}, "task.link_mm", "min < max"),
        ({"frame_mm": [1]}, "task.frame_mm", "[min, max]"),
        ({"in_order": "yes"}, "task.in_order", "true or false"),
    ],
)  # fmt: skip
def test_a_bad_task_names_its_field(change: dict, field: str, words: str) -> None:
    data = {"targets": [{"point": [0, 0], "tolerance_mm": 1}], **change}
    with pytest.raises(CurveError) as err:
        parse_task(data, "c.json")
    assert err.value.field == field and words in err.value.reason


def test_points_may_be_left_out_only_by_a_task_with_targets() -> None:
    base = {"format": "linkwright/curve@1"}
    with pytest.raises(CurveError, match="points: missing required key"):
        parse_curve({**base, "task": {"link_mm": [1, 2]}}, "c.json")
    with pytest.raises(CurveError, match="closed: a task without points"):
        parse_curve(
            {**base, "closed": True, "task": {"targets": [{"point": [0, 0], "tolerance_mm": 1}]}},
            "c.json",
        )


# Measuring ------------------------------------------------------------------------


def test_nearest_approach_finds_the_crank_angle_of_a_point_on_the_curve() -> None:
    crank = np.radians([33.3, 147.0, 301.7])
    on_curve = KNOWN.points(crank).E[0]
    off = on_curve + np.array([[0.7, 0.0], [0.0, -1.3], [0.4, 0.4]])
    got = nearest_approach(KNOWN.params[None], [KNOWN.branch], on_curve, 720)
    assert np.allclose(got.angle[0], crank, atol=1e-3)
    assert np.all(got.distance[0] < 1e-3)
    # Off the curve: the distance is the one to a brute-force dense curve (0.01 deg).
    dense = KNOWN.coupler_curve(36000)
    brute = np.min(np.hypot(*(dense[:, None] - off[None]).transpose(2, 0, 1)), axis=0)
    near = nearest_approach(KNOWN.params[None], [KNOWN.branch], off, 720).distance[0]
    assert np.allclose(near, brute, atol=2e-3)


@pytest.mark.parametrize(
    ("angles", "ordered"),
    [
        ([0.1, 0.5, 2.0, 4.0], True),
        ([4.0, 2.0, 0.5, 0.1], True),  # the crank may turn the other way
        ([2.0, 4.0, 0.1, 0.5], True),  # starting anywhere round the turn
        ([0.1, 2.0, 0.5, 4.0], False),
        ([0.5, 0.1, 2.0, 4.0], False),
    ],
)
def test_cyclic_order_allows_either_way_round_and_any_start(
    angles: list[float], ordered: bool
) -> None:
    assert bool(in_cyclic_order(np.array([angles]))[0]) is ordered


def test_the_report_gives_each_constraints_slack_in_mm() -> None:
    task = _known_task(link=(15.0, 100.0), frame=(30.0, 100.0))
    rec = report(task, KNOWN.params, KNOWN.branch)
    rows = {r["constraint"]: r for r in rec["constraints"]}
    assert rec["met"] and rec["order_round_the_turn"] == [0, 1, 2, 3]
    for i, t in enumerate(task.targets):
        assert rows[f"targets[{i}]"]["value_mm"] < 1e-3
        assert rows[f"targets[{i}]"]["slack_mm"] == pytest.approx(t.tolerance, abs=1e-3)
    assert rows["targets[1]"]["crank_deg"] == pytest.approx(70.0, abs=0.05)
    # A at (10, 5) is 10 mm from the box's edges x = 0 and y = -5; B (70, 15) is 10 from
    # x = 80 and from y = 25: the slack is the nearest, 10 mm.
    assert rows["anchor_region"]["slack_mm"] == pytest.approx(10.0)
    # Links 20, 50, 60 and the coupler point 90 mm from C, in [15, 100]: 5 mm to spare.
    assert rows["link_mm"]["slack_mm"] == pytest.approx(5.0)
    assert rows["frame_mm"]["slack_mm"] == pytest.approx(math.hypot(60, 10) - 30.0)
    # Swap two targets: out of order, each target still met.
    t = task.targets
    swapped = report(Task((t[0], t[2], t[1], t[3]), True, task.anchor_region), KNOWN.params, 1)
    assert not swapped["met"]
    assert [r["constraint"] for r in swapped["constraints"] if not r["met"]] == ["in_order"]


def test_violations_measure_how_far_each_bound_is_missed() -> None:
    task = Task((), False, _box((20.0, 0.0), (80.0, 25.0)), link=(25.0, 55.0), frame=(10.0, 50.0))
    names, v = violations(task, KNOWN.params[None], [1])
    got = dict(zip(names, v[0], strict=True))
    assert got["anchor_region"] == pytest.approx(10.0)  # A is 10 mm left of x = 20
    # AC 20 is 5 under 25; CD 60 is 5 over 55; the coupler point, 90 from C, 35 over.
    assert got["link_mm"] == pytest.approx(5.0 + 5.0 + 35.0)
    assert got["frame_mm"] == pytest.approx(math.hypot(60, 10) - 50.0)


# The global model -----------------------------------------------------------------


def _normalised(task: Task) -> tuple[Task, Frame, np.ndarray]:
    curve = Curve(np.zeros((0, 2)), "t", task)
    frame = Frame.for_curve(curve)
    from linkwright.synthesis.path.fourbar import transform_params

    params = transform_params(KNOWN.params[None], -frame.offset / frame.scale, 1 / frame.scale)[0]
    return task.scaled(frame.offset, frame.scale), frame, params


def test_the_task_model_holds_the_known_four_bar_and_refuses_a_broken_task() -> None:
    """The known four-bar, placed at its targets, is a solution of the task's model with
    e = 0; moved targets, a box it is outside of, or the reverse turning way are not."""
    task, _, params = _normalised(_known_task(link=(15.0, 100.0)))
    points = np.array([t.point for t in task.targets])
    vals = solution_values(params, KNOWN.branch, points)
    # Branch +1 is the "right" configuration (the path synthesis tests' kidney).
    model = build_model(np.zeros((0, 2)), "right", None, e_upper=1.0, task=task, direction=1)
    assert add_solution(model, {**vals, "e": 1e-9}, check_only=True)
    backwards = build_model(np.zeros((0, 2)), "right", None, e_upper=1.0, task=task, direction=-1)
    assert not add_solution(backwards, {**vals, "e": 1e-9}, check_only=True)
    assert task.anchor_region is not None
    narrow = Task(task.targets, True, task.anchor_region * 0.3)
    outside = build_model(np.zeros((0, 2)), "right", None, e_upper=1.0, task=narrow)
    assert not add_solution(outside, {**vals, "e": 1e-9}, check_only=True)


# Solving ----------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["local", "global"])
def test_targets_alone_read_off_a_known_four_bar_are_met(method: str) -> None:
    task = _known_task(link=(10.0, 120.0))
    result = synthesize(
        Curve(np.zeros((0, 2)), "t", task),
        PathSettings(method=method, time_limit_s=15.0, jobs=2),
    )
    rec = result.fourbar.task
    assert rec is not None and rec["met"], rec
    assert result.met_threshold and math.isnan(result.fourbar.Q)
    # The report is the four-bar's own: checked again from the written parameters.
    again = report(task, result.fourbar.params, result.fourbar.branch)
    assert again["met"] and again["worst_ratio"] == pytest.approx(rec["worst_ratio"], abs=1e-6)


def test_without_lp_relaxations_scip_meets_a_known_task() -> None:
    """The targets read off KNOWN, solved without LP relaxations (as the portfolio's first
    runs of a task of targets alone are): SCIP's four-bar meets every constraint of the
    task, as our own measure of it (`Scorer`) counts, in the right configuration turning
    counter-clockwise (an exact answer in 0.1 s of CPU; 1.2 s with LPs)."""
    task, _, _ = _normalised(_known_task(link=(10.0, 120.0)))
    result = solve_global(
        np.zeros((0, 2)), "right", None, 300.0, e_upper=1.0, task=task, direction=1,
        most_s=20.0, cpu_clock=True, lp=False,
    )  # fmt: skip
    assert result.params is not None, result.status
    (violation, worst), _ = Scorer(None, task).best_branch(result.params)
    assert violation == 0.0 and worst <= 1.0


def test_two_jobs_first_models_try_each_configuration_and_turning_way() -> None:
    variants = _variants(_known_task())
    assert sorted(variants) == [("left", -1), ("left", 1), ("right", -1), ("right", 1)]
    # Two jobs run them two by two: each pair has both configurations and both ways.
    for (c0, d0), (c1, d1) in (variants[:2], variants[2:]):
        assert c0 != c1 and d0 != d1
    # Without the order, the crank's way is free: one way, both configurations.
    assert _variants(Task(_known_task().targets)) == [("left", 1), ("right", 1)]


def test_the_gripper_search_stops_at_the_first_answer_that_meets_the_task() -> None:
    """One job, so the models report one by one: the last model run is the first whose
    answer (SCIP's own or, polished as it arrived, the local LM's from it) met the task
    within the threshold, and the models planned after it did not run."""
    result = synthesize(load_curve(GRIPPER), PathSettings(time_limit_s=60.0, jobs=1))
    assert result.met_threshold
    scip = result.fourbar.scip
    assert scip is not None, "the local stage alone met the gripper's task"
    *before, last = scip["models"]
    assert len(scip["models"]) < scip["models_planned"]
    assert last["violation"] == 0.0 and last.get("polish", {"met": True})["met"]
    assert all(m["violation"] != 0.0 or not m["polish"]["met"] for m in before), before
    assert [m["at_s"] for m in scip["models"]] == sorted(m["at_s"] for m in scip["models"])


def test_the_share_of_a_core_is_cpu_over_wall_within_its_bounds() -> None:
    assert cpu_share(0.5, 1.0) == 0.5
    assert cpu_share(1.3, 1.0) == 1.0  # a thread's CPU cannot outrun the wall clock
    assert cpu_share(0.01, 1.0) == CPU_SHARE_FLOOR
    assert cpu_share(0.0, 0.5 * CPU_SHARE_MIN_S) == 1.0  # too short to tell


def test_targets_runs_on_a_quarter_of_a_core_are_a_quarter_as_many() -> None:
    """Each SCIP run of a targets-alone task needs TARGETS_MODEL_S of CPU: at a quarter of
    a core, a quarter as many runs fit, each given four times the wall time."""
    variants, jobs = 2, 2
    left = 40 * variants * TARGETS_MODEL_S / jobs  # 40 runs a model on whole cores
    assert restart_count(left, jobs, variants, 1.0) == 40
    assert restart_count(left, jobs, variants, 0.25) == 10
    assert restart_count(0.1, jobs, variants, 0.25) == 1  # always one run
    assert restart_count(1e4, jobs, variants, 1.0) == TARGETS_RESTARTS


def test_a_targets_search_records_the_share_of_a_core_it_measured() -> None:
    task = _known_task(link=(10.0, 120.0))
    result = synthesize(
        Curve(np.zeros((0, 2)), "t", task),
        PathSettings(method="auto", time_limit_s=4.0, jobs=1, threshold_q=0.0),
    )
    scip = result.fourbar.scip
    assert scip is not None, [a.stage for a in result.attempts]
    # The local stage ran a second on this thread, measured in its own clocks.
    assert CPU_SHARE_FLOOR <= scip["cpu_share"] <= 1.0


def test_a_curve_with_a_target_and_an_anchor_box_is_traced_within_both() -> None:
    """KNOWN's coupler curve with two of its points held to 0.5 mm and the pivots boxed:
    the answer traces the curve (Q < 5 %) and meets every constraint."""
    task = Task(
        _targets_on(KNOWN, [40.0, 200.0], [0.5, 0.5]), False, _box((0.0, -5.0), (80.0, 25.0))
    )
    curve = Curve(KNOWN.coupler_curve(400), "k", task)
    # The search stops when the task is met (about 5 s at load 4-6 on 2 cores, 15.5 s and
    # not met at load 12-18): the limit is the margin a loaded machine needs (load 8: a
    # quarter of a core per process), and costs nothing where it is met sooner.
    result = synthesize(curve, PathSettings(method="auto", time_limit_s=60.0, jobs=2))
    fb = result.fourbar
    assert result.met_threshold and fb.Q < 5.0
    assert fb.task is not None and fb.task["met"]
    inside = report(task, fb.params, fb.branch)["constraints"]
    assert all(r["met"] for r in inside)


def test_an_infeasible_task_is_exit_1_naming_what_cannot_be_met(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Links at most 15 mm cannot reach from the anchor box to the targets 40+ mm away:
    SCIP proves it, and the message names the links, the box and a target, not the
    targets that any four-bar could meet alone. Files are written all the same."""
    src = tmp_path / "task.json"
    save_curve(Curve(np.zeros((0, 2)), "far", _known_task()), src)
    out = tmp_path / "out"
    # 30 s: the explanation gets 30 % of the limit (9 s), and its proof, minimal, 0.35 s on
    # two idle cores, needs several times that at load 8: with 12 s (3.6 s for it) it
    # stopped at two targets at load 11-18. The command ends when the proof does (4-6 s).
    argv = ["path", str(src), "-o", str(out), "--time-limit", "30", "--link-mm", "5,15"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "the task is not met" in err and "SCIP proved" in err
    assert "link_mm (moving links 5-15 mm)" in err and "anchor_region" in err
    record = load_fourbar(out / "fourbar.json")
    assert record.task is not None and not record.task["met"]
    proof = record.task["infeasible"]
    assert proof["proven"] and "link_mm" in proof["groups"] and "anchor_region" in proof["groups"]
    # Minimal: one target is enough with the links and the box.
    assert sum(g.startswith("targets[") for g in proof["groups"]) == 1
    assert (out / "fourbar.png").is_file()


def test_task_options_replace_the_files_and_bad_ones_are_exit_2(tmp_path: Path) -> None:
    src = tmp_path / "task.json"
    save_curve(Curve(np.zeros((0, 2)), "t", _known_task()), src)
    out = tmp_path / "out"
    assert main(["path", str(src), "-o", str(out), "--link-mm", "30,10"]) == 2
    with pytest.raises(SystemExit) as stop:  # argparse's own usage error
        main(["path", str(src), "-o", str(out), "--anchor-box", "1,2,3"])
    assert stop.value.code == 2
    assert main(["path", str(src), "-o", str(out), "--method", "ga"]) == 2
    assert not out.exists()


# With the SCIP restarts alone, each cut off at 0.8 s of wall time over the share of a core
# the search had, the time to the task was heavy-tailed: beside the suite's other worker it
# took 54, 68 and 81 s of its 90 s in three fresh clones' CI (2026-12-24), and 2-44 s on 2
# idle cores, so it ran `alone`. Since each model runs first without LP relaxations (the
# gripper's exact answer in 0.1 s of CPU), it took 6.8 s at load 12-15 and the search 1.4-5.1
# s in 33 runs at load 2-17 (benchmarks/RESULTS.md): it runs with the rest again, its 90 s
# the margin for a loaded machine.
def test_the_gripper_example_meets_its_tolerances_and_draws_the_pair(tmp_path: Path) -> None:
    out = tmp_path / "out"
    src = GRIPPER
    # The search stops when the task is met (2-4 s of search at load 12-17): the limit is
    # the margin for a loaded machine, where each process gets a share of a core.
    assert main(["path", str(src), "-o", str(out), "--time-limit", "90", "--jobs", "2"]) == 0
    fb = load_fourbar(out / "fourbar.json")
    curve = load_curve(src)
    assert curve.task is not None and fb.task is not None and fb.task["met"]
    tight = min(t.tolerance for t in curve.task.targets)
    rows = {r["constraint"]: r for r in fb.task["constraints"]}
    assert rows["targets[3]"]["value_mm"] <= tight
    # Met as the task counts it: SCIP's answers sit on the region's edge, to its tolerance.
    assert rows["in_order"]["met"] and rows["anchor_region"]["met"]
    assert rows["anchor_region"]["slack_mm"] >= -MET_TOLERANCE_MM
    assert (out / "fourbar.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # The four-bar is a linkage the later stages read.
    assert (out / "linkage.json").is_file()
