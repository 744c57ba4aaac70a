"""The linkage model: JSON round trips, the Gruebler count against the rank of the
constraint Jacobian, validation errors naming their field, and the constructors."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from newton import NewtonSolver, fourbar, link_pairs, random_chain, slider_crank

from linkwright.synthesis.errors import InputError, LinkageError
from linkwright.synthesis.geometry import Pose
from linkwright.synthesis.kinematics import compile_plan
from linkwright.synthesis.linkage import (
    LINKAGE_FORMAT,
    MIN_JOINT_SPACING_MM,
    Crank,
    Joint,
    Link,
    Linkage,
    chain_joint_names,
    chain_linkage,
    load_linkage,
    parse_linkage,
    save_linkage,
)


def assert_json_close(a: Any, b: Any, path: str = "") -> None:
    """Equal JSON trees, numbers to 1e-12 relative (theta goes through degrees and back)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), path
        for key in a:
            assert_json_close(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_json_close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), path
    else:
        assert a == b, path


def sample_linkages() -> list[Linkage]:
    """A four-bar with poses, a K = 3 chain, a slider-crank with a stroke."""
    rng = np.random.default_rng(1)
    fb = fourbar(*rng.uniform(0, 100, (4, 2)))
    t0 = fb.first_crank_angle_deg
    poses = tuple(Pose(*rng.uniform(-50, 50, 2), rng.uniform(-3, 3)) for _ in range(3))
    fb = Linkage(
        fb.mechanism, fb.joints, fb.links, fb.crank, None,
        np.array([t0, t0 + 37.25, t0 + 90.125]), {"coupler": poses},
    )  # fmt: skip
    fb.validate()
    slider = slider_crank(rng, 20.0, 55.0, 4.0, 0.4, True)[0]
    slider = Linkage(
        slider.mechanism, slider.joints, slider.links, slider.crank,
        type(slider.slider)("q1", slider.slider.origin, slider.slider.direction, (-12.5, 30.0)),
        np.array([slider.first_crank_angle_deg]), {},
    )  # fmt: skip
    slider.validate()
    return [fb, random_chain(rng, 3), slider]


# JSON ------------------------------------------------------------------------------


@pytest.mark.parametrize("index", [0, 1, 2])
def test_json_round_trip(index: int, tmp_path: Path) -> None:
    linkage = sample_linkages()[index]
    data = linkage.to_json()
    # In memory, through real JSON text, and through a file.
    for back in (
        parse_linkage(copy.deepcopy(data), "mem"),
        parse_linkage(json.loads(json.dumps(data)), "text"),
    ):
        assert_json_close(data, back.to_json())
    save_linkage(linkage, tmp_path / "out" / "linkage.json")
    loaded = load_linkage(tmp_path / "out" / "linkage.json")
    assert_json_close(data, loaded.to_json())
    # Joint coordinates and angles are exact: repr floats survive JSON.
    np.testing.assert_array_equal(loaded.xy, linkage.xy)
    np.testing.assert_array_equal(loaded.pose_angles_deg, linkage.pose_angles_deg)
    assert loaded.joint_names == linkage.joint_names
    assert loaded.links == linkage.links
    assert loaded.crank == linkage.crank
    assert loaded.mechanism == linkage.mechanism
    assert [j.ground for j in loaded.joints] == [j.ground for j in linkage.joints]
    for body, poses in linkage.achieved_poses.items():
        got = np.array([p.as_array() for p in loaded.achieved_poses[body]])
        want = np.array([p.as_array() for p in poses])
        np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
    assert list(tmp_path.joinpath("out").iterdir()) == [tmp_path / "out" / "linkage.json"]


def test_slider_crank_round_trip(tmp_path: Path) -> None:
    linkage = sample_linkages()[2]
    save_linkage(linkage, tmp_path / "linkage.json")
    loaded = load_linkage(tmp_path / "linkage.json")
    assert loaded.mechanism == "slider_crank"
    assert loaded.slider is not None and linkage.slider is not None
    assert loaded.slider.joint == "q1"
    np.testing.assert_array_equal(loaded.slider.origin, linkage.slider.origin)
    np.testing.assert_array_equal(loaded.slider.direction, linkage.slider.direction)
    assert loaded.slider.stroke_mm == (-12.5, 30.0)
    assert_json_close(linkage.to_json(), loaded.to_json())


# The Gruebler count ---------------------------------------------------------------


def jacobian_mobility(linkage: Linkage) -> int:
    """Independent DOF count: moving coordinates minus the rank of the length (and
    slider) constraints at the first pose, which is generic for random joints."""
    solver = NewtonSolver(linkage)
    _, jac = solver.residual_and_jacobian(linkage.xy, 0.0)
    crank_row = len(link_pairs(linkage))
    jac = np.delete(jac, crank_row, axis=0)
    return jac.shape[1] - int(np.linalg.matrix_rank(jac, tol=1e-9))


def five_bar(rng: np.random.Generator) -> Linkage:
    xy = rng.uniform(0, 100, (5, 2))
    joints = tuple(Joint(n, xy[i], n in ("A", "E")) for i, n in enumerate("ABCDE"))
    links = tuple(Link(f"l{i}", tuple(pair)) for i, pair in enumerate(["AB", "BC", "CD", "DE"]))
    return Linkage("multibar", joints, links, Crank("A", "B"))


def triangle(rng: np.random.Generator) -> Linkage:
    xy = rng.uniform(0, 100, (3, 2))
    joints = (Joint("A", xy[0], True), Joint("B", xy[1], True), Joint("C", xy[2]))
    return Linkage("multibar", joints, (Link("ac", ("A", "C")), Link("bc", ("B", "C"))),
                   Crank("A", "C"))  # fmt: skip


def stephenson_triad(rng: np.random.Generator) -> Linkage:
    names = ("q0", "g2", "g3", "p1", "t1", "t2", "t3")
    xy = rng.uniform(0, 100, (7, 2))
    joints = tuple(Joint(n, xy[i], n in names[:3]) for i, n in enumerate(names))
    links = (
        Link("crank", ("q0", "p1")), Link("a", ("p1", "t1")), Link("b", ("g2", "t2")),
        Link("c", ("g3", "t3")), Link("triad", ("t1", "t2", "t3")),
    )  # fmt: skip
    return Linkage("multibar", joints, links, Crank("q0", "p1"))


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("fourbar", 1), ("chain2", 1), ("chain3", 1), ("slider", 1),
        ("five_bar", 2), ("triangle", 0), ("stephenson", 1),
    ],
)  # fmt: skip
def test_gruebler_count(name: str, expected: int) -> None:
    rng = np.random.default_rng(7)
    linkage = {
        "fourbar": lambda: fourbar(*rng.uniform(0, 100, (4, 2))),
        "chain2": lambda: random_chain(rng, 2),
        "chain3": lambda: random_chain(rng, 3),
        "slider": lambda: slider_crank(rng, 20.0, 50.0, 3.0, 1.0, False)[0],
        "five_bar": lambda: five_bar(rng),
        "triangle": lambda: triangle(rng),
        "stephenson": lambda: stephenson_triad(rng),
    }[name]()
    assert linkage.degrees_of_freedom() == expected
    assert jacobian_mobility(linkage) == expected


@pytest.mark.parametrize("make", [five_bar, triangle])
def test_validate_rejects_wrong_mobility(make: Any) -> None:
    linkage = make(np.random.default_rng(8))
    with pytest.raises(LinkageError) as err:
        linkage.validate("x.json")
    assert err.value.field == "links"
    assert "degrees of freedom" in str(err.value)
    assert str(linkage.degrees_of_freedom()) in err.value.reason


# Validation errors -----------------------------------------------------------------


def fourbar_json() -> dict[str, Any]:
    lk = fourbar((0.0, 0.0), (40.0, 0.0), (10.0, 10.0), (35.0, 30.0))
    return lk.to_json()


def slider_json() -> dict[str, Any]:
    return slider_crank(np.random.default_rng(9), 20.0, 50.0, 5.0, 0.5, True)[0].to_json()


def edit(base: dict[str, Any], path: list[Any], value: Any) -> dict[str, Any]:
    data = copy.deepcopy(base)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


FIRST_DEG = math.degrees(math.atan2(10.0, 10.0))  # the crank angle of fourbar_json()


@pytest.mark.parametrize(
    ("data", "field", "words"),
    [
        (edit(fourbar_json(), ["links", 1, "joints"], ["p1", "zz"]), "links[1].joints[1]",
         "unknown joint 'zz'"),
        (edit(fourbar_json(), ["joints", "x9"], {"xy": [1.0, 2.0]}), "joints.x9", "no link"),
        (edit(fourbar_json(), ["links", 1, "joints"], ["p1", "q1", "p1"]), "links[1].joints",
         "twice"),
        (edit(fourbar_json(), ["crank"], {"ground": "p1", "tip": "q1"}), "crank.ground",
         "not a ground joint"),
        (edit(fourbar_json(), ["crank"], {"ground": "q0", "tip": "q1"}), "crank",
         "must be a link"),
        (edit(fourbar_json(), ["links"], [*fourbar_json()["links"], {"name": "brace",
         "joints": ["p1", "r0"]}]), "links",
         "degrees of freedom"),
        (edit(fourbar_json(), ["pose_angles_deg"], [FIRST_DEG, FIRST_DEG + 10, FIRST_DEG + 5]),
         "pose_angles_deg", "monotonic"),
        (edit(fourbar_json(), ["pose_angles_deg"], [FIRST_DEG + 2e-3, FIRST_DEG + 10]),
         "pose_angles_deg[0]", "not the crank angle"),
        (edit(slider_json(), ["slider", "origin"], [0.0, 1000.0]), "slider.origin",
         "off the slider line"),
        (edit(fourbar_json(), ["colour"], "red"), "colour", "unknown key"),
        (edit(fourbar_json(), ["joints", "q0", "colour"], "red"), "joints.q0.colour",
         "unknown key"),
        (edit(fourbar_json(), ["crank", "speed"], 1.0), "crank.speed", "unknown key"),
        (edit(fourbar_json(), ["format"], "linkwright/linkage@2"), "format", LINKAGE_FORMAT),
        (edit(fourbar_json(), ["joints", "p1", "xy"], [1.0, float("nan")]), "joints.p1.xy[1]",
         "finite number"),
        (edit(fourbar_json(), ["achieved_poses"], {"ghost": []}), "achieved_poses.ghost",
         "no link carries"),
    ],
)  # fmt: skip
def test_parse_names_the_bad_field(data: dict[str, Any], field: str, words: str) -> None:
    with pytest.raises(LinkageError) as err:
        parse_linkage(data, "bad.json")
    assert err.value.field == field
    assert words in err.value.reason
    assert str(err.value).startswith(f"bad.json: {field}: ")
    assert isinstance(err.value, InputError) and err.value.exit_status == 2


def test_the_unmodified_bases_are_valid() -> None:
    # The parametrized cases above fail for their edit, not for their base.
    parse_linkage(fourbar_json(), "ok")
    parse_linkage(slider_json(), "ok")
    parse_linkage(edit(fourbar_json(), ["pose_angles_deg"], [FIRST_DEG, FIRST_DEG + 10]), "ok")


@pytest.mark.parametrize("offset_deg", [0.0, 5e-4, -5e-4, 360.0, -720.0])
def test_first_pose_angle_within_tolerance_and_turns(offset_deg: float) -> None:
    angles = [FIRST_DEG + offset_deg, FIRST_DEG + offset_deg + 10.0]
    parse_linkage(edit(fourbar_json(), ["pose_angles_deg"], angles), "ok")


def test_slider_joint_off_its_line_is_rejected_in_the_model() -> None:
    lk = parse_linkage(slider_json(), "ok")
    assert lk.slider is not None
    normal = np.array([-lk.slider.direction[1], lk.slider.direction[0]])
    moved = type(lk.slider)(
        "q1", lk.slider.origin + 1e-3 * normal, lk.slider.direction, lk.slider.stroke_mm
    )
    bad = Linkage(lk.mechanism, lk.joints, lk.links, lk.crank, moved)
    with pytest.raises(LinkageError) as err:
        bad.validate()
    assert err.value.field == "slider.origin"
    # Sliding the origin along the line is fine.
    along = type(lk.slider)(
        "q1", lk.slider.origin + 25.0 * lk.slider.direction, lk.slider.direction, (0.0, 0.0)
    )
    Linkage(lk.mechanism, lk.joints, lk.links, lk.crank, along).validate()


@pytest.mark.parametrize(
    "content",
    [
        pytest.param(b"{not json", id="garbage"),
        pytest.param(b"", id="empty"),
        pytest.param(b'{"format": "linkwright/linkage@1",}', id="trailing-comma"),
    ],
)
def test_load_rejects_what_is_not_json(content: bytes, tmp_path: Path) -> None:
    path = tmp_path / "linkage.json"
    path.write_bytes(content)
    with pytest.raises(LinkageError, match=r"not valid JSON: .* line 1, column") as err:
        load_linkage(path)
    assert err.value.field is None
    assert err.value.source == str(path)


def test_load_rejects_a_file_that_is_not_utf8(tmp_path: Path) -> None:
    # A UTF-16 file (what some Windows editors save) is bad input like any other:
    # LinkageError (exit status 2), not a UnicodeDecodeError traceback.
    path = tmp_path / "linkage.json"
    path.write_bytes(json.dumps(fourbar_json()).encode("utf-16"))
    with pytest.raises(LinkageError) as err:
        load_linkage(path)
    assert err.value.field is None
    assert err.value.source == str(path)


def test_load_rejects_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(LinkageError, match="cannot read"):
        load_linkage(tmp_path / "nowhere.json")


def test_top_level_must_be_an_object() -> None:
    with pytest.raises(LinkageError, match="expected an object"):
        parse_linkage([1, 2], "list.json")


# Against the design ------------------------------------------------------------------


def test_check_against_design() -> None:
    lk = chain_linkage(np.random.default_rng(10).uniform(0, 100, (4, 2)), ["bed"])
    lk.check_against_design(["bed"])
    with pytest.raises(LinkageError) as err:
        lk.check_against_design(["bed", "door"], "linkage.json")
    assert err.value.field == "links"
    assert "'door'" in err.value.reason
    with pytest.raises(LinkageError) as err:
        lk.check_against_design(["table"], "linkage.json")
    # "table" is carried by no link: that is found first...
    assert err.value.field == "links"
    with pytest.raises(LinkageError) as err:
        lk.check_against_design([], "linkage.json")
    # ...and with nothing to carry, the link naming "bed" is the one at fault.
    assert err.value.field == "links[1].body"
    assert "'bed'" in err.value.reason


# Constructors ------------------------------------------------------------------------


@pytest.mark.parametrize("k_bodies", [1, 2, 3, 4])
def test_chain_linkage_shape(k_bodies: int) -> None:
    bodies = [f"b{k}" for k in range(1, k_bodies + 1)]
    rng = np.random.default_rng(100 + k_bodies)
    xy = rng.uniform(0, 100, (3 * k_bodies + 1, 2))
    lk = chain_linkage(xy, bodies)
    assert len(lk.joints) == 3 * k_bodies + 1
    assert len(lk.links) == 2 * k_bodies + 1
    assert lk.degrees_of_freedom() == 1
    assert jacobian_mobility(lk) == 1
    assert lk.joint_names == chain_joint_names(k_bodies)
    assert lk.ground_joints == ("q0", "r0")
    np.testing.assert_array_equal(lk.xy, xy)
    links = {link.name: link for link in lk.links}
    assert links["crank"].joints == ("q0", "p1")
    for k in range(1, k_bodies + 1):
        last = k == k_bodies
        assert links[f"b{k}"].joints == (f"p{k}", f"q{k}") + (() if last else (f"r{k}",))
        assert links[f"b{k}"].body == f"b{k}"
        assert links[f"rocker{k}"].joints == (f"r{k - 1}", f"q{k}") + (
            () if last else (f"p{k + 1}",)
        )
        assert links[f"rocker{k}"].body is None
    assert set(lk.body_links()) == set(bodies)
    assert lk.crank_link is links["crank"]
    # The same chain from a mapping of names.
    named = chain_linkage(dict(zip(lk.joint_names, xy, strict=True)), bodies)
    assert named.to_json() == lk.to_json()
    compile_plan(lk)  # and kinematics can order it


def test_the_crank_link_is_the_bodyless_link_on_both_crank_joints() -> None:
    """The servo turns a link of its own; a crank that exists only as part of a body (the
    body's plate on both crank joints) is no link the servo hub can go on."""
    lk = chain_linkage(np.random.default_rng(5).uniform(0, 100, (4, 2)), ["plate"])
    as_body = [
        Link(link.name, ("q0", "p1", "q1"), "plate") if link.body else link
        for link in lk.links
        if link.name != "crank"
    ]
    with pytest.raises(LinkageError, match="not a link of its own"):
        _ = Linkage(lk.mechanism, lk.joints, tuple(as_body), lk.crank).crank_link


def test_chain_linkage_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="at least one body"):
        chain_linkage(np.zeros((1, 2)), [])
    with pytest.raises(ValueError, match="expected 7 joints"):
        chain_linkage(np.zeros((4, 2)), ["a", "b"])


def test_joints_of_one_link_closer_than_a_pin_are_rejected() -> None:
    xy = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [30.0, 40.0], "q1": [110.0, 90.0]}
    chain_linkage(xy, ["bed"])  # well spaced: accepted
    xy["q1"] = [30.0 + 0.5 * MIN_JOINT_SPACING_MM, 40.0]
    with pytest.raises(LinkageError, match=r"'p1' and 'q1' are 0\.5 mm apart") as info:
        chain_linkage(xy, ["bed"])
    assert info.value.field == "links[1].joints"


def test_ground_pivots_closer_than_a_pin_are_rejected() -> None:
    xy = {"q0": [0.0, 0.0], "r0": [0.4, 0.0], "p1": [30.0, 40.0], "q1": [110.0, 90.0]}
    with pytest.raises(
        LinkageError, match=r"ground joints 'q0' and 'r0' are 0\.4 mm apart"
    ) as info:
        chain_linkage(xy, ["bed"])
    assert info.value.field == "joints.r0"


def test_one_number_cannot_ask_for_unbounded_work() -> None:
    """A crank angle of 1e6 deg ran verify for minutes and drive --dry-run without end; a
    coordinate of 1e200 overflowed downstream. Both are rejected with the field named."""
    xy = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]}
    lk = chain_linkage(xy, ["bed"], [53.13010235415598, 90.0])
    data = lk.to_json()
    data["pose_angles_deg"] = [53.13010235415598, 1e6]
    with pytest.raises(LinkageError) as err:
        parse_linkage(data, "far.json")
    assert err.value.field == "pose_angles_deg[1]" and "ten turns" in err.value.reason
    data = lk.to_json()
    data["joints"]["q1"]["xy"] = [1e200, 0.0]
    with pytest.raises(LinkageError) as err:
        parse_linkage(data, "huge.json")
    assert err.value.field == "joints.q1.xy[0]" and "within +-1e+06" in err.value.reason
    data = lk.to_json()
    data["pose_angles_deg"] = [53.13010235415598 + 0.01 * i for i in range(101)]
    with pytest.raises(LinkageError) as err:
        parse_linkage(data, "many.json")
    assert err.value.field == "pose_angles_deg"
    assert "at most 100 angles, got 101" in err.value.reason
