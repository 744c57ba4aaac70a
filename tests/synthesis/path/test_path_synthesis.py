"""Path synthesis: Q, sampling, the SCIP model, the solvers and `linkwright path`.

Curves are made here from known four-bars, so the exact answer is known.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from linkwright.cli import main
from linkwright.synthesis.design import parse_design
from linkwright.synthesis.kinematics import compile_plan, solve
from linkwright.synthesis.linkage import load_linkage
from linkwright.synthesis.motion import simulate_motion
from linkwright.synthesis.path.curve import Curve, save_curve
from linkwright.synthesis.path.fourbar import (
    FourBar,
    grashof_margins,
    parse_fourbar,
    transform_params,
)
from linkwright.synthesis.path.metric import q_percent
from linkwright.synthesis.path.portfolio import PathSettings, proven_bound, synthesize
from linkwright.synthesis.path.sampling import (
    feature_indices,
    feature_samples,
    squared_exterior_angles,
)
from linkwright.synthesis.path.scip_model import (
    AREA_TOLERANCE,
    CONFIGURATIONS,
    add_solution,
    build_model,
    solution_values,
    solve_global,
)
from tests.signals import STOP_BOUND_S, STOPS, stop_after

# Two crank-rockers of different character: a kidney with a near-cusp, a smooth oval.
KIDNEY = FourBar.from_params([0.0, 0.0, 3.0, 0.5, 1.0, 2.5, 3.0, 4.5], 1)
OVAL = FourBar.from_params([-1.0, 0.5, 2.0, -1.0, 0.8, 3.0, 2.6, 1.2], -1)
# A general four-bar: its coupler point 2 units off the line C-D (a coupler triangle).
TRIANGLE = FourBar.from_params([0.0, 0.0, 3.0, 0.5, 1.0, 2.5, 3.0, 1.5, 2.0], 1)


def _mm(fb: FourBar, scale: float = 20.0, offset: tuple[float, float] = (7.0, -3.0)) -> Curve:
    """The coupler curve of ``fb`` scaled to mm, as an input curve."""
    return Curve(fb.coupler_curve(400) * scale + np.array(offset))


# Q ---------------------------------------------------------------------------


def test_q_is_zero_on_identical_curves_and_grows_with_displacement() -> None:
    pts = KIDNEY.coupler_curve(500)
    assert q_percent(pts, pts) < 1e-9
    size = float(np.max(np.ptp(pts, axis=0)))
    qs = [q_percent(pts, pts + np.array([dx, 0.0])) for dx in (0.01, 0.05, 0.2)]
    assert qs[0] < qs[1] < qs[2]
    # A rigid shift by dx is at most dx away everywhere: Q <= 100 dx / size.
    assert qs[1] <= 100 * 0.05 / size + 1e-9
    assert qs[1] > 0.5 * 100 * 0.05 / size


# Sampling --------------------------------------------------------------------


def test_features_found_at_sharp_corners_of_a_rounded_triangle() -> None:
    t = np.linspace(0, 2 * np.pi, 900, endpoint=False)
    # A circle with three sharp bumps, at angles 0, 120 and 240 degrees.
    r = 1.0 + 0.25 * np.clip(np.cos(3 * t), 0.0, None) ** 20
    pts = np.stack([r * np.cos(t), r * np.sin(t)], -1)
    th = squared_exterior_angles(pts)
    feats = feature_indices(th, 50)
    assert len(feats) == 3
    assert np.allclose(np.sort(t[feats]), [0, 2 * np.pi / 3, 4 * np.pi / 3], atol=0.05)
    samples = feature_samples(pts, 6)
    assert samples.shape == (6, 2)


def test_a_curve_without_features_is_sampled_uniformly_from_its_sharpest_point() -> None:
    t = np.linspace(0, 2 * np.pi, 800, endpoint=False)
    ellipse = np.stack([1.3 * np.cos(t + 0.3), np.sin(t + 0.3)], -1)
    assert feature_indices(squared_exterior_angles(ellipse), 10).size == 0
    samples = feature_samples(ellipse, 4)
    assert samples.shape == (4, 2)
    # One sample at an end of the major axis, the rest evenly spaced: the four
    # ends of both axes.
    assert np.min(np.abs(np.abs(samples[:, 0]) - 1.3)) < 0.01
    assert np.allclose(np.sort(np.abs(samples[:, 0])), [0, 0, 1.3, 1.3], atol=0.05)


# The four-bar model ------------------------------------------------------------


def test_coupler_points_agree_with_the_linkage_kinematics() -> None:
    angles_deg = np.linspace(0.0, 360.0, 37)
    linkage = KIDNEY.to_linkage()
    conf = solve(compile_plan(linkage), linkage.xy, np.radians(angles_deg))
    assert conf.valid.all()
    ours = KIDNEY.points(np.radians(angles_deg))
    names = linkage.joint_names
    assert np.allclose(conf.joints[0, :, names.index("p1")], ours.C[0], atol=1e-9)
    assert np.allclose(conf.joints[0, :, names.index("q1")], ours.D[0], atol=1e-9)


def test_a_general_coupler_point_keeps_its_place_on_the_coupler() -> None:
    """E stays at (CE along C -> D, CE_normal to its left) in the coupler's frame, and the
    linkage and design made from the four-bar carry the coupler body on that point."""
    conf = TRIANGLE.points(np.linspace(0.0, 2 * np.pi, 37))
    along = conf.D[0] - conf.C[0]
    rel = conf.E[0] - conf.C[0]
    cd = np.hypot(*along.T)
    assert np.allclose(cd, TRIANGLE.CD)
    assert np.allclose(np.sum(rel * along, axis=1) / cd, TRIANGLE.CE)
    assert np.allclose((along[:, 0] * rel[:, 1] - along[:, 1] * rel[:, 0]) / cd, 2.0)
    # The one Linkage model moves the coupler body's frame origin along E's curve.
    linkage = TRIANGLE.to_linkage()
    poses = linkage.achieved_poses["coupler"]
    e = TRIANGLE.points(np.radians(linkage.pose_angles_deg)).E[0]
    assert np.allclose([[p.x_mm, p.y_mm] for p in poses], e, atol=1e-9)
    design = parse_design(TRIANGLE.design_json("triangle"), "design")
    assert simulate_motion(design, linkage).bodies.shape[1] == 1
    # fourbar.json keeps it; one without CE_normal is collinear.
    again = parse_fourbar(json.loads(json.dumps(TRIANGLE.to_json())), "fourbar.json")
    assert again.CE_normal == 2.0 and again.coupler == "general"
    old = {k: v for k, v in KIDNEY.to_json().items() if k != "CE_normal"}
    assert parse_fourbar(old, "fourbar.json").coupler == "collinear"
    # Scaled with the curve: the offset is a length too.
    world = transform_params(TRIANGLE.params[None], [5.0, 1.0], 10.0)[0]
    assert world[8] == pytest.approx(20.0)


def test_the_general_search_matches_a_general_four_bars_curve() -> None:
    curve = _mm(TRIANGLE)
    res = synthesize(curve, PathSettings("local", 4.0, 1.0, coupler="general"))
    assert res.fourbar.Q < 1.0
    assert q_percent(curve.points, res.fourbar.coupler_curve(2000)) < 1.05
    both = synthesize(curve, PathSettings("local", 4.0, 1.0, coupler="auto"))
    assert both.fourbar.Q < 1.0
    with pytest.raises(ValueError, match="coupler must be one of"):
        synthesize(curve, PathSettings("local", 1.0, coupler="elsewhere"))


# The SCIP model ----------------------------------------------------------------


def _own_points(fb: FourBar, n: int) -> tuple[np.ndarray, np.ndarray]:
    crank = np.linspace(0.3, 0.3 + 2 * np.pi, n, endpoint=False)
    return fb.points(crank).E[0], crank


def _solve_fixed(model_and_vals: tuple[object, dict[object, float]]) -> str:
    pm, vals = model_and_vals
    m = pm.model  # type: ignore[attr-defined]
    for key, var in pm.var.items():  # type: ignore[attr-defined]
        m.chgVarLb(var, vals[key])
        m.chgVarUb(var, vals[key])
    m.setParam("limits/time", 10.0)
    m.optimize()
    return str(m.getStatus())


def test_scip_model_is_feasible_with_zero_error_at_a_four_bars_own_points() -> None:
    targets, crank = _own_points(KIDNEY, 5)
    area = abs(Curve(KIDNEY.coupler_curve(4000)).signed_area())
    vals = solution_values(KIDNEY.params, KIDNEY.branch, targets, crank)
    assert vals["e"] < 1e-20
    # Branch +1 puts E right of BC: constraint (2), the "right" configuration.
    assert add_solution(build_model(targets, "right", area), vals, check_only=True)
    assert not add_solution(build_model(targets, "left", area), vals, check_only=True)
    pm = build_model(targets, "right", area)
    assert _solve_fixed((pm, vals)) == "optimal"
    assert abs(pm.model.getObjVal()) < 1e-9


def test_the_general_scip_model_holds_a_general_four_bar_and_finds_one() -> None:
    """The general model admits a coupler triangle at its own points with e = 0, which
    the collinear model cannot hold; solved from nothing it finds a general four-bar as
    good, its bound at most its error."""
    targets, crank = _own_points(TRIANGLE, 5)
    vals = solution_values(TRIANGLE.params, TRIANGLE.branch, targets, crank)
    assert vals["e"] < 1e-20
    fits = {
        c: add_solution(build_model(targets, c, None, general=True), vals, check_only=True)
        for c in CONFIGURATIONS
    }
    assert any(fits.values())
    configuration = next(c for c, ok in fits.items() if ok)
    collinear = solution_values(TRIANGLE.params[:8], TRIANGLE.branch, targets, crank)
    assert collinear["e"] > 1e-3  # on the line C-D, E misses its own points
    found = solve_global(targets, configuration, None, 10.0, general=True)
    assert found.params is not None and found.params.shape == (9,)
    assert found.status == "optimal"
    assert found.e < 1e-6 and found.bound <= found.e + 1e-9
    # Its answer puts a coupler point at each of the five (the model, like the paper's,
    # lets each point pick its assembly branch: Q on the whole turn scores that).
    vals = solution_values(found.params, int(found.extra["branch"]), targets)
    assert vals["e"] < 0.1


def test_scip_model_rejects_a_four_bar_inside_the_grashof_security_margin() -> None:
    # Shrink BD until CD + BD - AC - AB = 0.05: still a crank-rocker, but inside s = 0.1.
    p = KIDNEY.params.copy()
    ab = float(np.hypot(*(KIDNEY.A - KIDNEY.B)))
    p[5] = ab + p[4] - p[6] + 0.05
    assert 0.0 < float(grashof_margins(p[None], 0.0)[0, 3]) < 0.1
    fb = FourBar.from_params(p, 1)
    targets, crank = _own_points(fb, 5)
    assert fb.points(crank).valid.all()
    area = abs(Curve(fb.coupler_curve(4000)).signed_area())
    vals = solution_values(fb.params, 1, targets, crank)
    assert not add_solution(build_model(targets, "right", area), vals, check_only=True)
    assert _solve_fixed((build_model(targets, "right", area), vals)) == "infeasible"
    # The same mechanism passes with a smaller security constant: the margin is the cause.
    assert add_solution(build_model(targets, "right", area, security=0.01), vals, check_only=True)


def test_scip_finds_a_known_optimum_from_nothing_and_proves_it() -> None:
    """Six points of the kidney's own coupler curve: the optimum of e is 0 (the kidney is
    one answer). Without a warm start SCIP must reach it, prove it (its dual bound meets
    the found value) and return a four-bar whose coupler curve passes through the points."""
    targets, _ = _own_points(KIDNEY, 6)
    area = abs(Curve(KIDNEY.coupler_curve(4000)).signed_area())
    result = solve_global(targets, "right", area, time_limit_s=60.0)
    assert result.status == "optimal" and not result.warm_started
    assert result.params is not None and abs(result.e) < 1e-6
    assert result.bound <= result.e + 1e-9 and result.bound > -1e-6  # the gap is closed
    found = FourBar.from_params(result.params, int(result.extra["branch"]))
    curve = found.coupler_curve(20_000)
    gaps = np.min(np.linalg.norm(curve[None, :, :] - targets[:, None, :], axis=-1), axis=1)
    assert np.all(gaps < 2e-3), gaps  # a 4-unit curve: within 0.05 %
    assert found.points(np.linspace(0, 2 * np.pi, 360)).valid.all()  # a crank: a whole turn


def test_the_area_band_admits_the_curves_own_area_and_nothing_far_from_it() -> None:
    """Eq. 3 as a band: the kidney at its own points fits a band around its area, not a
    band that misses it by more than the tolerance either way."""
    targets, crank = _own_points(KIDNEY, 5)
    area = abs(Curve(KIDNEY.coupler_curve(4000)).signed_area())
    vals = solution_values(KIDNEY.params, KIDNEY.branch, targets, crank)
    assert add_solution(build_model(targets, "right", area), vals, check_only=True)
    for scale in (1.0 + 2 * AREA_TOLERANCE, 1.0 - 2 * AREA_TOLERANCE):
        assert not add_solution(build_model(targets, "right", area * scale), vals, check_only=True)
    band = (0.5 * area, 0.9 * area)
    assert not add_solution(build_model(targets, "right", None, area_band=band), vals, True)
    assert add_solution(build_model(targets, "right", None), vals, check_only=True)  # no band


def test_auto_falls_back_from_the_local_stage_to_scip_when_the_threshold_is_missed() -> None:
    """A threshold the local stage cannot meet in its share of the time: ``auto`` then runs
    the SCIP portfolio warm-started from the local answer, which SCIP can only improve."""
    res = synthesize(_mm(OVAL), PathSettings("auto", time_limit_s=6.0, threshold_q=1e-6, jobs=1))
    stages = [a.stage for a in res.attempts]
    assert stages[0] == "local" and "global" in stages
    local_q = res.attempts[0].q
    assert local_q + 1e-9 >= res.fourbar.Q
    assert res.fourbar.scip is not None and res.fourbar.scip["models"]
    assert any(m["warm_started"] for m in res.fourbar.scip["models"])
    # What SCIP proved, if anything, is a bound below what it found, and survives the file.
    bound = res.fourbar.bound
    if bound is not None:
        assert 0.0 <= bound["e_lower"] <= bound["e_found"] + 1e-12
        again = parse_fourbar(json.loads(json.dumps(res.fourbar.to_json())), "fourbar.json")
        assert again.bound == bound
        assert f"{bound['n_points']}-point sampled model" in again.bound_text()
    # With a threshold the local stage meets, SCIP never runs.
    met = synthesize(_mm(OVAL), PathSettings("auto", time_limit_s=6.0, threshold_q=5.0, jobs=1))
    assert [a.stage for a in met.attempts] == ["local"] and met.fourbar.scip is None


def _record(n: int, configuration: str, e: float | None, bound: float, status: str) -> dict:
    return {"n_points": n, "configuration": configuration, "e": e, "bound_e": bound,
            "status": status}  # fmt: skip


def test_the_proven_bound_is_the_weaker_of_the_two_configurations() -> None:
    """Left and right cover every four-bar of a model between them: the model's optimum is
    at least the smaller dual bound and at most the smaller error found."""
    records = [
        _record(4, "left", 0.50, 0.10, "timelimit"),
        _record(4, "right", 0.30, 0.20, "timelimit"),
        _record(5, "left", 0.40, 0.38, "timelimit"),  # its right model never ran
        _record(6, "left", None, 0.0, "timelimit"),
        _record(6, "right", None, 0.0, "timelimit"),
    ]
    bound = proven_bound(records)
    assert bound is not None
    assert (bound["n_points"], bound["e_found"], bound["e_lower"]) == (4, 0.30, 0.10)
    assert bound["gap_percent"] == pytest.approx(100 * (0.30 - 0.10) / 0.30)
    assert not bound["optimal"]
    solved = [_record(5, "left", 0.2, 0.2, "optimal"), _record(5, "right", 0.4, 0.25, "optimal")]
    assert proven_bound(solved)["gap_percent"] == 0.0  # type: ignore[index]
    assert proven_bound(records[2:]) is None


# The solvers -------------------------------------------------------------------


@pytest.mark.parametrize("fb", [KIDNEY, OVAL], ids=["kidney", "oval"])
def test_curves_of_known_four_bars_are_matched_with_q_under_1_percent(fb: FourBar) -> None:
    curve = _mm(fb)
    res = synthesize(curve, PathSettings("local", time_limit_s=4.0, threshold_q=1.0))
    assert res.fourbar.Q < 1.0
    # Q as recorded is Q of the returned mm four-bar, recomputed independently.
    assert q_percent(curve.points, res.fourbar.coupler_curve(2000)) < 1.05


def test_ga_baseline_returns_a_scored_four_bar() -> None:
    res = synthesize(_mm(OVAL), PathSettings("ga", time_limit_s=3.0, threshold_q=0.01, jobs=2))
    assert res.fourbar.stage == "ga"
    assert math.isfinite(res.fourbar.Q) and res.fourbar.Q < 60.0
    assert len(res.attempts) >= 2
    general = synthesize(
        _mm(TRIANGLE), PathSettings("ga", 3.0, 0.01, jobs=2, coupler="general")
    ).fourbar
    assert general.stage == "ga" and general.params.shape == (9,)  # E off the line C-D
    recomputed = q_percent(_mm(TRIANGLE).points, general.coupler_curve(720))
    found = general.Q
    assert found == pytest.approx(recomputed, rel=0.05)


# The command line ----------------------------------------------------------------


def test_path_command_writes_files_that_later_stages_read(tmp_path: Path) -> None:
    src = tmp_path / "curve.json"
    save_curve(_mm(KIDNEY), src)
    out = tmp_path / "out"
    assert main(["path", str(src), "-o", str(out), "--time-limit", "8", "--jobs", "1"]) == 0
    record = json.loads((out / "fourbar.json").read_text())
    assert record["format"] == "linkwright/fourbar@1" and record["Q"] < 5.0
    assert (out / "fourbar.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    linkage = load_linkage(out / "linkage.json")
    assert linkage.body_links()["coupler"].joints == ("p1", "q1")
    sim = tmp_path / "sim"
    assert (
        main(["simulate", str(out / "design.json"), str(out / "linkage.json"), "-o", str(sim)]) == 0
    )


def test_a_rerun_without_a_linkage_removes_the_earlier_runs(tmp_path: Path) -> None:
    """A curve drawn 2 mm wide gives no linkage.json (links under the 1 mm pin spacing):
    the earlier run's linkage.json and design.json go with it, instead of standing beside
    a fourbar.json they do not belong to. The user's own file stays."""
    out = tmp_path / "out"
    argv = ["-o", str(out), "--time-limit", "2", "--jobs", "1", "--method", "local"]
    big, small = tmp_path / "big.json", tmp_path / "small.json"
    save_curve(_mm(KIDNEY), big)
    save_curve(_mm(KIDNEY, scale=0.5, offset=(0.0, 0.0)), small)
    assert main(["path", str(big), *argv, "--threshold", "100"]) == 0
    assert (out / "linkage.json").is_file() and (out / "design.json").is_file()
    (out / "notes.txt").write_text("mine")
    first = (out / "fourbar.json").read_text()
    assert main(["path", str(small), *argv, "--threshold", "100"]) == 0
    assert (out / "fourbar.json").read_text() != first
    assert not (out / "linkage.json").exists() and not (out / "design.json").exists()
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("option", [["--seed", "-1"], ["--jobs", "0"], ["--time-limit", "1e9"]])
def test_path_options_out_of_range_are_exit_2(tmp_path: Path, option: list[str]) -> None:
    src = tmp_path / "curve.json"
    save_curve(_mm(KIDNEY), src)
    assert main(["path", str(src), "-o", str(tmp_path / "out"), *option]) == 2
    assert not (tmp_path / "out").exists()


def test_path_command_exits_1_with_the_best_q_when_the_threshold_is_missed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "curve.json"
    square = [[0, 0], [40, 0], [40, 40], [0, 40]]
    src.write_text(json.dumps({"format": "linkwright/curve@1", "points": square, "closed": True}))
    out = tmp_path / "out"
    status = main(
        [
            "path",
            str(src),
            "-o",
            str(out),
            "--time-limit",
            "1.5",
            "--threshold",
            "0.01",
            "--method",
            "local",
        ]
    )
    assert status == 1
    err = capsys.readouterr().err
    assert "best Q" in err
    assert (out / "fourbar.json").exists() and (out / "fourbar.png").exists()


@pytest.mark.parametrize(("signum", "status", "word"), STOPS)
def test_ctrl_c_and_sigterm_stop_the_scip_portfolio_at_once(
    tmp_path: Path, signum: int, status: int, word: str
) -> None:
    """SIGINT (or SIGTERM) while SCIP runs in two worker processes: exit 130 (143) at once,
    one line, no worker's traceback, nothing written. Before, the workers ran on to their
    time limit (15 s here) and each printed a traceback."""
    kidney = Path(__file__).parents[3] / "examples" / "curves" / "kidney.json"
    out = tmp_path / "out"
    argv = ["path", str(kidney), "-o", str(out), "--method", "global", "--jobs", "2"]
    # 2 s after it holds OUT: the curve read, the first wave of SCIP models solving
    returncode, err, took = stop_after([*argv, "--time-limit", "60"], signum, 2.0, working_in=out)
    assert returncode == status, err
    assert took < STOP_BOUND_S, took
    assert "Traceback" not in err and err.strip().endswith(word), err
    assert list(out.iterdir()) == []
