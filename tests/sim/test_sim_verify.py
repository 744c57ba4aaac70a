"""Physics against our kinematics, collisions, dead centres, torque, and the command line."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
import simcases
from shapely.geometry import LineString, Polygon

from linkwright.cli import main
from linkwright.sim.model import ModelOptions, build_model
from linkwright.sim.servo import SERVOS
from linkwright.sim.verify import VerificationError, VerifySettings, _hold, _tree_qpos, verify
from linkwright.synthesis import hold
from linkwright.synthesis.design import Design, save_design
from linkwright.synthesis.geometry import transform_points
from linkwright.synthesis.kinematics import compile_plan, solve
from linkwright.synthesis.layering import Below, frame_motions, layering_problem, solve_joints
from linkwright.synthesis.linkage import Linkage, chain_linkage, save_linkage
from linkwright.synthesis.motion import simulate_motion
from linkwright.synthesis.stack import FabParams, column_outlines, plan_stack

FAST = VerifySettings(speed_rpm=30.0)


def test_fourbar_trajectory_matches_the_kinematics() -> None:
    linkage = simcases.fourbar()
    result = verify(simcases.fourbar_design(linkage), linkage, FAST)
    rec = result.record
    assert result.passed, result.failures
    assert rec["pose_error"]["max_mm"] < 0.05 and rec["pose_error"]["joint_max_mm"] < 0.05
    assert rec["pose_error"]["max_deg"] < 0.05
    assert rec["loop_closure"]["max_mm"] < 0.05
    # It really moved: out to the last pose angle and back.
    crank = result.trajectory.crank_deg
    assert crank.max() == pytest.approx(150.0, abs=0.5) and crank[-1] == pytest.approx(
        90.0, abs=0.5
    )


def test_slider_crank_trajectory_matches_the_kinematics() -> None:
    linkage = simcases.slider_crank()
    result = verify(simcases.slider_design(linkage), linkage, FAST)
    rec = result.record
    assert result.passed, result.failures
    assert rec["pose_error"]["max_mm"] < 0.05 and rec["pose_error"]["joint_max_mm"] < 0.05
    assert rec["loop_closure"]["max_mm"] < 0.05
    assert result.trajectory.crank_deg.max() == pytest.approx(200.0, abs=0.5)


def _obstacle_across_the_path(linkage: Linkage, design: Design) -> tuple[list[list[float]], float]:
    """A small block where the bed's leading corner is at crank 130 deg, and the crank
    angle at which the bed first touches it, by polygon sweep (0.1 deg steps)."""
    motion = simulate_motion(design, linkage, 0.1)
    world = transform_points(motion.bodies[:, 0], np.asarray(simcases.BED, dtype=float))
    corner = int(np.argmax(np.linalg.norm(world[-1] - world[0], axis=1)))
    at = int(np.searchsorted(motion.crank_deg, 130.0))
    block = simcases.square(world[at, corner], 3.0)
    touching = [
        a
        for a, w in zip(motion.crank_deg, world, strict=True)
        if Polygon(w).intersects(Polygon(block))
    ]
    return block, float(touching[0])


def test_a_fixed_body_across_the_path_is_caught_and_without_it_the_linkage_passes() -> None:
    linkage = simcases.fourbar()
    clear = simcases.fourbar_design(linkage)
    block, expected_deg = _obstacle_across_the_path(linkage, clear)
    assert 100.0 < expected_deg < 130.0  # not at the start: the test means something
    blocked = simcases.fourbar_design(linkage, {"obstacle": block})
    result = verify(blocked, linkage, FAST)
    assert not result.passed
    assert [c.pair for c in result.contacts] == [("bed", "obstacle")]
    assert result.contacts[0].crank_deg == pytest.approx(expected_deg, abs=1.0)
    assert any("bed touches obstacle" in f for f in result.failures)
    assert verify(clear, linkage, FAST).passed


def _square_on_bar(linkage: Linkage, a: str, b: str, along: float) -> list[list[float]]:
    """A 4 mm square on bar a-b, ``along`` of the way from a, half-way through the motion."""
    plan = compile_plan(linkage)
    mid = np.radians(np.mean(linkage.pose_angles_deg[[0, -1]]))
    joints = solve(plan, linkage.xy, np.array([mid])).joints[0, 0]
    pa, pb = joints[linkage.joint_index(a)], joints[linkage.joint_index(b)]
    return simcases.square(pa + along * (pb - pa), 2.0)


def test_a_bodys_own_avoid_regions_hold_only_the_links_on_that_body() -> None:
    """The original tool's per-body linkage_avoidance: the crank (ground and body "top")
    is held to top's regions, the ternary rocker1 (top and "tail") to the shared ones
    only. Each square lies on that link's path, half-way along it (the crank's), or where
    the tail's connector passes too (the rocker's: the connector is the tail's own part)."""
    linkage = simcases.sixbar()
    crank = _square_on_bar(linkage, "q0", "p1", 0.5)
    rocker = _square_on_bar(linkage, "r0", "q1", 0.7)

    def contacts(shared: list[Any], own: dict[str, list[Any]]) -> list[tuple[str, str]]:
        result = verify(simcases.sixbar_design(linkage, shared, own), linkage, FAST)
        return [c.pair for c in result.contacts]

    assert contacts([], {}) == []
    assert contacts([], {"top": [crank]}) == [("crank", "moving_bodies[0].avoid_regions[0]")]
    assert contacts([], {"tail": [crank]}) == []
    assert ("avoid_regions[0]", "rocker1") in contacts([rocker], {})
    own = contacts([], {"tail": [rocker], "top": [rocker]})
    assert own == [("connector:tail@q2", "moving_bodies[1].avoid_regions[0]")]


def _offset(r: float, deg: float) -> list[list[float]]:
    """A 12 mm square centred ``r`` mm from a body's frame origin, at ``deg``."""
    a = np.radians(deg)
    return simcases.square((r * np.cos(a), r * np.sin(a)), 6.0)


def _two_squares(linkage: Linkage, squares: dict[str, Any]) -> tuple[Design, list[Any]]:
    """The six-bar's design with ``squares`` as its bodies, and their outlines, by polygon
    sweep at 0.1 deg: ``(A,)`` pairs (top, tail)."""
    design = simcases.sixbar_design(linkage, [], polygons=squares)
    motion = simulate_motion(design, linkage, 0.1)
    outlines = [
        [Polygon(transform_points(motion.bodies[i, k], np.asarray(squares[b.name])))
         for k, b in enumerate(design.moving_bodies)]
        for i in range(motion.crank_deg.size)
    ]  # fmt: skip
    return design, list(zip(motion.crank_deg, outlines, strict=True))


def test_two_moving_bodies_that_meet_are_caught_where_they_meet() -> None:
    """The six-bar's two bodies, 12 mm squares off their joints: apart at the first pose,
    they overlap 20 deg into the sweep (where they cross neither connector's column, so the
    stack exists). verify names the pair and the crank angle of the first touch, which the
    polygon sweep finds too; moved apart, the same bodies pass."""
    linkage = simcases.sixbar()
    design, sweep = _two_squares(linkage, {"top": _offset(20.0, 90.0), "tail": _offset(50.0, 0.0)})
    assert sweep[0][1][0].distance(sweep[0][1][1]) > 2.0  # apart at the start
    touch = next(a for a, (p, q) in sweep if p.intersects(q))
    result = verify(design, linkage, FAST)
    assert not result.passed
    pairs = [tuple(sorted(c.pair)) for c in result.contacts]
    assert pairs[0] == ("tail", "top")  # first, then the tail runs on into top's column
    assert set(pairs) <= {("tail", "top"), ("connector:top@q1", "tail")}
    assert result.contacts[0].crank_deg == pytest.approx(touch, abs=1.5)
    assert any("tail" in f and "top" in f for f in result.failures), result.failures
    apart = {"top": _offset(20.0, 90.0), "tail": _offset(50.0, 180.0)}
    assert verify(simcases.sixbar_design(linkage, [], polygons=apart), linkage, FAST).passed


def test_bodies_that_collide_so_that_nothing_stacks_are_named_first() -> None:
    """The six-bar's bodies placed to overlap over each other's connector columns: no depth
    ordering exists, and verify says why first: the bodies collide, where (verify sweeps
    at 0.25 deg, so within that of the 0.1 deg polygon sweep's first overlap)."""
    linkage = simcases.sixbar()
    squares = {"top": _offset(20.0, 135.0), "tail": _offset(40.0, 0.0)}
    design, sweep = _two_squares(linkage, squares)
    touch = next(a for a, (p, q) in sweep if p.intersection(q).area > 1e-3)
    with pytest.raises(VerificationError) as error:
        verify(design, linkage, FAST)
    message = str(error.value)
    assert message.startswith("tail and top overlap at crank ")
    angle = float(message.split("overlap at crank ")[1].split(" deg")[0])
    assert angle == pytest.approx(touch, abs=0.3)
    assert "the parts cannot be stacked: no collision-free depth ordering" in message


def _lid_over_the_path(linkage: Linkage, design: Design, gap_mm: float) -> tuple[list, float]:
    """A fixed slab beyond the bed's farthest reach along 120 deg (which it reaches
    mid-motion), ``gap_mm`` past it, and the crank angle there (polygon sweep at 0.01 deg):
    the bed keeps out of the half-plane behind the slab's face, so the two come exactly
    ``gap_mm`` apart, there and nowhere nearer."""
    motion = simulate_motion(design, linkage, 0.01)
    world = transform_points(motion.bodies[:, 0], np.asarray(simcases.BED, dtype=float))
    u = np.array([np.cos(np.radians(120.0)), np.sin(np.radians(120.0))])
    t = np.array([-u[1], u[0]])
    reach = world @ u  # (A, P)
    at = int(np.argmax(reach.max(axis=1)))
    foot = world[at, np.argmax(reach[at])] + gap_mm * u
    lid = [foot - 60 * t, foot + 60 * t, foot + 60 * t + 10 * u, foot - 60 * t + 10 * u]
    return [[float(v) for v in corner] for corner in lid], float(motion.crank_deg[at])


@pytest.mark.parametrize(
    ("apart_mm", "gap_mm", "passes"),
    [(0.45, 0.4, True), (0.35, 0.4, False), (0.45, 0.6, False)],
)
def test_clearance_below_the_printing_gap_fails_naming_pair_angle_and_depth(
    apart_mm: float, gap_mm: float, passes: bool
) -> None:
    """The bed passes under a fixed lid at a known least distance: just above the printing
    gap it passes, just below it (or with a wider gap set) verify fails with the pair, the
    crank angle and the depth of the near miss, and no contact: nothing touches."""
    linkage = simcases.fourbar()
    lid, at_deg = _lid_over_the_path(linkage, simcases.fourbar_design(linkage), apart_mm)
    assert 95.0 < at_deg < 145.0  # mid-motion: the test means something
    design = simcases.fourbar_design(linkage, {"lid": lid})
    stack = plan_stack(design, linkage, FabParams(gap_mm=gap_mm, clearance_mm=0.2))
    assert stack.params.gap_mm == pytest.approx(gap_mm)
    result = verify(design, linkage, FAST, stack)
    near = result.record["clearance"]["below_gap"]
    assert result.contacts == ()
    assert result.record["clearance"]["gap_mm"] == pytest.approx(gap_mm)
    if passes:
        assert result.passed, result.failures
        assert near == []
        assert result.record["clearance"]["min_mm"] == pytest.approx(apart_mm, abs=0.02)
        return
    assert not result.passed
    assert [tuple(n["pair"]) for n in near] == [("bed", "lid")]
    assert near[0]["min_mm"] == pytest.approx(apart_mm, abs=0.02)
    assert near[0]["crank_deg"] == pytest.approx(at_deg, abs=1.0)
    assert near[0]["depth_mm"] == [0.0, stack.params.body_height_mm]
    (failure,) = result.failures
    assert failure.startswith(f"bed and lid come {apart_mm:.2f} mm apart at crank ")
    assert "the bodies' layer" in failure and f"printing gap ({gap_mm:g} mm)" in failure


def test_a_link_through_a_connector_of_a_wrongly_stacked_body_is_caught() -> None:
    """verify simulates the stack it is given. Planned, the six-bar passes; with the plates
    of one "below" constraint of the ordering swapped (a plate now passes under the column
    of the connector it must pass over), MuJoCo finds those two parts touching, at the crank
    angle where the ordering's 2D sweep saw the plate cross the column."""
    linkage = simcases.sixbar()
    design = simcases.sixbar_design(linkage, [])
    stack = plan_stack(design, linkage)
    assert verify(design, linkage, FAST, stack).passed
    problem = layering_problem(design, linkage, FabParams().snapped().layering_settings())
    below = next(
        c
        for c in problem.constraints
        if isinstance(c, Below) and "attachment" in c.reason and "first pose" not in c.reason
    )
    levels = dict(stack.levels)
    levels[below.lower], levels[below.upper] = levels[below.upper], levels[below.lower]
    pins = tuple(  # each pin rises from its lowest plate, as in a planned stack
        replace(pin, components=tuple(sorted(pin.components, key=levels.__getitem__)))
        for pin in stack.pins
    )
    swapped = replace(stack, levels=levels, pins=pins)
    result = verify(design, linkage, FAST, swapped)
    assert not result.passed
    upper = stack.component(below.upper)
    lower = stack.component(below.lower)
    names = {upper.frame if upper.kind == "link" else upper.name, lower.name}
    hits = [c for c in result.contacts if set(c.pair) == names]
    assert hits, (names, [c.pair for c in result.contacts])
    # Where the plate (capsules of half the link width) first reaches the column (its
    # footprint cut to the body, `column_outlines`), by the kinematics at 0.01 deg.
    angles = linkage.pose_angles_deg
    crank = np.arange(angles[0], angles[-1], 0.01)
    joints = solve_joints(linkage, crank)
    motions = frame_motions(linkage, joints, stack.components)
    (ring,) = column_outlines(design, lower, stack.column_radius_mm())
    half = 0.5 * stack.params.link_width_mm

    def moved(frame: str | None, points: np.ndarray, a: int) -> np.ndarray:
        tx, ty, dt = motions[frame][a]
        c, s = np.cos(dt), np.sin(dt)
        return points @ np.array([[c, s], [-s, c]]) + [tx, ty]

    touching = np.array(
        [
            any(
                LineString(moved(upper.frame, np.stack([seg.a, seg.b]), a)).distance(
                    Polygon(moved(lower.frame, ring, a))
                )
                < half
                for seg in upper.segments
            )
            for a in range(crank.size)
        ]
    )
    assert touching.any() and not touching[0]
    assert hits[0].crank_deg == pytest.approx(float(crank[np.argmax(touching)]), abs=1.0)


def test_a_crank_driven_past_the_dead_centre_is_reported() -> None:
    # Crank 70, coupler 53.9, rocker 94.9, ground 80 mm: the coupler is the shortest link
    # (a double rocker), so the crank stops where coupler and rocker line up.
    xy = {"q0": [0.0, 0.0], "r0": [80.0, 0.0], "p1": [0.0, 70.0], "q1": [50.0, 90.0]}
    probe = chain_linkage(xy, ["bed"], pose_angles_deg=[90.0, 100.0])
    sweep = np.arange(90.0, 270.0, 0.05)
    valid = solve(compile_plan(probe), probe.xy, np.radians(sweep)).valid[0]
    limit = float(sweep[np.argmin(valid)] - 0.05)
    assert 95.0 < limit < 260.0
    linkage = chain_linkage(xy, ["bed"], pose_angles_deg=[90.0, limit + 15.0])
    bed = [[0, 0], [20, 0], [20, 10], [0, 10]]
    design = simcases.design_for(linkage, "bed", bed, simcases.Pose(0.0, 70.0, 0.0))
    result = verify(design, linkage, FAST)
    dead = result.record["dead_centre"]
    assert dead is not None and dead["joint"] == "q1"
    assert dead["crank_deg"] == pytest.approx(limit, abs=0.1)
    assert not result.passed and "dead centre" in result.failures[0]
    # The physics agrees: the crank never gets past the lock.
    assert result.trajectory.crank_deg.max() < limit + 1.0


def test_forward_torque_agrees_with_inverse_dynamics_and_with_virtual_work() -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    result = verify(design, linkage, VerifySettings(speed_rpm=20.0, payloads_g={"bed": 200.0}))
    torque = result.record["torque"]
    assert torque["inverse_agreement"] < 0.05
    # Independent of mj_inverse: at rest the servo holds dV/dtheta, the slope of the
    # potential energy sum(m g y) along the kinematic path.
    tr = result.trajectory
    # Settled at the turn-around: the last sample of the rest at the last pose angle.
    i = int(np.flatnonzero(tr.crank_ref_deg == tr.crank_ref_deg.max())[-1])
    m = result.built.model
    plan = compile_plan(linkage)
    theta = np.radians(tr.crank_deg[i] + np.array([-0.01, 0.01]))
    joints = solve(plan, linkage.xy, theta).joints[0]
    qpos = _tree_qpos(linkage, plan, result.built, joints)
    d = mujoco.MjData(m)
    energy = []
    for q in qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        energy.append(float(np.sum(m.body_mass * 9.81 * d.xipos[:, 1])))
    static = (energy[1] - energy[0]) / (theta[1] - theta[0])
    assert abs(static) > 0.01  # the payload makes gravity matter
    assert tr.torque_nm[i] == pytest.approx(static, rel=0.02)


def test_a_payload_beyond_the_servo_rating_fails_with_that_reason() -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    light = verify(design, linkage, VerifySettings(servo="xl430-w250", speed_rpm=30.0))
    assert light.passed, light.failures
    heavy = verify(
        design,
        linkage,
        VerifySettings(servo="xl430-w250", speed_rpm=30.0, payloads_g={"bed": 4000.0}),
    )
    assert not heavy.passed
    assert any("safety factor 2 the xl430-w250" in f for f in heavy.failures), heavy.failures
    peak = heavy.record["torque"]["peak_Nm"]
    assert peak > 0.75
    # The advice names the weakest known servo that carries the peak at the safety factor.
    carries = [s for s in SERVOS.values() if s.stall_torque_nm / 2 >= peak]
    weakest = min(carries, key=lambda s: s.stall_torque_nm)
    advice = f"try --servo {weakest.name} (allows {weakest.stall_torque_nm / 2:.2f} N m)"
    assert any(advice in f for f in heavy.failures), heavy.failures
    stronger = verify(
        design,
        linkage,
        VerifySettings(servo=weakest.name, speed_rpm=30.0, payloads_g={"bed": 4000.0}),
    )
    assert not any("N m stall) allows" in f for f in stronger.failures), stronger.failures


def test_the_advice_names_no_servo_when_none_is_stronger() -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    strongest = max(SERVOS.values(), key=lambda s: s.stall_torque_nm)
    # a safety factor that no servo's stall torque can meet for this payload
    settings = VerifySettings(
        servo=strongest.name, speed_rpm=30.0, payloads_g={"bed": 4000.0}, safety_factor=100.0
    )
    result = verify(design, linkage, settings)
    torque = [f for f in result.failures if "N m stall) allows" in f]
    assert torque and "--servo" not in torque[0], result.failures


def test_cli_writes_the_record_and_rereads_the_design(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    save_linkage(linkage, tmp_path / "linkage.json")
    save_design(design, tmp_path / "design.json")
    assert main(["verify", str(tmp_path), "--no-render", "--speed-rpm", "30"]) == 0
    record = json.loads((tmp_path / "verify.json").read_text())
    assert record["passed"] is True
    assert len(record["torque"]["crank_deg"]) == len(record["torque"]["torque_Nm"]) > 10
    for name in ("model.xml", "torque.png", "clearance.png"):
        assert (tmp_path / name).stat().st_size > 0
    # A user adds an obstacle to OUT/design.json and reruns: the new answer, exit 1.
    block, _ = _obstacle_across_the_path(linkage, design)
    data = json.loads((tmp_path / "design.json").read_text())
    data["fixed_bodies"].append({"name": "obstacle", "polygon": block})
    (tmp_path / "design.json").write_text(json.dumps(data))
    capsys.readouterr()
    assert main(["verify", str(tmp_path), "--no-render", "--speed-rpm", "30"]) == 1
    assert "bed touches obstacle" in capsys.readouterr().err
    assert json.loads((tmp_path / "verify.json").read_text())["passed"] is False


def test_a_linkage_that_does_not_carry_the_designs_bodies_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """verify reads the folder through the one stage reader, which checks the linkage
    against the design (it did not: a linkage of another design was simulated)."""
    linkage = simcases.fourbar()
    save_linkage(linkage, tmp_path / "linkage.json")
    design = simcases.design_for(linkage, "sofa", simcases.BED, simcases.BED_POSE)
    save_design(design, tmp_path / "design.json")
    assert main(["verify", str(tmp_path), "--no-render"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'linkage.json'}" in err and "sofa" in err
    assert not (tmp_path / "verify.json").exists()


def test_cli_rejects_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    linkage = simcases.fourbar()
    save_linkage(linkage, tmp_path / "linkage.json")
    save_design(simcases.fourbar_design(linkage), tmp_path / "design.json")
    assert main(["verify", str(tmp_path), "--payload", "bed"]) == 2
    assert "--payload" in capsys.readouterr().err
    assert main(["verify", str(tmp_path), "--speed-rpm", "90"]) == 2
    assert "no-load speed" in capsys.readouterr().err
    # One number must not ask for a simulation without end (1e-300 rpm), nor overflow.
    for option, value, reason in (
        ("--speed-rpm", "1e-300", "s of motion to simulate, more than 600 s"),
        ("--safety-factor", "1e308", r"--safety-factor: must be in [1, 100]"),
        ("--payload", "bed=1e308", "0 < GRAMS <= 1e+06"),
    ):
        assert main(["verify", str(tmp_path), "--no-render", option, value]) == 2
        assert reason in capsys.readouterr().err
    assert not (tmp_path / "verify.json").exists()


def test_render_writes_an_animated_gif(tmp_path: Path) -> None:
    from PIL import Image

    from linkwright.sim.render import RenderError, render_animation

    linkage = simcases.fourbar()
    result = verify(simcases.fourbar_design(linkage), linkage, FAST)
    try:
        path = render_animation(result, tmp_path / "a.gif", frames=4)
    except RenderError as exc:
        pytest.skip(str(exc))
    with Image.open(path) as gif:
        assert gif.n_frames == 4
        first = np.asarray(gif.convert("RGB"))
        gif.seek(2)
        middle = np.asarray(gif.convert("RGB"))
    assert first.std() > 5 and np.abs(first.astype(int) - middle).sum() > 0  # not blank, it moves
    # Large enough to read in the report, on a light background (the corners show none of it).
    assert first.shape[:2] == (720, 960)
    assert all(first[y, x].min() > 240 for y in (0, -1) for x in (0, -1)), first[0, 0]


def test_the_printing_gap_and_the_transmission_are_judged_over_the_motion_as_planned() -> None:
    """The servo runs the crank a little past a pose as it stops; the gap is judged from
    the first pose to the last (the range synth's depth ordering sweeps), so a sample
    past either end measures no clearance, and the least clearance lies within it."""
    linkage = simcases.fourbar()
    result = verify(simcases.fourbar_design(linkage), linkage, FAST)
    tr, motion = result.trajectory, result.record["motion"]
    lo, hi = sorted((motion["crank_first_deg"], motion["crank_last_deg"]))
    outside = (tr.crank_deg < lo - 1e-6) | (tr.crank_deg > hi + 1e-6)
    assert np.all(np.isinf(tr.clearance_mm[outside]))
    assert np.isfinite(tr.clearance_mm[~outside]).any()
    least = result.record["clearance"]
    assert least["min_mm"] is not None and lo - 1e-6 <= least["crank_deg"] <= hi + 1e-6
    # The transmission angle too, though the plot shows it all the way.
    worst = result.record["transmission"]
    assert lo - 1e-6 <= worst["crank_deg"] <= hi + 1e-6
    assert np.isfinite(tr.transmission_deg[outside]).all()


@pytest.mark.parametrize("crank_mm", [12.0, 15.0])
def test_the_servo_hub_is_judged_against_the_parts_on_the_cranks_tip_pin(crank_mm: float) -> None:
    """The crank and the plate share the crank's tip pin, so the model never lets them
    collide; the hub is a body of its own on the crank, so it is judged against the tip
    pin's snap cap. Its ring (10.75 mm) and the cap (2.6 mm) meet 1.35 mm deep on a 12 mm
    crank, as fabricate's solids do (synth's stack leaves the hub off there), and stand
    1.65 mm apart on a 15 mm one."""
    from tests.conftest import plate_problem

    xy = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [0.0, crank_mm], "q1": [110.0, 90.0]}
    design, linkage = plate_problem(xy, [120.0, 150.0])
    stack = replace(plan_stack(design, linkage), servo_hub=True)
    result = verify(design, linkage, FAST, stack)
    hub = stack.params.hub_radius_mm - 0.5 + stack.params.cap_radius_mm
    if crank_mm < hub:
        (contact,) = result.record["contacts"]
        assert contact["pair"] == ["crank", "pin p1"]
        assert contact["depth_mm"] == pytest.approx(hub - crank_mm, abs=0.02)
        assert not result.passed
    else:
        assert result.passed, result.failures
        assert result.record["clearance"]["below_gap"] == []
        assert result.record["clearance"]["min_mm"] == pytest.approx(crank_mm - hub, abs=0.02)


def _turned_run(design: Design, linkage: Linkage, turn_rad: float) -> tuple[Any, ...]:
    """The model, and a run of it along our kinematics (MuJoCo's own forward kinematics of
    the tree, at five crank angles) with the bed's link turned ``turn_rad`` about its tree
    pin: the arguments of `_pose_errors`."""
    from linkwright.sim.model import build_model
    from linkwright.sim.verify import _Run

    built = build_model(design, linkage)
    plan = compile_plan(linkage)
    crank = np.radians(np.linspace(90.0, 150.0, 5))
    kin = solve(plan, linkage.xy, crank).joints[0]
    q = _tree_qpos(linkage, plan, built, kin)
    m = built.model
    hinge = next(tj for tj in built.tree if tj.child == "bed")
    q[:, m.joint(hinge.name).qposadr[0]] += turn_rad
    d = mujoco.MjData(m)
    xpos, angle = [], []
    for row in q:
        d.qpos[:] = row
        mujoco.mj_kinematics(m, d)
        xpos.append(d.xpos.copy())
        angle.append(np.arctan2(d.xmat[:, 3], d.xmat[:, 0]))
    t = len(crank)
    run = _Run(
        time_s=np.zeros(t),
        qpos=q,
        qvel=np.zeros_like(q),
        qacc=np.zeros_like(q),
        ref_rad=np.zeros(t),
        torque_nm=np.zeros(t),
        site_xpos=np.zeros((t, m.nsite, 3)),
        body_xpos=np.array(xpos),
        body_angle=np.array(angle),
        clearance_m=np.full(t, np.inf),
        clearance_pair=np.full((t, 2), -1),
        contacts={},
    )
    return design, linkage, plan, built, run, kin, np.ones(t, dtype=bool)


@pytest.mark.parametrize("origin_mm", [0.0, 500.0])
def test_a_bodys_stray_is_measured_at_its_pins_wherever_its_frame_lies(origin_mm: float) -> None:
    """A body turned by 1e-4 rad about one of its two pins, 76.2 mm apart, strays by 2 x
    76.2 sin(0.5e-4) = 7.6 um at the other, and that is the figure, whether the design draws
    the body's frame on it or 500 mm away (where the frame's origin moves 50 um); the angle
    is reported as it is. dump_truck at seed 2 was failed for 0.011 deg, which on its body's
    pins 8.06 mm apart was 1.5 um: a tenth of a printed pin's play is 10 um at the pins."""
    from linkwright.sim.verify import _pose_errors

    linkage = simcases.fourbar()
    bed = (np.asarray(simcases.BED) - [origin_mm, 0.0]).tolist()
    first = replace(simcases.BED_POSE, x_mm=simcases.BED_POSE.x_mm + origin_mm)
    design = simcases.design_for(linkage, "bed", bed, first, {"floor": simcases.FLOOR})
    spacing = float(np.hypot(*(linkage.xy[linkage.joint_index("q1")] - linkage.xy[2])))
    assert spacing == pytest.approx(76.16, abs=0.01)
    turn = 1e-4
    stray_mm, stray_deg = _pose_errors(*_turned_run(design, linkage, turn))
    assert stray_mm == pytest.approx(2 * spacing * np.sin(0.5 * turn), rel=1e-6)
    assert stray_deg == pytest.approx(np.degrees(turn), rel=1e-6)
    assert _pose_errors(*_turned_run(design, linkage, 0.0))[0] < 1e-9


def test_the_bodies_stray_by_the_loop_closures_give_which_the_timestep_sets(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What verify measures as the bodies' stray is MuJoCo's: a loop closure is a stiff
    spring whose time constant is two timesteps, so halving the timestep quarters it (the
    four-bar's 0.075 um to 0.019 um; dump_truck's at seed 2, 1.5 um to 0.38 um and 0.094 um
    at a quarter). A model that disagreed with the kinematics would not converge so."""
    import linkwright.sim.model as model

    strays = []
    for dt in (model.TIMESTEP_S, 0.5 * model.TIMESTEP_S):
        monkeypatch.setattr(model, "TIMESTEP_S", dt)
        linkage = simcases.fourbar()
        result = verify(simcases.fourbar_design(linkage), linkage, FAST)
        assert result.passed, result.failures
        strays.append(result.record["pose_error"]["max_mm"])
    assert 0.0 < strays[0] < 1e-3
    assert strays[1] == pytest.approx(strays[0] / 4, rel=0.15)


def test_a_stray_beyond_the_tolerance_at_the_step_is_judged_at_a_finer_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The stray is the simulation's own error, a quarter at half the step (the test
    above): with a tolerance between the four-bar's strays at 0.5 ms and at 0.25 ms, the
    check at the 0.5 ms step alone fails a sound linkage, and verify passes it at 0.25 ms.
    With a tolerance no step reaches, it still fails, at the finest step tried."""
    import linkwright.sim.model as model
    import linkwright.sim.verify as verify_module

    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    coarse = verify(design, linkage, FAST).record["pose_error"]["max_mm"]
    monkeypatch.setattr(verify_module, "MAX_STEP_REFINEMENTS", 0)  # the old check
    monkeypatch.setattr(verify_module, "POSE_TOL_MM", 0.5 * coarse)
    old = verify(design, linkage, FAST)
    assert not old.passed and "stray from the kinematics" in old.failures[0]
    monkeypatch.setattr(verify_module, "MAX_STEP_REFINEMENTS", 2)
    new = verify(design, linkage, FAST)
    assert new.passed, new.failures
    assert new.record["model"]["timesteps_tried_s"] == [model.TIMESTEP_S, 0.5 * model.TIMESTEP_S]
    assert new.record["model"]["timestep_s"] == 0.5 * model.TIMESTEP_S
    assert new.record["pose_error"]["max_mm"] == pytest.approx(coarse / 4, rel=0.15)

    monkeypatch.setattr(verify_module, "POSE_TOL_MM", 1e-3 * coarse)
    unreachable = verify(design, linkage, FAST)
    assert not unreachable.passed and "stray from the kinematics" in unreachable.failures[0]
    assert unreachable.record["model"]["timestep_s"] == 0.25 * model.TIMESTEP_S


def test_a_stray_that_no_step_resolves_is_judged_after_one_finer_step(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A MuJoCo model of the four-bar with its rocker's ground pin 0.05 mm off strays from
    the kinematics of the four-bar as drawn by the same at every step: half the step takes
    off nothing, so verify stops there and fails, without a third run."""
    import linkwright.sim.model as model
    import linkwright.sim.verify as verify_module

    linkage = simcases.fourbar()
    design = simcases.fourbar_design(linkage)
    moved = chain_linkage(
        {**simcases.FOURBAR_XY, "r0": [80.05, 0.0]}, ["bed"], pose_angles_deg=[90.0, 150.0]
    )
    build = verify_module.build_model
    monkeypatch.setattr(
        verify_module, "build_model", lambda design, _, options: build(design, moved, options)
    )
    result = verify(design, linkage, FAST, plan_stack(design, moved))
    assert not result.passed and "stray from the kinematics" in result.failures[0]
    assert result.record["pose_error"]["max_mm"] > 0.02
    assert result.record["model"]["timesteps_tried_s"] == [
        model.TIMESTEP_S,
        0.5 * model.TIMESTEP_S,
    ]


def _potential_slope(result: Any, linkage: Linkage, crank_deg: float) -> float:
    """dV/dtheta [N m] of gravity's potential sum(m g y) along our kinematics' path at
    ``crank_deg``, by central differences: the torque that holds the crank there at rest."""
    m = result.built.model
    plan = compile_plan(linkage)
    theta = np.radians(crank_deg + np.array([-0.01, 0.01]))
    joints = solve(plan, linkage.xy, theta).joints[0]
    d = mujoco.MjData(m)
    energy = []
    for q in _tree_qpos(linkage, plan, result.built, joints):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        energy.append(float(np.sum(m.body_mass * 9.81 * d.xipos[:, 1])))
    return (energy[1] - energy[0]) / (theta[1] - theta[0])


@pytest.mark.parametrize(
    ("case", "tolerance"),
    [("fourbar", 0.05), ("slider_crank", 0.2)],
)
def test_the_searchs_holding_torque_is_verifys_within_what_it_leaves_unweighed(
    case: str, tolerance: float
) -> None:
    """The search weighs a linkage's bodies and link plates from the design alone
    (`synthesis.hold`); verify weighs the printed model, pins, caps, columns and the hub
    with them. On the four-bar, whose bed carries most of the load, the two torques at the
    pose angles agree within 5% of the larger; on the slider-crank, whose carriage the
    search does not weigh, within 20%. Both go through one rule (`hold.held_short`)."""
    linkage = getattr(simcases, case)()
    design = (
        simcases.fourbar_design(linkage) if case == "fourbar" else simcases.slider_design(linkage)
    )
    built = build_model(design, linkage, ModelOptions())
    servo = SERVOS["xm430-w350"]
    simulated = _hold(linkage, compile_plan(linkage), built, servo)
    searched = hold.linkage_hold(design, linkage, servo.kp_nm_per_rad)
    torque = np.array(simulated["torque_Nm"])
    assert np.abs(searched.torque_nm[0] - torque).max() <= tolerance * np.abs(torque).max()
    assert [bool(f) for f in searched.failing[0]] == [
        i in simulated["failing"] for i in range(torque.size)
    ]


def test_a_crank_that_turns_too_little_for_its_load_cannot_hold_the_poses() -> None:
    """A servo's position loop holds the crank short of its goal by torque / kp. The
    four-bar with 1 kg on its bed, over its 60 deg turn, is held up to 0.56 deg short: it
    passes. Over the last 4 deg of that turn the same load leaves it short by a seventh of
    the turn, and it fails, naming the pose, though the tracking check (5 deg) and the
    torque pass it: the bed would stand a seventh of the way back to the other pose. The
    holding torque is gravity's dV/dtheta along our kinematics."""
    heavy = VerifySettings(payloads_g={"bed": 1000.0})
    full = simcases.fourbar()
    result = verify(simcases.fourbar_design(full), full, heavy)
    assert result.passed, result.failures
    hold = result.record["hold"]
    for angle, torque in zip(full.pose_angles_deg, hold["torque_Nm"], strict=True):
        assert torque == pytest.approx(_potential_slope(result, full, float(angle)), rel=1e-3)
    kp = SERVOS["xm430-w350"].kp_nm_per_rad
    assert hold["sag_deg"][1] == pytest.approx(np.degrees(abs(hold["torque_Nm"][1]) / kp), abs=1e-4)
    assert 0.3 < max(hold["sag_deg"]) < 0.1 * 60.0

    # The same four-bar, redrawn at crank 146 deg, turning to 150.
    plan = compile_plan(full)
    at = solve(plan, full.xy, np.radians([146.0])).joints[0, 0]
    short = chain_linkage(
        {name: at[j].tolist() for j, name in enumerate(plan.joint_names)},
        ["bed"],
        pose_angles_deg=[146.0, 150.0],
    )
    bed = simcases.fourbar_design(simcases.fourbar((90.0, 146.0))).moving_bodies[0]
    design = simcases.design_for(
        short, "bed", simcases.BED, bed.poses[1], {"floor": simcases.FLOOR}
    )
    result = verify(design, short, heavy)
    assert not result.passed
    assert len(result.failures) == 1, result.failures
    assert "the servo cannot hold pose" in result.failures[0]
    assert "4.00 deg turn" in result.failures[0]
    assert result.record["motion"]["max_lag_deg"] < 5.0
    assert result.record["torque"]["peak_Nm"] < result.record["torque"]["allowed_Nm"]

    # Every servo linkwright knows has that gain: where the crank cannot hold its poses, the
    # torque's failure advises no stronger one.
    result = verify(design, short, VerifySettings(servo="xl430-w250", payloads_g={"bed": 5000.0}))
    torque = next(f for f in result.failures if "N m stall) allows" in f)
    assert "--servo" not in torque and any("cannot hold" in f for f in result.failures)
