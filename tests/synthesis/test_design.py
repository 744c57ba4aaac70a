"""Reading, validating and writing design.json (synthesis/design.py)."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from linkwright.synthesis.design import (
    DESIGN_FORMAT,
    MAX_POLYGON_POINTS,
    SearchSettings,
    Weights,
    load_design,
    parse_design,
    save_design,
)
from linkwright.synthesis.errors import DesignError
from linkwright.synthesis.geometry import signed_area

SOURCE = "design.json"


class _Delete:
    def __repr__(self) -> str:
        return "DELETE"


DELETE = _Delete()  # marks a key to remove in a rejection case


def minimal() -> dict[str, Any]:
    """The smallest valid design: required keys only, one moving body, two poses."""
    return {
        "format": DESIGN_FORMAT,
        "name": "minimal",
        "fixed_bodies": [],
        "moving_bodies": [
            {
                "name": "bed",
                "polygon": [[0, 0], [50, 0], [50, 140], [0, 140]],
                "poses": [
                    {"x": 305, "y": 50, "theta_deg": 0},
                    {"x": 296, "y": 187, "theta_deg": 6},
                ],
                "linkage_region": [[180, -90], [360, -90], [360, 70], [180, 70]],
            }
        ],
    }


def full() -> dict[str, Any]:
    """Every key present: two fixed bodies, two moving bodies, three poses, an avoid region."""
    data = minimal()
    data["fixed_bodies"] = [
        {"name": "wall", "polygon": [[0, 0], [300, 0], [300, 50], [0, 50]]},
        {"name": "floor", "polygon": [[0, -10], [400, -10], [400, 0]]},
    ]
    bed = data["moving_bodies"][0]
    bed["poses"].append({"x": 280.5, "y": 220.25, "theta_deg": 47.5})
    lid = {
        "name": "lid",
        "polygon": [[0, 0], [30, 0], [15, 20]],
        "poses": [
            {"x": 10, "y": 20, "theta_deg": -12.345678},
            {"x": 11, "y": 21, "theta_deg": 0.1},
            {"x": 12, "y": 22, "theta_deg": 179.9},
        ],
        "linkage_region": [[0, 0], [100, 0], [100, 100], [0, 100]],
    }
    data["moving_bodies"].append(lid)
    data["units"] = "mm"
    data["avoid_regions"] = [[[500, 500], [600, 500], [600, 600]]]
    data["mechanism"] = "multibar"
    data["weights"] = {"accuracy": 2, "smoothness": 0.5, "location": 3, "size": 0}
    data["search"] = {
        "samples": 500,
        "sigma": 0.25,
        "particles": 10,
        "iterations": 3,
        "min_transmission_deg": 15,
        "step_deg": 2.5,
        "seed": 7,
    }
    return data


def set_at(data: Any, path: tuple[Any, ...], value: Any) -> None:
    """Set (or with `DELETE`, remove) the item at `path`, a tuple of keys and indices."""
    for step in path[:-1]:
        data = data[step]
    if value is DELETE:
        del data[path[-1]]
    else:
        data[path[-1]] = value


def rejected(data: object) -> DesignError:
    with pytest.raises(DesignError) as e:
        parse_design(data, SOURCE)
    assert e.value.source == SOURCE
    return e.value


# --- valid designs ----------------------------------------------------------------------


def test_minimal_design_parses_with_defaults() -> None:
    design = parse_design(minimal(), SOURCE)
    assert design.name == "minimal"
    assert design.units == "mm"
    assert design.mechanism == "auto"
    assert design.fixed_bodies == ()
    assert design.avoid_regions == ()
    assert design.weights == Weights(accuracy=1.0, smoothness=1.0, location=10.0, size=1.0)
    assert design.search == SearchSettings(
        samples=100000,
        sigma=0.5,
        particles=100,
        iterations=20,
        min_transmission_deg=10.0,
        step_deg=1.0,
        seed=0,
    )
    assert (design.n_bodies, design.n_poses) == (1, 2)
    bed = design.moving_body("bed")
    np.testing.assert_array_equal(bed.pose_array(), [[305, 50, 0], [296, 187, math.radians(6)]])
    assert bed.polygon.dtype == np.float64 and bed.polygon.shape == (4, 2)
    assert bed.bounding_box_min_side_mm() == 50.0


def test_partial_settings_keep_the_other_defaults() -> None:
    data = minimal()
    data["weights"] = {"location": 2}
    data["search"] = {"seed": 3, "sigma": 0}
    design = parse_design(data, SOURCE)
    assert design.weights == Weights(location=2.0)
    assert design.search == SearchSettings(seed=3, sigma=0.0)
    assert isinstance(design.search.sigma, float) and isinstance(design.search.seed, int)


def test_full_design_counts_and_lookup() -> None:
    design = parse_design(full(), SOURCE)
    assert (design.n_bodies, design.n_poses) == (2, 3)
    assert design.moving_body("lid").name == "lid"
    with pytest.raises(ValueError, match="bed, lid"):
        design.moving_body("wall")  # a fixed body is not a moving body


def test_arrays_are_read_only() -> None:
    design = parse_design(full(), SOURCE)
    for array in (
        design.fixed_bodies[0].polygon,
        design.moving_bodies[0].polygon,
        design.moving_bodies[0].linkage_region,
        design.avoid_regions[0],
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[0, 0] = 1.0


def test_parsing_does_not_keep_references_to_the_input() -> None:
    data = full()
    design = parse_design(data, SOURCE)
    data["moving_bodies"][0]["polygon"][0][0] = 99
    assert design == parse_design(full(), SOURCE)


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("avoid_regions", 0, 1, 0), 601),
        (("moving_bodies", 1, "poses", 2, "theta_deg"), 179.8),
        (("moving_bodies", 0, "linkage_region", 0, 1), -91),
        (("fixed_bodies", 0, "polygon", 2, 1), 51),
        (("moving_bodies", 1, "name"), "cover"),
        (("weights", "size"), 0.1),
        (("search", "seed"), 8),
    ],
)
def test_equality_sees_a_change(path: tuple[Any, ...], value: object) -> None:
    # The round-trip tests below rely on ==; it must be able to say no.
    changed = full()
    set_at(changed, path, value)
    assert parse_design(full(), SOURCE) == parse_design(full(), SOURCE)
    assert parse_design(full(), SOURCE) != parse_design(changed, SOURCE)


def test_round_trip_parse_to_json_parse() -> None:
    design = parse_design(full(), SOURCE)
    written = design.to_json()
    assert parse_design(written, SOURCE) == design
    # Angles come back as the degrees the person typed, not 6.000000000000001.
    lid_angles = [pose["theta_deg"] for pose in written["moving_bodies"][1]["poses"]]
    assert lid_angles == [-12.345678, 0.1, 179.9]
    assert set(written["weights"]) == {"accuracy", "smoothness", "location", "size"}
    assert written["search"]["samples"] == 500


def test_round_trip_of_defaults_writes_them_in_full() -> None:
    written = parse_design(minimal(), SOURCE).to_json()
    assert written["weights"] == {"accuracy": 1.0, "smoothness": 1.0, "location": 10.0, "size": 1.0}
    assert written["search"]["samples"] == 100000 and written["mechanism"] == "auto"
    assert parse_design(written, SOURCE) == parse_design(minimal(), SOURCE)


def test_round_trip_is_exact_for_typed_angles() -> None:
    rng = np.random.default_rng(0)
    typed = [
        round(float(v), int(k))
        for v, k in zip(rng.uniform(-720, 720, 500), rng.integers(0, 7, 500), strict=True)
    ]
    data = minimal()
    for theta_deg in typed:
        data["moving_bodies"][0]["poses"][1]["theta_deg"] = theta_deg
        design = parse_design(data, SOURCE)
        written = design.to_json()
        assert written["moving_bodies"][0]["poses"][1]["theta_deg"] == theta_deg
        assert parse_design(written, SOURCE) == design


def test_save_then_load(tmp_path: Path) -> None:
    design = parse_design(full(), SOURCE)
    path = tmp_path / "design.json"
    save_design(design, path)
    assert load_design(path) == design
    text = path.read_text(encoding="utf-8")
    assert text.startswith('{\n  "format": "linkwright/design@1"') and text.endswith("}\n")
    assert [p.name for p in tmp_path.iterdir()] == ["design.json"]  # no temporary file left behind


def test_save_replaces_an_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    path.write_text("not a design", encoding="utf-8")
    design = parse_design(minimal(), SOURCE)
    save_design(design, str(path))
    assert load_design(str(path)) == design
    assert [p.name for p in tmp_path.iterdir()] == ["design.json"]


@pytest.mark.parametrize(
    "where",
    [
        ("fixed_bodies", 0, "polygon"),
        ("moving_bodies", 0, "polygon"),
        ("moving_bodies", 0, "linkage_region"),
        ("avoid_regions", 0),
    ],
)
def test_clockwise_polygon_is_normalised(where: tuple[Any, ...]) -> None:
    clockwise = [[0.0, 0.0], [0.0, 40.0], [30.0, 40.0], [30.0, 0.0]]
    assert signed_area(clockwise) < 0
    data = full()
    set_at(data, where, clockwise)
    written = parse_design(data, SOURCE).to_json()
    polygon = written
    for step in where:
        polygon = polygon[step]
    assert signed_area(polygon) == pytest.approx(1200.0)
    assert sorted(map(tuple, polygon)) == sorted(map(tuple, clockwise))
    assert polygon[0] == clockwise[0]  # the first vertex stays first


def test_thin_but_real_polygon_is_accepted() -> None:
    # The area tolerance is relative: a 1000 x 0.01 mm sliver is a polygon.
    data = minimal()
    data["moving_bodies"][0]["polygon"] = [[0, 0], [1000, 0], [1000, 0.01], [0, 0.01]]
    body = parse_design(data, SOURCE).moving_bodies[0]
    assert body.bounding_box_min_side_mm() == pytest.approx(0.01)


def test_settings_at_their_bounds_are_accepted() -> None:
    data = minimal()
    data["weights"] = {"accuracy": 0, "smoothness": 0, "location": 0, "size": 0}
    data["search"] = {"sigma": 0, "iterations": 0, "min_transmission_deg": 0, "step_deg": 45}
    data["search"].update({"samples": 1, "particles": 1, "seed": 0})
    search = parse_design(data, SOURCE).search
    assert (search.min_transmission_deg, search.step_deg, search.iterations) == (0.0, 45.0, 0)


def test_slider_crank_with_one_body_is_accepted() -> None:
    data = minimal()
    data["mechanism"] = "slider_crank"
    assert parse_design(data, SOURCE).mechanism == "slider_crank"


# --- rejections: whole file -------------------------------------------------------------


@pytest.mark.parametrize("data", [[1, 2], "design", None, 3])
def test_top_level_not_an_object(data: object) -> None:
    error = rejected(data)
    assert error.field is None
    assert "JSON object" in error.reason


@pytest.mark.parametrize(
    ("value", "keyword"),
    [(DELETE, "missing"), ("linkwright/design@2", "'linkwright/design@2'"), (1, "got 1")],
)
def test_format_missing_or_wrong(value: object, keyword: str) -> None:
    data = full()
    set_at(data, ("format",), value)
    error = rejected(data)
    assert error.field == "format"
    assert keyword in error.reason and DESIGN_FORMAT in error.reason


def test_format_is_checked_before_anything_else() -> None:
    error = rejected({"format": "linkwright/linkage@1", "joints": {}})
    assert error.field == "format"


def test_not_json_file(tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    path.write_text('{"format": "linkwright/design@1",\n  "name": }', encoding="utf-8")
    with pytest.raises(DesignError) as e:
        load_design(path)
    assert e.value.source == str(path) and e.value.field is None
    assert "not valid JSON" in e.value.reason and "line 2, column 11" in e.value.reason


def test_four_identical_poses_are_rejected() -> None:
    """Used to be accepted, and synthesized with a full sweep."""
    data = minimal()
    data["moving_bodies"][0]["poses"] = [{"x": 305, "y": 50, "theta_deg": 0}] * 4
    error = rejected(data)
    assert error.field == "moving_bodies[0].poses[1]"
    assert "the same as poses[0] for body 'bed'" in error.reason


def test_a_step_where_no_body_moves_is_rejected_and_one_still_body_is_not() -> None:
    data = full()
    bed, lid = data["moving_bodies"]
    lid["poses"][2] = dict(lid["poses"][1])  # the lid rests while the bed moves: fine
    parse_design(data, "design.json")
    bed["poses"][2] = dict(bed["poses"][1])
    error = rejected(data)
    assert error.field == "moving_bodies[0].poses[2]"
    assert "the same as poses[1] for every moving body" in error.reason


def test_an_integer_of_5000_digits_is_named_not_a_traceback(tmp_path: Path) -> None:
    text = json.dumps(minimal()).replace('"x": 296', '"x": ' + "9" * 5000)
    path = tmp_path / "design.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DesignError) as e:
        load_design(path)
    assert e.value.field is None and "an integer of more than 4300 digits" in e.value.reason


def test_a_file_too_large_is_refused_before_it_is_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "design.json"
    path.write_text(json.dumps(minimal()), encoding="utf-8")
    monkeypatch.setattr("linkwright.synthesis.fileio.MAX_FILE_BYTES", 100)
    with pytest.raises(DesignError, match=r"bytes is more than the 100 a file may have"):
        load_design(path)


def test_nan_literal_in_file(tmp_path: Path) -> None:
    # Python's json accepts NaN; the validator must still name the field.
    text = json.dumps(minimal()).replace('"x": 296', '"x": NaN')
    assert "NaN" in text
    path = tmp_path / "design.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DesignError) as e:
        load_design(path)
    assert e.value.field == "moving_bodies[0].poses[1].x"
    assert "finite number" in e.value.reason and "NaN" in e.value.reason


def test_duplicate_key_in_file(tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    path.write_text('{"format": "linkwright/design@1", "name": "a", "name": "b"}', "utf-8")
    with pytest.raises(DesignError) as e:
        load_design(path)
    assert e.value.field is None and "'name' appears twice" in e.value.reason


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DesignError) as e:
        load_design(tmp_path / "absent.json")
    assert e.value.field is None and "cannot read" in e.value.reason


def test_file_with_a_byte_order_mark_loads(tmp_path: Path) -> None:
    path = tmp_path / "design.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(minimal()).encode())
    assert load_design(path) == parse_design(minimal(), SOURCE)


# --- rejections: fields -----------------------------------------------------------------

MOVING_KEYS = "allowed: name, polygon, poses, linkage_region"

FIELD_CASES = [
    # top level
    (("colour",), "red", "colour", "unknown key 'colour'; allowed: format, name, units"),
    (("name",), DELETE, "name", "missing"),
    (("fixed_bodies",), DELETE, "fixed_bodies", "missing"),
    (("moving_bodies",), DELETE, "moving_bodies", "missing"),
    (("name",), "", "name", "non-empty string, got ''"),
    (("name",), 7, "name", "non-empty string, got 7"),
    (("units",), "in", "units", "expected one of 'mm', got 'in'"),
    (("mechanism",), "fourbar", "mechanism", "'multibar', 'slider_crank', got 'fourbar'"),
    (("fixed_bodies",), {}, "fixed_bodies", "a list of bodies, got an object"),
    (("moving_bodies",), [], "moving_bodies", "non-empty list of moving bodies, got []"),
    (("moving_bodies",), "bed", "moving_bodies", "non-empty list"),
    (("avoid_regions",), "none", "avoid_regions", "a list of polygons"),
    (("weights",), [1, 1], "weights", "an object with keys accuracy"),
    (("search",), 5, "search", "an object with keys samples"),
    # bodies
    (("fixed_bodies", 0), "wall", "fixed_bodies[0]", "an object with keys name, polygon"),
    (("fixed_bodies", 0, "colour"), 1, "fixed_bodies[0].colour", "allowed: name, polygon"),
    (("fixed_bodies", 0, "name"), DELETE, "fixed_bodies[0].name", "missing"),
    (("fixed_bodies", 0, "polygon"), DELETE, "fixed_bodies[0].polygon", "missing"),
    (("fixed_bodies", 1, "name"), None, "fixed_bodies[1].name", "non-empty string, got null"),
    (("moving_bodies", 1), [], "moving_bodies[1]", "an object with keys name"),
    (("moving_bodies", 1, "colour"), 1, "moving_bodies[1].colour", MOVING_KEYS),
    (("moving_bodies", 0, "name"), DELETE, "moving_bodies[0].name", "missing"),
    (("moving_bodies", 0, "polygon"), DELETE, "moving_bodies[0].polygon", "missing"),
    (("moving_bodies", 0, "poses"), DELETE, "moving_bodies[0].poses", "missing"),
    (("moving_bodies", 0, "linkage_region"), DELETE, "moving_bodies[0].linkage_region", "miss"),
    (("moving_bodies", 0, "name"), "", "moving_bodies[0].name", "non-empty string"),
    # poses
    (("moving_bodies", 0, "poses"), {}, "moving_bodies[0].poses", "at least 2 poses"),
    (("moving_bodies", 0, "poses", 0), 3, "moving_bodies[0].poses[0]", "keys x, y, theta_deg"),
    (("moving_bodies", 0, "poses", 0, "z"), 0, "moving_bodies[0].poses[0].z", "unknown key 'z'"),
    (("moving_bodies", 1, "poses", 2, "x"), DELETE, "moving_bodies[1].poses[2].x", "missing"),
    (("moving_bodies", 0, "poses", 1, "y"), DELETE, "moving_bodies[0].poses[1].y", "missing"),
    (
        ("moving_bodies", 0, "poses", 0, "theta_deg"),
        DELETE,
        "moving_bodies[0].poses[0].theta_deg",
        "missing",
    ),
    (
        ("moving_bodies", 1, "poses", 2, "x"),
        "abc",
        "moving_bodies[1].poses[2].x",
        "number, got 'abc'",
    ),
    (("moving_bodies", 0, "poses", 0, "x"), True, "moving_bodies[0].poses[0].x", "got true"),
    (("moving_bodies", 0, "poses", 0, "x"), None, "moving_bodies[0].poses[0].x", "got null"),
    (("moving_bodies", 0, "poses", 0, "y"), math.inf, "moving_bodies[0].poses[0].y", "Infinity"),
    (("moving_bodies", 0, "poses", 0, "y"), -math.inf, "moving_bodies[0].poses[0].y", "finite"),
    (
        ("moving_bodies", 0, "poses", 1, "theta_deg"),
        math.nan,
        "moving_bodies[0].poses[1].theta_deg",
        "NaN",
    ),
    (("moving_bodies", 0, "poses", 1, "x"), 10**400, "moving_bodies[0].poses[1].x", "finite"),
    (("moving_bodies", 0, "poses", 1, "x"), [1], "moving_bodies[0].poses[1].x", "got [1]"),
    # weights
    (("weights", "speed"), 1, "weights.speed", "allowed: accuracy, smoothness, location, size"),
    (("weights", "location"), -1, "weights.location", "number in [0, 1e+06], got -1"),
    (("weights", "size"), math.nan, "weights.size", "in [0, 1e+06], got NaN"),
    (("weights", "accuracy"), "1", "weights.accuracy", "got '1'"),
    (("weights", "smoothness"), False, "weights.smoothness", "got false"),
    # search
    (("search", "jobs"), 2, "search.jobs", "allowed: samples, sigma, particles, iterations"),
    (("search", "samples"), 0, "search.samples", "integer in [1, 10000000], got 0"),
    (("search", "samples"), True, "search.samples", "integer in [1, 10000000], got true"),
    (("search", "samples"), 10.0, "search.samples", "integer in [1, 10000000], got 10.0"),
    (("search", "samples"), "10", "search.samples", "got '10'"),
    (("search", "sigma"), -0.1, "search.sigma", "number in [0, 10], got -0.1"),
    (("search", "sigma"), math.inf, "search.sigma", "got Infinity"),
    (("search", "particles"), 0, "search.particles", "integer in [1, 100000]"),
    (("search", "iterations"), -1, "search.iterations", "integer in [0, 10000], got -1"),
    (("search", "iterations"), 2.5, "search.iterations", "integer in [0, 10000]"),
    (("search", "min_transmission_deg"), 90, "search.min_transmission_deg", "in [0, 90), got 90"),
    (("search", "min_transmission_deg"), -1, "search.min_transmission_deg", "in [0, 90)"),
    (("search", "step_deg"), 0, "search.step_deg", "in [0.01, 45], got 0"),
    (("search", "step_deg"), 45.5, "search.step_deg", "in [0.01, 45], got 45.5"),
    (("search", "seed"), -1, "search.seed", "integer in [0, 9223372036854775807], got -1"),
    (("search", "seed"), 1.5, "search.seed", "integer in [0, "),
    # bounds: one number must not ask for unbounded work (issue 15)
    (("search", "samples"), 10**12, "search.samples", "in [1, 10000000], got 1000000000000"),
    (("search", "step_deg"), 1e-9, "search.step_deg", "in [0.01, 45], got 1e-09"),
    (("search", "particles"), 10**9, "search.particles", "in [1, 100000]"),
    (("search", "iterations"), 10**9, "search.iterations", "in [0, 10000]"),
    (("weights", "accuracy"), 1e308, "weights.accuracy", "in [0, 1e+06], got 1e+308"),
    (
        ("moving_bodies", 0, "poses"),
        [{"x": i, "y": 0, "theta_deg": 0} for i in range(101)],
        "moving_bodies[0].poses",
        "at most 100 items, got 101",
    ),
    (("moving_bodies",), [{}] * 17, "moving_bodies", "at most 16 items, got 17"),
    (("fixed_bodies",), [{}] * 1001, "fixed_bodies", "at most 1000 items, got 1001"),
    (("avoid_regions",), [[]] * 1001, "avoid_regions", "at most 1000 items, got 1001"),
    (("search", "sigma"), 1e200, "search.sigma", "in [0, 10]"),
    (("moving_bodies", 0, "poses", 1, "x"), 1e200, "moving_bodies[0].poses[1].x", "+-1e+06"),
    (
        ("moving_bodies", 0, "poses", 1, "theta_deg"),
        1e6,
        "moving_bodies[0].poses[1].theta_deg",
        "within +-3600, got 1e+06",
    ),
    (("fixed_bodies", 0, "polygon", 0, 0), -2e6, "fixed_bodies[0].polygon[0][0]", "+-1e+06"),
]


@pytest.mark.parametrize(
    ("path", "value", "field", "keyword"),
    FIELD_CASES,
    ids=[f"{case[2]}={repr(case[1])[:20]}" for case in FIELD_CASES],
)
def test_bad_field_is_rejected(
    path: tuple[Any, ...], value: object, field: str, keyword: str
) -> None:
    data = full()
    set_at(data, path, value)
    error = rejected(data)
    assert error.field == field
    assert keyword in error.reason


@pytest.mark.parametrize(
    ("first", "second", "field", "first_field"),
    [
        (("fixed_bodies", 0), ("moving_bodies", 0), "moving_bodies[0].name", "fixed_bodies[0]"),
        (("moving_bodies", 0), ("moving_bodies", 1), "moving_bodies[1].name", "moving_bodies[0]"),
        (("fixed_bodies", 0), ("fixed_bodies", 1), "fixed_bodies[1].name", "fixed_bodies[0]"),
    ],
)
def test_duplicate_body_names(
    first: tuple[Any, ...], second: tuple[Any, ...], field: str, first_field: str
) -> None:
    data = full()
    set_at(data, (*first, "name"), "twin")
    set_at(data, (*second, "name"), "twin")
    error = rejected(data)
    assert error.field == field
    assert "duplicate body name 'twin'" in error.reason
    assert f"also {first_field}.name" in error.reason


def test_too_few_poses() -> None:
    data = minimal()
    del data["moving_bodies"][0]["poses"][1]
    error = rejected(data)
    assert error.field == "moving_bodies[0].poses"
    assert "at least 2 poses" in error.reason


def test_moving_bodies_with_different_pose_counts() -> None:
    data = full()
    del data["moving_bodies"][1]["poses"][2]
    error = rejected(data)
    assert error.field == "moving_bodies[1].poses"
    assert "'lid' has 2 poses" in error.reason and "'bed' has 3" in error.reason


def test_slider_crank_needs_exactly_one_moving_body() -> None:
    data = full()
    data["mechanism"] = "slider_crank"
    error = rejected(data)
    assert error.field == "mechanism"
    assert "exactly 1" in error.reason and "got 2" in error.reason


# --- rejections: polygons, wherever a polygon is expected -------------------------------

POLYGONS = [
    (("fixed_bodies", 1, "polygon"), "fixed_bodies[1].polygon"),
    (("moving_bodies", 0, "polygon"), "moving_bodies[0].polygon"),
    (("moving_bodies", 1, "linkage_region"), "moving_bodies[1].linkage_region"),
    (("avoid_regions", 0), "avoid_regions[0]"),
]

SQUARE = [[0, 0], [10, 0], [10, 10], [0, 10]]

POLYGON_DEFECTS = [
    # (polygon, suffix of the field path, keyword of the message)
    ("square", "", "at least 3 points"),
    ([[0, 0], [1, 0]], "", "at least 3 points"),
    ([[0, 0], [10, 0], [10, 10, 0], [0, 10]], "[2]", "a point [x, y], got [10, 10, 0]"),
    ([[0, 0], [10, 0], 10, [0, 10]], "[2]", "a point [x, y], got 10"),
    ([[0, 0], [10, 0], [10, "abc"], [0, 10]], "[2][1]", "finite number, got 'abc'"),
    ([[0, 0], [10, 0], [10, math.nan], [0, 10]], "[2][1]", "finite number, got NaN"),
    ([[0, 0], [10, 0], [math.inf, 10], [0, 10]], "[2][0]", "finite number, got Infinity"),
    ([[0, 0], [10, 0], [10, True], [0, 10]], "[2][1]", "finite number, got true"),
    ([[0, 0], [10, 0], [10, 0], [10, 10], [0, 10]], "[2]", "repeats point 1"),
    ([*SQUARE, [0, 0]], "[4]", "repeats the first point"),
    ([[0, 0], [5, 0], [10, 0]], "", "nonzero area"),
    ([[0, 0], [1e-6, 0], [2e-6, 1e-21]], "", "nonzero area"),  # collinear at any scale
    ([[0, 0], [10, 10], [10, 0], [0, 10]], "", "Self-intersection"),  # a bow tie: area 0 too
    ([[0, 0], [20, 10], [20, 0], [0, 10]], "", "Self-intersection"),
    ([[0, 0], [10, 0], [10, 10], [5, 0], [0, 10]], "", "simple polygon"),  # touches an edge
]


@pytest.mark.parametrize(("where", "field"), POLYGONS, ids=[p[1] for p in POLYGONS])
@pytest.mark.parametrize(
    ("polygon", "suffix", "keyword"),
    POLYGON_DEFECTS,
    ids=[defect[2] + defect[1] for defect in POLYGON_DEFECTS],
)
def test_bad_polygon_is_rejected(
    where: tuple[Any, ...], field: str, polygon: object, suffix: str, keyword: str
) -> None:
    data = full()
    set_at(data, where, copy.deepcopy(polygon))
    error = rejected(data)
    assert error.field == field + suffix
    assert keyword in error.reason


def test_dataclasses_check_their_own_invariants() -> None:
    # For designs built in code rather than read from a file.
    design = parse_design(full(), SOURCE)
    bed, lid = design.moving_bodies
    with pytest.raises(ValueError, match="different numbers of poses"):
        replace(design, moving_bodies=(bed, replace(lid, poses=lid.poses[:2])))
    with pytest.raises(ValueError, match="counter-clockwise"):
        replace(bed, polygon=bed.polygon[::-1])
    with pytest.raises(ValueError, match="shape"):
        replace(bed, linkage_region=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="unique"):
        replace(design, moving_bodies=(bed, replace(lid, name="bed")))


def test_an_outline_of_too_many_points_is_rejected() -> None:
    """A 2.3M-point polygon ran without end; outlines stop at MAX_POLYGON_POINTS."""
    data = full()
    t = np.linspace(0.0, 2.0 * np.pi, MAX_POLYGON_POINTS + 1, endpoint=False)
    set_at(data, ("fixed_bodies", 0, "polygon"), np.c_[np.cos(t), np.sin(t)].tolist())
    error = rejected(data)
    assert error.field == "fixed_bodies[0].polygon"
    assert f"at most {MAX_POLYGON_POINTS} points, got {MAX_POLYGON_POINTS + 1}" in error.reason
    set_at(data, ("fixed_bodies", 0, "polygon"), (100 * np.c_[np.cos(t), np.sin(t)])[::2].tolist())
    parse_design(data, "fine")  # half as many: accepted
