"""The linkage regions as the search uses them (synthesis/synth/regions.py): enlarged 2x
and then 3x about their centres when no candidate is found, as the original tools do, and
how far the winner's joints lie outside them, on the terminal and in synthesis.json."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely

from linkwright.cli import main
from linkwright.synthesis.cli import SHORT_CRANK_DEG, describe_short_crank
from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.linkage import load_linkage
from linkwright.synthesis.synth.problem import enlarged_polygon, make_problem
from linkwright.synthesis.synth.regions import joint_distances_mm
from linkwright.synthesis.synth.run import families_for, synthesize
from tests.conftest import EXAMPLES, plate_problem
from tests.synthesis.test_synth import _design_from, _random_chain

GRASHOF = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]}


def _box(cx: float, cy: float, hx: float, hy: float) -> list[list[float]]:
    return [[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]]


# The region: a box far below the known four-bar, inside an avoid region that every link
# drawn in it enters (two poses: the fit moves a drawn joint little, never 50 mm out of
# it). Enlarged 2x about its centre it reaches up past the avoid region's top (y = -5) to
# the four-bar's joints (y 0 to 90), which move clear of it.
REGION = _box(55.0, -205.0, 60.0, 150.0)
AVOID = [[-1000.0, -1500.0], [1100.0, -1500.0], [1100.0, -5.0], [-1000.0, -5.0]]


def _enlargement_design() -> Design:
    design, _ = plate_problem(GRASHOF, [90.0], region=REGION)
    data = design.to_json()
    data["avoid_regions"] = [AVOID]
    return parse_design(data, "test")


def test_the_enlargement_design_is_what_it_says() -> None:
    """The premises of the next tests, so that they fail for the reason they name."""
    region, avoid = shapely.Polygon(REGION), shapely.Polygon(AVOID)
    joints = shapely.points(list(GRASHOF.values()))
    assert avoid.contains(region) and region.distance(avoid.exterior) >= 50.0
    twice = shapely.Polygon(enlarged_polygon(np.array(REGION), 2.0))
    assert shapely.contains(twice, joints).all()
    assert not shapely.intersects(avoid, joints).any()


def test_enlarged_polygon_scales_about_its_bounding_box_centre() -> None:
    polygon = np.array([[0.0, 0.0], [40.0, 10.0], [30.0, 50.0], [-10.0, 20.0]])
    for scale in (2.0, 3.0):
        big = enlarged_polygon(polygon, scale)
        lo, hi = polygon.min(axis=0), polygon.max(axis=0)
        np.testing.assert_allclose(big.min(axis=0) + big.max(axis=0), lo + hi)
        np.testing.assert_allclose(np.ptp(big, axis=0), scale * (hi - lo))
        area = shapely.Polygon(polygon).area
        assert shapely.Polygon(big).area == pytest.approx(scale**2 * area)


@pytest.fixture(scope="module")
def enlarged_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """`linkwright synth` on the enlargement design: its exit status, its terminal, its
    folder."""
    folder = tmp_path_factory.mktemp("enlarged")
    source = folder / "design.json"
    source.write_text(json.dumps(_enlargement_design().to_json()))
    return {"source": source, "out": folder / "out"}


def _synth(run: dict[str, Any], capsys: pytest.CaptureFixture[str]) -> str:
    """Its terminal output, the synth run by the first test that asks."""
    if "stdout" not in run:
        args = ["synth", str(run["source"]), "-o", str(run["out"]), "--samples", "6000"]
        assert main([*args, "--jobs", "2"]) == 0
        run["stdout"] = capsys.readouterr().out
    return str(run["stdout"])


def test_no_candidate_in_the_region_enlarges_it_2x(
    enlarged_run: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    stdout = _synth(enlarged_run, capsys)
    record = json.loads((enlarged_run["out"] / "synthesis.json").read_text())
    enlargement = record["region_enlargement"]
    assert enlargement["scale"] == 2.0
    first, second = enlargement["attempts"]
    assert first["scale"] == 1.0 and first["valid"] == 0 and first["samples"] > 0
    assert second["scale"] == 2.0 and second["valid"] > 0
    assert "plate: region enlarged 2x: none inside it" in stdout
    # The winner still meets its poses: only where the joints are drawn changed.
    for error in record["pose_errors"]["plate"]:
        assert error["position_mm"] < 0.5 and error["angle_deg"] < 0.5


def test_joints_outside_their_region_are_said_by_how_much(
    enlarged_run: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    stdout = _synth(enlarged_run, capsys)
    record = json.loads((enlarged_run["out"] / "synthesis.json").read_text())
    linkage = load_linkage(enlarged_run["out"] / "linkage.json")
    # Against the region as drawn, measured here with shapely: every joint of the winner
    # is clear of the avoid region, so at least 50 mm outside it.
    region = shapely.Polygon(REGION)
    distance = {j.name: region.distance(shapely.Point(j.xy)) for j in linkage.joints}
    farthest = max(distance, key=lambda n: distance[n])
    outside = record["outside_regions"]
    assert outside["joint"] == farthest
    assert outside["largest_mm"] == pytest.approx(distance[farthest], abs=1e-6)
    assert outside["largest_mm"] >= 50.0
    assert outside["region"] == "plate"
    assert outside["ground"] == next(j.ground for j in linkage.joints if j.name == farthest)
    assert outside["joints_outside"] == sum(d > 0.01 for d in distance.values())
    for name, mm in outside["distance_mm"].items():
        assert mm == pytest.approx(distance[name], abs=1e-3)
    kind = "fixed pivot" if outside["ground"] else "moving joint"
    line = f"the farthest, {kind} {farthest}, is {outside['largest_mm']:.1f} mm outside plate's"
    assert line in stdout


def test_a_winner_inside_its_region_reports_nothing_outside(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design, _ = plate_problem(GRASHOF, [100.0, 171.3], region=_box(55.0, 45.0, 400.0, 400.0))
    source = tmp_path / "design.json"
    source.write_text(json.dumps(design.to_json()))
    out = tmp_path / "out"
    assert main(["synth", str(source), "-o", str(out), "--samples", "500", "--jobs", "1"]) == 0
    stdout = capsys.readouterr().out
    record = json.loads((out / "synthesis.json").read_text())
    counts = record["counts"]
    attempt = {"scale": 1.0, "samples": counts["samples"], "valid": counts["valid"]}
    assert record["region_enlargement"] == {"scale": 1.0, "attempts": [attempt]}
    region = shapely.Polygon(design.moving_bodies[0].linkage_region)
    joints = load_linkage(out / "linkage.json").joints
    inside = all(region.distance(shapely.Point(j.xy)) <= 0.01 for j in joints)
    assert inside == (record["outside_regions"]["joint"] is None)
    assert ("outside the linkage regions" in stdout) == (not inside)
    assert "region enlarged" not in stdout


def test_regions_of_different_vertex_counts_are_each_measured() -> None:
    """Two bodies, a box and a pentagon (the power shovel's regions differ so): each joint
    is measured from the region it is drawn in."""
    linkage, angles = _random_chain(4, 2, 70.0)
    data = _design_from(linkage, angles).to_json()
    (x0, y0), _, (x1, y1), _ = data["moving_bodies"][1]["linkage_region"]
    pentagon = [[x0, y0], [x1, y0], [x1, y1], [0.5 * (x0 + x1), y1 + 40.0], [x0, y1]]
    data["moving_bodies"][1]["linkage_region"] = pentagon
    design = parse_design(data, "test")
    problem = make_problem(design)
    family = next(f for f in families_for(design) if f.topology == "chain")
    xy = np.array([linkage.xy[linkage.joint_names.index(n)] for n in family.joint_names])
    xy = xy + np.array([0.0, 60.0])  # some joints out of their regions
    got = joint_distances_mm(problem, family, xy)
    for j, region in enumerate(family.joint_region):
        polygon = shapely.Polygon(design.moving_bodies[int(region)].linkage_region)
        assert got[j] == pytest.approx(polygon.distance(shapely.Point(xy[j])))
    assert np.any(got > 1.0)


def test_the_progress_of_an_enlarged_search_says_so() -> None:
    stages: list[str] = []

    def record(stage: str, fraction: float, /, **detail: Any) -> None:
        stages.append(stage)

    result = synthesize(_enlargement_design(), samples=6000, jobs=2, progress=record)
    assert result.record["region_enlargement"]["scale"] == 2.0
    assert any(s.endswith("sampling") for s in stages)
    assert any(s.endswith("sampling (regions 2x)") for s in stages)
    assert not any("3x" in s for s in stages)


@pytest.mark.parametrize("crank_deg", [[100.0, 171.3], [100.0, 101.0]])
def test_a_crank_that_turns_a_few_degrees_is_said(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], crank_deg: list[float]
) -> None:
    """synth's terminal says when the winner's crank turns less than SHORT_CRANK_DEG from
    the first pose to the last, and by how much, in the servo's steps too."""
    design, _ = plate_problem(GRASHOF, crank_deg, region=_box(55.0, 45.0, 400.0, 400.0))
    source = tmp_path / "design.json"
    source.write_text(json.dumps(design.to_json()))
    out = tmp_path / "out"
    assert main(["synth", str(source), "-o", str(out), "--samples", "500", "--jobs", "1"]) == 0
    stdout = capsys.readouterr().out
    angles = load_linkage(out / "linkage.json").pose_angles_deg
    travel = abs(float(angles[-1] - angles[0]))
    said = f"the crank turns only {travel:.1f} deg from the first pose to the last"
    assert (said in stdout) == (travel < SHORT_CRANK_DEG), (travel, stdout)
    if travel < SHORT_CRANK_DEG:
        assert f"({travel / (360 / 4096):.0f} of a Dynamixel's 0.088 deg steps)" in stdout


def test_the_short_crank_note_reads_the_first_and_last_pose_angles() -> None:
    linkage = load_linkage(EXAMPLES / "power-shovel" / "linkage.json")
    assert describe_short_crank(linkage) is None  # the bundled shovel's crank turns 20 deg
    short = replace(linkage, pose_angles_deg=np.array([-83.3, -84.1, -85.9]))
    note = describe_short_crank(short)
    assert note is not None and "turns only 2.6 deg" in note and "(30 of a Dynamixel" in note
