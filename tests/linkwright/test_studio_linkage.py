"""The studio's edited linkages over real HTTP (`linkwright studio` in a subprocess): POST
/api/linkage/evaluate cross-checked against our kinematics and against the linkage a synth
wrote, a linkage that cannot be assembled told as such, bad linkages named, and a saved
edit that verify takes as it takes synth's candidates."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from linkwright.synthesis.design import parse_design
from linkwright.synthesis.kinematics import body_poses, compile_plan, solve
from linkwright.synthesis.linkage import parse_linkage
from linkwright.synthesis.stack import load_stack
from tests.linkwright.studio import EXAMPLES, Studio, start_studio, stop_studio

pytestmark = pytest.mark.slow

TRUCK = EXAMPLES / "garbage-truck"


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    running = start_studio(tmp_path_factory.mktemp("workspace"), "--port", "0")
    yield running
    status, err = stop_studio(running)
    assert status == 130, err
    assert "Traceback" not in err, err


def _truck() -> tuple[dict[str, Any], dict[str, Any]]:
    design = json.loads((TRUCK / "design.json").read_text())
    linkage = json.loads((TRUCK / "linkage.json").read_text())
    return design, linkage


def _moved(linkage: dict[str, Any], joint: str, dx: float, dy: float = 0.0) -> dict[str, Any]:
    """``linkage`` with ``joint`` moved, as the page sends it: its pose angles and achieved
    poses left out, for the evaluation to find again (they are the old joints')."""
    out = {k: v for k, v in linkage.items() if k not in ("pose_angles_deg", "achieved_poses")}
    out = json.loads(json.dumps(out))
    x, y = out["joints"][joint]["xy"]
    out["joints"][joint]["xy"] = [x + dx, y + dy]
    return out


def _evaluate(studio: Studio, design: dict[str, Any], linkage: dict[str, Any]) -> dict[str, Any]:
    status, answer = studio.call(
        "POST", "/api/linkage/evaluate", {"design": design, "linkage": linkage}
    )
    assert status == 200, answer
    return dict(answer["evaluation"])


def _errors_by_kinematics(design: dict[str, Any], linkage: dict[str, Any]) -> np.ndarray:
    """``(N, 2)``: the body's frame-origin error [mm] and turn [deg] at each key pose, with
    our kinematics solving the linkage at its pose angles (no kernel of synthesis)."""
    model = parse_linkage(linkage, "linkage")
    body = parse_design(design, "design").moving_bodies[0]
    plan = compile_plan(model)
    conf = solve(plan, model.xy, np.radians(model.pose_angles_deg))
    assert conf.valid.all()
    first = body.poses[0].as_array()[None]
    got = body_poses(plan, conf.joints, first, model.xy)[0][:, 0]  # (N, 3)
    want = np.array([p.as_array() for p in body.poses])
    turn = np.degrees(np.abs(np.angle(np.exp(1j * (got[:, 2] - want[:, 2])))))
    return np.stack([np.hypot(*(got[:, :2] - want[:, :2]).T), turn], axis=-1)


def _poses(design: dict[str, Any]) -> list[dict[str, float]]:
    return list(design["moving_bodies"][0]["poses"])


def _errors(evaluation: dict[str, Any]) -> np.ndarray:
    rows = evaluation["pose_errors"]["container"]
    return np.array([[r["position_mm"], r["angle_deg"]] for r in rows])


def test_a_joint_moved_back_gives_the_candidates_own_errors(studio: Studio) -> None:
    design, linkage = _truck()
    own = _evaluate(studio, design, linkage)
    assert own["moves"] and own["failed"] is None
    assert set(own["checks"].values()) == {"ok"}
    # The errors the linkage file's own achieved poses give, to the micrometre.
    written = np.array(
        [
            [
                math.hypot(a["x"] - p["x"], a["y"] - p["y"]),
                abs((a["theta_deg"] - p["theta_deg"] + 180.0) % 360.0 - 180.0),
            ]
            for a, p in zip(
                linkage["achieved_poses"]["container"],
                design["moving_bodies"][0]["poses"],
                strict=True,
            )
        ]
    )
    assert np.allclose(_errors(own), written, atol=1e-3)
    # Moved, the errors are our kinematics' of the moved linkage, and differ.
    moved = _evaluate(studio, design, _moved(linkage, "r0", 4.0))
    assert moved["moves"], moved["failure"]
    assert np.allclose(_errors(moved), _errors_by_kinematics(design, moved["linkage"]), atol=1e-6)
    assert np.max(np.abs(_errors(moved) - _errors(own))) > 0.1
    assert moved["dimensions"]["joints"][1]["x_mm"] == pytest.approx(
        linkage["joints"]["r0"]["xy"][0] + 4.0, abs=1e-3
    )
    turn = moved["motion"]["transmission_deg"]
    assert moved["min_transmission_deg"] == pytest.approx(min(turn), abs=1e-6)
    assert moved["dimensions"]["transmission_deg"]["min"] == pytest.approx(min(turn), abs=1e-3)
    # And back where it was: the original candidate's errors and transmission again.
    back = _evaluate(studio, design, _moved(_moved(linkage, "r0", 4.0), "r0", -4.0))
    assert np.allclose(_errors(back), _errors(own), atol=1e-6)
    assert back["min_transmission_deg"] == pytest.approx(own["min_transmission_deg"], abs=1e-6)


def test_a_four_bar_that_cannot_be_assembled_is_told_so_and_shown_standing(
    studio: Studio,
) -> None:
    design, linkage = _truck()
    broken = _moved(linkage, "q0", -60.0)
    # Our kinematics: between the crank angles at which the body's key poses put the crank
    # tip (carried on the body from the first pose), somewhere a loop is open.
    model = parse_linkage(broken, "linkage")
    poses = np.array([[p["x"], p["y"], np.radians(p["theta_deg"])] for p in _poses(design)])
    tip = model.xy[model.joint_index("p1")] - poses[0, :2]
    turn = poses[:, 2] - poses[0, 2]
    carried = poses[:, :2] + np.stack(
        [
            np.cos(turn) * tip[0] - np.sin(turn) * tip[1],
            np.sin(turn) * tip[0] + np.cos(turn) * tip[1],
        ],
        axis=-1,
    )
    arm = carried - model.xy[model.joint_index("q0")]
    angles = np.unwrap(np.arctan2(arm[:, 1], arm[:, 0]))
    sweep = np.linspace(angles[0], angles[-1], 400)
    assert not solve(compile_plan(model), model.xy, sweep).valid.all()
    answer = _evaluate(studio, design, broken)
    assert answer["moves"] is False
    assert answer["failed"] == "assembly"
    assert "cannot be assembled" in answer["failure"]
    assert answer["checks"]["assembly"] == "failed"
    assert answer["checks"]["collision"] == "unchecked"
    assert answer["pose_errors"] == {}
    # It stands at the first pose, where its own joints put it.
    assert len(answer["motion"]["crank_deg"]) == 1
    assert answer["motion"]["joints"]["q0"][0] == pytest.approx(broken["joints"]["q0"]["xy"])
    # And it is no candidate to save.
    status, refused = studio.call(
        "POST", "/api/linkage/save", {"design": design, "linkage": broken}
    )
    assert status == 422, refused
    assert "does not move through the key poses" in refused["error"]["message"]


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda link: link["joints"].pop("q1"), "links[1].joints[1]"),
        (lambda link: link.pop("achieved_poses") and link["links"][1].update(body="bed"), "links"),
        (lambda link: link["joints"]["r0"].update(xy=[1, "a"]), "joints.r0.xy[1]"),
    ],
)
def test_a_bad_linkage_is_422_naming_its_field(studio: Studio, edit: Any, field: str) -> None:
    design, linkage = _truck()
    edit(linkage)
    status, answer = studio.call(
        "POST", "/api/linkage/evaluate", {"design": design, "linkage": linkage}
    )
    assert status == 422, answer
    assert answer["error"]["source"] == "linkage"
    assert answer["error"]["field"] == field, answer


def test_a_saved_edit_is_a_candidate_that_verify_takes(studio: Studio) -> None:
    design, linkage = _truck()
    edited = _moved(linkage, "r0", 2.0)
    status, saved = studio.call(
        "POST",
        "/api/linkage/save",
        {"design": design, "linkage": edited, "from": "run-1/c0"},
    )
    assert status == 200, saved
    candidate = saved["candidate"]
    assert saved["run"].startswith("edit-") and candidate["folder"] == f"{saved['run']}/c0"
    assert candidate["edited"] == {"from": "run-1/c0"}
    folder = studio.workspace / candidate["folder"]
    written = json.loads((folder / "linkage.json").read_text())
    assert written["joints"]["r0"]["xy"] == pytest.approx(edited["joints"]["r0"]["xy"])
    assert not (folder / "synthesis.json").exists()  # no run made it
    # Its stack is planned as synth plans one, or the candidate says why there is none.
    if candidate["layerable"]:
        assert load_stack(folder / "stack.json", parse_linkage(written, "linkage")) is not None
        assert candidate["no_layering"] is None
    else:
        assert not (folder / "stack.json").exists()
        assert candidate["no_layering"]
    # Its errors are the evaluation's of the same linkage.
    shown = _evaluate(studio, design, edited)
    assert np.allclose(_errors(shown), _errors(candidate), atol=1e-6)
    event, data = studio.run({"kind": "verify", "run": saved["run"], "candidate": 0})
    assert event == "done", data
    assert (folder / "verify.json").is_file()
    assert data["result"]["verify"] == json.loads((folder / "verify.json").read_text())
