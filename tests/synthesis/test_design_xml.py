"""The original tool's design files read as a `Design` (synthesis/design_xml.py), and
``linkwright import``, ``simulate`` and ``synth`` taking them."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from linkwright import cli
from linkwright.synthesis.design import Design, load_design, parse_design, read_design, save_design
from linkwright.synthesis.design_xml import MAX_FILE_BYTES, load_xml_design
from linkwright.synthesis.errors import DesignError, InputError
from linkwright.synthesis.geometry import signed_area
from linkwright.synthesis.linkage import Linkage, chain_linkage, save_linkage

Problem = Callable[[list[float]], tuple[Design, Linkage]]

# The bed of the tool's bed.xml, cut down: a slab, and a 5 x -14 board in three poses whose
# last angle is written as -4.708 rad (the orientation of +1.575 rad).
BED = """<design author="Gen Nishida" version="1.0" date="11/06/2017">
    <fixed_body type="rectangle">
        <pose y="0" x="0" theta="0"/>
        <params width="30" height="5"/>
    </fixed_body>
    <moving_body>
        <shape type="rectangle">
            <pose y="5" x="30.50000000000001" theta="0"/>
            <params width="5" height="-14"/>
        </shape>
        <shape type="rectangle">
            <pose y="18.71162803965818" x="29.60562227385768" theta="0.1011965966177499"/>
            <params width="5" height="-14"/>
        </shape>
        <shape type="rectangle">
            <pose y="5.471651968704812" x="16.01018911324163" theta="-4.708336317668167"/>
            <params width="5" height="-14"/>
        </shape>
        <linkage_region type="polygon">
            <pose y="7" x="18" theta="0"/>
            <point y="0" x="0"/>
            <point y="0" x="18"/>
            <point y="-16" x="18"/>
            <point y="-16" x="0"/>
        </linkage_region>
    </moving_body>
</design>
"""


SHAPES = BED[BED.index("        <shape") : BED.index("        <linkage_region")]
MOVING = BED[BED.index("    <moving_body>") : BED.index("</moving_body>") + len("</moving_body>")]


def board(poses: list[tuple[float, float, float]]) -> str:
    """BED's moving body with one <shape> per pose (x, y [units], theta [rad])."""
    shapes = "".join(
        f'<shape type="rectangle"><pose x="{x!r}" y="{y!r}" theta="{theta!r}"/>'
        '<params width="5" height="-14"/></shape>\n'
        for x, y, theta in poses
    )
    return MOVING.replace(SHAPES, shapes)


def write(tmp_path: Path, text: str, name: str = "bed.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def with_fixed(shape: str) -> str:
    """BED with ``shape`` (a <fixed_body> element) as its only fixed body."""
    start = BED.index("    <fixed_body")
    end = BED.index("</fixed_body>") + len("</fixed_body>")
    return BED[:start] + shape + BED[end:]


def design_xml(design: Design, mm_per_unit: float = 10.0) -> str:
    """`design` written as the tool writes it: every polygon as <point>s, in scene units.

    The fixed bodies and regions at the zero pose; each body's own avoid regions (the tool
    has no other kind).
    """

    def points(polygon: np.ndarray) -> str:
        return "".join(
            f'<point x="{float(x) / mm_per_unit!r}" y="{float(y) / mm_per_unit!r}"/>'
            for x, y in polygon
        )

    zero = '<pose x="0" y="0" theta="0"/>'
    parts = ["<design>"]
    for body in design.fixed_bodies:
        parts.append(f'<fixed_body type="polygon">{zero}{points(body.polygon)}</fixed_body>')
    for body in design.moving_bodies:
        parts.append("<moving_body>")
        for pose in body.poses:
            x, y = float(pose.x_mm) / mm_per_unit, float(pose.y_mm) / mm_per_unit
            parts.append(
                f'<shape type="polygon"><pose theta="{pose.theta_rad!r}" x="{x!r}" y="{y!r}"/>'
                f"{points(body.polygon)}</shape>"
            )
        region = points(body.linkage_region)
        parts.append(f'<linkage_region type="polygon">{zero}{region}</linkage_region>')
        for avoid in body.avoid_regions:
            parts.append(f'<linkage_avoidance type="polygon">{zero}{points(avoid)}')
            parts.append("</linkage_avoidance>")
        parts.append("</moving_body>")
    parts.append("</design>")
    return "\n".join(parts)


# Shapes: world coordinates against a computation by hand ---------------------------------


def test_a_rectangle_is_its_box_rotated_then_moved(tmp_path: Path) -> None:
    shape = """<fixed_body type="rectangle">
        <pose x="1" y="2" theta="1.5707963267948966"/><params width="3" height="-2"/>
    </fixed_body>"""
    design = load_xml_design(write(tmp_path, with_fixed(shape)))
    # Local (0,0) (3,0) (3,-2) (0,-2); turned 90 deg, (x, y) -> (-y, x): (0,0) (0,3) (2,3)
    # (2,0); moved by (1, 2): (1,2) (1,5) (3,5) (3,2), clockwise because the height is
    # negative, so reversed from the first vertex; times 10 mm.
    expected = [[10.0, 20.0], [30.0, 20.0], [30.0, 50.0], [10.0, 50.0]]
    assert design.fixed_bodies[0].polygon.tolist() == expected
    assert design.fixed_bodies[0].name == "fixed1"


def test_a_polygon_is_its_points_rotated_then_moved(tmp_path: Path) -> None:
    shape = """<fixed_body type="polygon">
        <pose theta="3.141592653589793" y="0" x="2"/>
        <point x="0" y="0"/><point y="0" x="1"/><point x="0" y="1"/>
    </fixed_body>"""
    design = load_xml_design(write(tmp_path, with_fixed(shape)))
    # Half a turn: (x, y) -> (-x, -y), then + (2, 0); a rotation keeps it counter-clockwise.
    expected = [[20.0, 0.0], [10.0, 0.0], [20.0, -10.0]]
    assert design.fixed_bodies[0].polygon.tolist() == expected


def test_a_circle_is_the_ellipse_in_its_box(tmp_path: Path) -> None:
    x, y, theta, w, h = 5.0, 6.0, 0.3, 4.0, -2.0
    shape = f"""<fixed_body type="circle">
        <pose x="{x}" y="{y}" theta="{theta}"/><params width="{w}" height="{h}"/>
    </fixed_body>"""
    polygon = load_xml_design(write(tmp_path, with_fixed(shape))).fixed_bodies[0].polygon
    assert polygon.shape == (36, 2)
    # Back into the box's frame [units]: every point on the ellipse of semi-axes w/2, h/2
    # centred at (w/2, h/2).
    c, s = math.cos(theta), math.sin(theta)
    d = polygon / 10.0 - [x, y]
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)
    u = (local - [w / 2, h / 2]) / [w / 2, h / 2]
    np.testing.assert_allclose(np.hypot(u[:, 0], u[:, 1]), 1.0, atol=1e-6)
    # The inscribed 36-gon of an ellipse: (n / 2) a b sin(2 pi / n), counter-clockwise.
    a, b = abs(w) / 2 * 10, abs(h) / 2 * 10
    assert signed_area(polygon) == pytest.approx(18 * a * b * math.sin(2 * math.pi / 36))
    # Equal steps of the parameter: successive points turn by 10 degrees about the centre.
    steps = np.diff(np.unwrap(np.arctan2(u[:, 1], u[:, 0])))
    np.testing.assert_allclose(np.abs(steps), math.radians(10), atol=1e-6)


def test_repeated_points_are_dropped_as_the_tool_does(tmp_path: Path) -> None:
    shape = """<fixed_body type="polygon"><pose x="0" y="0" theta="0"/>
        <point x="0" y="0"/><point x="1" y="0"/><point x="1" y="0"/><point x="1" y="1"/>
        <point x="0" y="0"/>
    </fixed_body>"""
    polygon = load_xml_design(write(tmp_path, with_fixed(shape))).fixed_bodies[0].polygon
    assert polygon.tolist() == [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]


# Moving bodies, regions, scale ------------------------------------------------------------


def test_moving_body_poses_in_mm_and_degrees_unwrapped(tmp_path: Path) -> None:
    design = load_xml_design(write(tmp_path, BED))
    assert design.name == "bed" and design.mechanism == "auto"
    assert design.n_bodies == 1 and design.n_poses == 3
    body = design.moving_bodies[0]
    assert body.name == "body1"
    # (0,0) (50,0) (50,-140) (0,-140) runs clockwise: reversed from the first vertex.
    assert body.polygon.tolist() == [[0.0, 0.0], [0.0, -140.0], [50.0, -140.0], [50.0, 0.0]]
    first, second, third = body.poses
    assert (first.x_mm, first.y_mm, first.theta_rad) == (305.0, 50.0, 0.0)
    assert second.x_mm == pytest.approx(296.0562227385768, abs=1e-6)
    assert second.y_mm == pytest.approx(187.1162803965818, abs=1e-6)
    assert math.degrees(second.theta_rad) == pytest.approx(5.798137887, abs=1e-9)
    # -4.708 rad + one full turn: the board turns +90 degrees, not -270.
    assert third.theta_rad == pytest.approx(-4.708336317668167 + 2 * math.pi, abs=1e-10)
    assert math.degrees(third.theta_rad) == pytest.approx(90.232200469, abs=1e-9)
    region = [[180.0, 70.0], [180.0, -90.0], [360.0, -90.0], [360.0, 70.0]]
    assert body.linkage_region.tolist() == region
    assert design.avoid_regions == ()


def test_angles_turn_at_most_half_a_turn_from_the_one_before(tmp_path: Path) -> None:
    written = [7.0, 3.0, -3.0, -10.99283784946934]
    text = BED.replace(MOVING, board([(30.0, 5.0, theta) for theta in written]))
    thetas = [p.theta_rad for p in load_xml_design(write(tmp_path, text)).moving_bodies[0].poses]
    # By hand: 7 - 2 pi (= 0.717, into [-pi, pi)); 3 (2.28 rad on); -3 + 2 pi (3 -> -3 is
    # -6 rad, +0.283 the short way); -10.993 + 4 pi (= 1.573, 1.71 rad back from 3.283).
    expected = [7.0 - 2 * math.pi, 3.0, -3.0 + 2 * math.pi, -10.99283784946934 + 4 * math.pi]
    np.testing.assert_allclose(thetas, expected, atol=1e-10)


def test_avoidance_regions_are_each_bodys_own(tmp_path: Path) -> None:
    def avoid(x: float) -> str:
        return (
            f'<linkage_avoidance type="rectangle"><pose x="{x}" y="0" theta="0"/>'
            '<params width="2" height="-1"/></linkage_avoidance>\n'
        )

    two = MOVING.replace("</moving_body>", avoid(1) + avoid(4) + "</moving_body>")
    one = MOVING.replace("</moving_body>", avoid(7) + "</moving_body>")
    design = load_xml_design(write(tmp_path, BED.replace(MOVING, two + "\n" + one)))
    assert [b.name for b in design.moving_bodies] == ["body1", "body2"]
    # In file order, body1's two and body2's one: each a 20 x 10 mm box hanging from y = 0,
    # drawn clockwise (height < 0) and turned counter-clockwise from its first corner.
    own = [design.moving_bodies[0].avoid_regions, design.moving_bodies[1].avoid_regions]
    for regions, xs in zip(own, ((10.0, 40.0), (70.0,)), strict=True):
        assert len(regions) == len(xs)
        for region, x in zip(regions, xs, strict=True):
            assert region.tolist() == [[x, 0.0], [x, -10.0], [x + 20, -10.0], [x + 20, 0.0]]
    assert design.avoid_regions == ()


def test_mm_per_unit_scales_lengths_not_angles(tmp_path: Path) -> None:
    path = write(tmp_path, BED)
    ten, quarter = load_xml_design(path), load_xml_design(path, mm_per_unit=2.5)
    np.testing.assert_allclose(quarter.fixed_bodies[0].polygon * 4, ten.fixed_bodies[0].polygon)
    body, small = ten.moving_bodies[0], quarter.moving_bodies[0]
    np.testing.assert_allclose(small.polygon * 4, body.polygon)
    np.testing.assert_allclose(small.linkage_region * 4, body.linkage_region)
    scale = np.array([4.0, 4.0, 1.0])
    np.testing.assert_allclose(small.pose_array() * scale, body.pose_array(), atol=1e-5)
    with pytest.raises(ValueError, match="mm_per_unit"):
        load_xml_design(path, mm_per_unit=0.0)


def test_a_design_written_as_xml_reads_back(tmp_path: Path) -> None:
    design = parse_design(
        {
            "format": "linkwright/design@1",
            "name": "round-trip",
            "fixed_bodies": [
                {"name": "fixed1", "polygon": [[0, 0], [300, 0], [300, 50], [0, 50]]},
                {"name": "fixed2", "polygon": [[0, -10], [400, -10], [400, 0]]},
            ],
            "moving_bodies": [
                {
                    "name": "body1",
                    "polygon": [[0, 0], [50, 0], [50, 140], [0, 140]],
                    "poses": [
                        {"x": 305, "y": 50, "theta_deg": -170},
                        {"x": 296.5, "y": 187.25, "theta_deg": 175},
                        {"x": 280.125, "y": 220.75, "theta_deg": -160},
                    ],
                    "linkage_region": [[180, -90], [360, -90], [360, 70], [180, 70]],
                    "avoid_regions": [[[500, 500], [600, 500], [600, 600]]],
                },
                {
                    "name": "body2",
                    "polygon": [[0, 0], [30, 0], [15, 20]],
                    "poses": [
                        {"x": 10, "y": 20, "theta_deg": -12.345678},
                        {"x": 11, "y": 21, "theta_deg": 0.1},
                        {"x": 12, "y": 22, "theta_deg": 179.9},
                    ],
                    "linkage_region": [[0, 0], [100, 0], [100, 100], [0, 100]],
                },
            ],
        },
        "test",
    )
    for scale in (10.0, 1.0, 0.3):
        path = write(tmp_path, design_xml(design, scale), "round-trip.xml")
        back = load_xml_design(path, scale)
        # Scene units and back: equal to a nanometre. -170 -> 175 deg is -15 deg the short
        # way, so the second pose reads as -185 deg (and -160 deg follows it as written).
        expected = design.to_json()
        expected["moving_bodies"][0]["poses"][1]["theta_deg"] = -185.0
        assert _close(back.to_json(), expected)


def _close(a: object, b: object) -> bool:
    """JSON values equal, numbers within 1e-6."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(a - b) <= 1e-6
    return a == b


def test_read_design_takes_either_kind(tmp_path: Path) -> None:
    xml = write(tmp_path, BED, "BED.XML")
    design = read_design(xml)
    assert design == load_xml_design(xml)
    save_design(design, tmp_path / "design.json")
    assert read_design(tmp_path / "design.json") == design
    # Anything not .xml is design.json, whatever it holds.
    with pytest.raises(DesignError, match="not valid JSON"):
        read_design(write(tmp_path, BED, "bed.txt"))


# Bad files: each a DesignError naming the file and the element ----------------------------


def _mangled(old: str, new: str, count: int = 1) -> str:
    assert old in BED, old
    return BED.replace(old, new, count)


BAD = {
    "not XML": (
        "<design>\n  <fixed_body>\n</design>",
        "bed.xml: not valid XML: mismatched tag at line 3, column 3",
    ),
    "empty": ("", "bed.xml: not valid XML: no element found at line 1, column 1"),
    "wrong root": ("<scene/>", "bed.xml: scene: expected the root element <design>, got <scene>"),
    "unknown root child": (
        _mangled("    <moving_body>", "    <camera/>\n    <moving_body>"),
        "bed.xml: design/camera[1]: unexpected element <camera>; allowed in <design>: "
        "fixed_body, moving_body",
    ),
    "unknown body child": (
        _mangled("        <linkage_region", "        <linkage_regions/><linkage_region"),
        "bed.xml: design/moving_body[1]/linkage_regions[1]: unexpected element "
        "<linkage_regions>; allowed in a moving_body: shape, linkage_region, linkage_avoidance",
    ),
    "params in a polygon": (
        _mangled('<point y="0" x="0"/>', '<params width="1" height="1"/>'),
        "bed.xml: design/moving_body[1]/linkage_region/params: unexpected element <params>; "
        "allowed in a polygon: pose, point",
    ),
    "unknown shape type": (
        _mangled('<fixed_body type="rectangle">', '<fixed_body type="ellipse">'),
        "bed.xml: design/fixed_body[1]: attribute 'type' is 'ellipse'; expected one of "
        "'polygon', 'rectangle', 'circle'",
    ),
    "no shape type": (
        _mangled('<shape type="rectangle">', "<shape>"),
        "bed.xml: design/moving_body[1]/shape[1]: attribute 'type' is missing; expected one "
        "of 'polygon', 'rectangle', 'circle'",
    ),
    "no pose": (
        _mangled('<pose y="0" x="0" theta="0"/>', ""),
        "bed.xml: design/fixed_body[1]: missing <pose x y theta>",
    ),
    "two poses": (
        _mangled('<pose y="0" x="0" theta="0"/>', '<pose y="0" x="0" theta="0"/><pose/>'),
        "bed.xml: design/fixed_body[1]/pose[2]: a second <pose>",
    ),
    "no params": (
        _mangled('<params width="30" height="5"/>', ""),
        "bed.xml: design/fixed_body[1]: missing <params width height>",
    ),
    "no points": (
        BED[: BED.index('<point y="0" x="0"/>')] + BED[BED.index("</linkage_region>") :],
        "bed.xml: design/moving_body[1]/linkage_region: missing <point x y> elements",
    ),
    "missing attribute": (
        _mangled('<params width="30" height="5"/>', '<params width="30"/>'),
        "bed.xml: design/fixed_body[1]/params: attribute 'height' is missing; <params> needs "
        "width, height",
    ),
    "non-numeric theta": (
        _mangled('theta="0.1011965966177499"', 'theta="abc"'),
        "bed.xml: design/moving_body[1]/shape[2]/pose: attribute 'theta': expected a number, "
        "got 'abc'",
    ),
    "digits python would take": (
        _mangled('width="30"', 'width="3_0"'),
        "bed.xml: design/fixed_body[1]/params: attribute 'width': expected a number, got '3_0'",
    ),
    "non-ascii digits": (
        _mangled('width="30"', 'width="\u0663\u0660"'),  # Arabic-Indic 30: float() takes it
        "bed.xml: design/fixed_body[1]/params: attribute 'width': expected a number, got "
        "'\u0663\u0660'",
    ),
    "empty number": (
        _mangled('<point y="0" x="18"/>', '<point y="" x="18"/>'),
        "bed.xml: design/moving_body[1]/linkage_region/point[2]: attribute 'y': expected a "
        "number, got ''",
    ),
    "infinite": (
        _mangled('x="30.50000000000001"', 'x="inf"'),
        "bed.xml: design/moving_body[1]/shape[1]/pose: attribute 'x': expected a finite "
        "number, got 'inf'",
    ),
    "nan": (
        _mangled('height="5"', 'height="NaN"'),
        "bed.xml: design/fixed_body[1]/params: attribute 'height': expected a finite number",
    ),
    "overflow": (
        _mangled('<point y="-16" x="18"/>', '<point y="-16" x="1e999"/>'),
        "bed.xml: design/moving_body[1]/linkage_region/point[3]: attribute 'x': expected a "
        "finite number, got '1e999'",
    ),
    "zero width": (
        _mangled('width="30"', 'width="0"'),
        "bed.xml: design/fixed_body[1]/params: attribute 'width': expected a nonzero size",
    ),
    "no moving body": (
        BED[: BED.index("    <moving_body>")] + "</design>",
        "bed.xml: design: no <moving_body>",
    ),
    "a moving body without shapes": (
        BED.replace(MOVING, board([])),
        "bed.xml: design/moving_body[1]: expected a <shape> per key pose, at least 2, got 0",
    ),
    "one shape": (
        BED.replace(MOVING, board([(1.0, 2.0, 0.0)])),
        "bed.xml: design/moving_body[1]: expected a <shape> per key pose, at least 2, got 1",
    ),
    "different numbers of shapes": (
        _mangled("</design>", board([(1.0, 2.0, 0.0), (1.0, 3.0, 0.0)]) + "</design>"),
        "bed.xml: design/moving_body[2]: 2 <shape> elements but design/moving_body[1] has 3",
    ),
    "two linkage regions": (
        _mangled(
            "    </moving_body>",
            BED[BED.index("        <linkage_region") : BED.index("    </moving_body>")]
            + "    </moving_body>",
        ),
        "bed.xml: design/moving_body[1]/linkage_region[2]: a second <linkage_region>",
    ),
    "not rigid": (
        _mangled('<params width="5" height="-14"/>', '<params width="5" height="-14.5"/>', 2),
        "bed.xml: design/moving_body[1]/shape[3]: its outline differs from shape[1]'s",
    ),
    # What parse_design finds, told at the element it came from.
    "self-intersecting region": (
        _mangled('<point y="-16" x="18"/>\n            <point y="-16" x="0"/>',
                 '<point y="-16" x="0"/>\n            <point y="-16" x="18"/>'),
        "bed.xml: design/moving_body[1]/linkage_region: expected a simple polygon (edges must "
        "not cross), got Self-intersection",
    ),
    "two points": (
        with_fixed('<fixed_body type="polygon"><pose x="0" y="0" theta="0"/><point x="0" y="0"/>'
                   '<point x="1" y="0"/></fixed_body>'),
        "bed.xml: design/fixed_body[1]: expected a list of at least 3 points",
    ),
    "collinear avoidance": (
        _mangled("    </moving_body>", '<linkage_avoidance type="polygon"><pose x="0" y="0" '
                 'theta="0"/><point x="0" y="0"/><point x="1" y="1"/><point x="2" y="2"/>'
                 "</linkage_avoidance></moving_body>"),
        "bed.xml: design/moving_body[1]/linkage_avoidance[1]: expected a polygon with nonzero "
        "area, got collinear points",
    ),
    "a sliver of a body": (
        _mangled('height="-14"', 'height="-1e-12"', 3),
        "bed.xml: design/moving_body[1]/shape[1]: expected a list of at least 3 points",
    ),
}  # fmt: skip


@pytest.mark.parametrize(("text", "message"), BAD.values(), ids=BAD.keys())
def test_a_bad_file_names_the_element(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(DesignError) as info:
        load_xml_design(path)
    assert isinstance(info.value, InputError) and info.value.exit_status == 2
    assert str(info.value).startswith(str(tmp_path) + "/")
    assert message in str(info.value)


def test_attributes_the_reader_does_not_use_are_ignored(tmp_path: Path) -> None:
    text = _mangled('<shape type="rectangle">', '<shape subtype="2" type="rectangle">')
    (tmp_path / "a").mkdir()
    plain = load_xml_design(write(tmp_path, BED))
    assert load_xml_design(write(tmp_path / "a", text)) == plain


def test_what_is_not_a_readable_file(tmp_path: Path) -> None:
    with pytest.raises(DesignError, match=r"missing\.xml: cannot read the file: No such file"):
        load_xml_design(tmp_path / "missing.xml")
    (tmp_path / "folder.xml").mkdir()
    with pytest.raises(DesignError, match=r"folder\.xml: cannot read the file: not a regular"):
        load_xml_design(tmp_path / "folder.xml")
    huge = tmp_path / "huge.xml"
    with huge.open("wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)  # sparse: no disk used, and it must not be read
    with pytest.raises(DesignError, match=r"huge\.xml: the file is 20\.0 MB, more than the 20 MB"):
        load_xml_design(huge)


def test_an_entity_expansion_bomb_is_not_valid_xml(tmp_path: Path) -> None:
    entities = ['<!ENTITY e0 "0123456789">'] + [
        f'<!ENTITY e{i} "{f"&e{i - 1};" * 10}">' for i in range(1, 9)
    ]
    text = f"<!DOCTYPE design [{''.join(entities)}]><design>&e8;</design>"
    with pytest.raises(DesignError, match="not valid XML: limit on input amplification"):
        load_xml_design(write(tmp_path, text))


# The command line -------------------------------------------------------------------------


def test_import_writes_a_design_json_that_reads_back(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    xml = write(tmp_path, BED)
    out = tmp_path / "designs" / "bed.json"
    assert cli.main(["import", str(xml), "-o", str(out)]) == 0
    assert load_design(out) == load_xml_design(xml)
    stdout = capsys.readouterr().out
    assert stdout == (
        f"wrote {out}: bed, 1 fixed body, 1 moving body x 3 poses, 1 linkage region, "
        "0 avoid regions (1 unit = 10 mm)\n"
    )
    assert cli.main(["import", str(xml), "-o", str(out), "--mm-per-unit", "2"]) == 0
    assert load_design(out) == load_xml_design(xml, 2.0)
    assert load_design(out).moving_bodies[0].poses[0].x_mm == 61.0


@pytest.mark.parametrize("scale", ["0", "-1", "nan", "inf"])
def test_import_refuses_a_bad_scale(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], scale: str
) -> None:
    out = tmp_path / "bed.json"
    xml = write(tmp_path, BED)
    assert cli.main(["import", str(xml), "-o", str(out), "--mm-per-unit", scale]) == 2
    err = capsys.readouterr().err
    assert err.startswith("linkwright import: --mm-per-unit: must be a finite number > 0")
    assert not out.exists()


def test_import_of_a_bad_file_exits_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bed.json"
    xml = write(tmp_path, _mangled('theta="0.1011965966177499"', 'theta="abc"'))
    assert cli.main(["import", str(xml), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"linkwright import: {xml}: design/moving_body[1]/shape[2]/pose: attribute 'theta': "
        "expected a number, got 'abc'\n"
    )
    assert not out.exists()


def _as_imported(design: Design, linkage: Linkage) -> tuple[Design, Linkage]:
    """`design` and `linkage` with the body names an import gives (fixed1, body1, ...)."""
    data = design.to_json()
    for prefix, key in (("fixed", "fixed_bodies"), ("body", "moving_bodies")):
        for i, body in enumerate(data[key]):
            body["name"] = f"{prefix}{i + 1}"
    xy = {n: j.xy for n, j in zip(linkage.joint_names, linkage.joints, strict=True)}
    names = [f"body{i + 1}" for i in range(design.n_bodies)]
    return parse_design(data, "test"), chain_linkage(xy, names, linkage.pose_angles_deg)


def test_design_of_a_bad_xml_exits_2_before_any_stage(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    xml = write(tmp_path, _mangled('width="30"', 'width="wide"'))
    out = tmp_path / "out"
    assert cli.main(["design", str(xml), "-o", str(out), "--no-render"]) == 2
    err = capsys.readouterr().err
    assert f"{xml}: design/fixed_body[1]/params: attribute 'width': expected a number" in err
    assert not out.exists()


def test_simulate_takes_the_xml_as_it_takes_the_json(
    four_bar_problem: Problem, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design, linkage = _as_imported(*four_bar_problem([100.0, 171.3]))
    save_design(design, tmp_path / "design.json")
    save_linkage(linkage, tmp_path / "linkage.json")
    xml = write(tmp_path, design_xml(design), "plate.xml")
    for source, out in ((tmp_path / "design.json", "json"), (xml, "xml")):
        args = ["simulate", str(source), str(tmp_path / "linkage.json"), "-o", str(tmp_path / out)]
        assert cli.main(args) == 0
    capsys.readouterr()
    from_json = json.loads((tmp_path / "json" / "motion.json").read_text())
    from_xml = json.loads((tmp_path / "xml" / "motion.json").read_text())
    assert len(from_xml["crank_deg"]) > 10
    assert _close(from_xml, from_json)


def test_synth_takes_the_xml_and_writes_its_design_json(
    four_bar_problem: Problem, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design, _ = four_bar_problem([60.0, 120.0])
    xml = write(tmp_path, design_xml(design), "plate.xml")
    out = tmp_path / "out"
    assert cli.main(["synth", str(xml), "-o", str(out), "--samples", "500", "--jobs", "1"]) == 0
    capsys.readouterr()
    assert load_design(out / "design.json") == load_xml_design(xml)


# The multi-body tools' files (issue 28) ---------------------------------------------------

# Two fixed bodies (a turned rectangle and a polygon) and two moving bodies: the first with
# its own region, the second, a circle in two poses, with none.
TWO_BODIES = """<design author="Gen Nishida" version="1.0" date="05/15/2018">
    <fixed_body type="rectangle">
        <pose x="2" y="1" theta="0.5"/>
        <params width="10" height="-3"/>
    </fixed_body>
    <fixed_body type="polygon">
        <pose x="-4" y="6" theta="0"/>
        <point x="0" y="0"/><point x="3" y="0"/><point x="3" y="9"/>
    </fixed_body>
    <moving_body>
        <shape type="rectangle"><pose x="20" y="5" theta="0"/>
            <params width="4" height="2"/></shape>
        <shape type="rectangle"><pose x="22" y="9" theta="0.4"/>
            <params width="4" height="2"/></shape>
        <linkage_region type="polygon"><pose x="10" y="0" theta="0"/>
            <point x="0" y="0"/><point x="20" y="0"/><point x="20" y="20"/><point x="0" y="20"/>
        </linkage_region>
    </moving_body>
    <moving_body>
        <shape type="circle"><pose x="14" y="16" theta="0.3"/>
            <params width="6" height="4"/></shape>
        <shape type="circle"><pose x="15" y="20" theta="0.9"/>
            <params width="6" height="4"/></shape>
    </moving_body>
</design>
"""


def _world(x: float, y: float, theta: float, local: list[tuple[float, float]]) -> np.ndarray:
    """``local`` points placed by the pose (x, y, theta) [units, rad], by hand."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[x + c * u - s * v, y + s * u + c * v] for u, v in local])


def test_a_body_without_a_region_gets_the_tools_bounding_box(tmp_path: Path) -> None:
    design = load_xml_design(write(tmp_path, TWO_BODIES, "two.xml"))
    first, second = design.moving_bodies
    assert not first.region_defaulted and second.region_defaulted
    assert first.linkage_region.tolist() == [[100, 0], [300, 0], [300, 200], [100, 200]]
    # Canvas::calculateSolutions: the box around every fixed body's points and the body's
    # points at its first pose (the circle's 36, on the ellipse in its 6 x 4 box).
    a = 2 * np.pi * np.arange(36) / 36
    ellipse = [(3 + 3 * math.cos(t), 2 + 2 * math.sin(t)) for t in a]
    points = np.concatenate(
        [
            _world(2, 1, 0.5, [(0, 0), (10, 0), (10, -3), (0, -3)]),
            _world(-4, 6, 0.0, [(0, 0), (3, 0), (3, 9)]),
            _world(14, 16, 0.3, ellipse),
        ]
    )
    (x0, y0), (x1, y1) = points.min(axis=0) * 10, points.max(axis=0) * 10
    box = {(x0, y0), (x1, y0), (x1, y1), (x0, y1)}
    got = {tuple(p) for p in second.linkage_region.tolist()}
    assert len(got) == 4
    for corner in got:
        assert min(math.dist(corner, b) for b in box) < 1e-5
    assert signed_area(second.linkage_region) > 0.0
    # The second body's circles are read as circles: the same 36-gon at both poses.
    assert second.polygon.shape == (36, 2)
    assert [round(p.theta_rad, 9) for p in second.poses] == [0.3, 0.9]


def test_import_says_which_regions_were_defaulted_and_the_file_keeps_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    xml = write(tmp_path, TWO_BODIES, "two.xml")
    out = tmp_path / "two.json"
    assert cli.main(["import", str(xml), "-o", str(out)]) == 0
    assert capsys.readouterr().out == (
        f"wrote {out}: two, 2 fixed bodies, 2 moving bodies x 2 poses, 2 linkage regions "
        "(body2's defaulted to the original tools' box around the fixed bodies and the "
        "body's first pose), 0 avoid regions (1 unit = 10 mm)\n"
    )
    data = json.loads(out.read_text())
    assert "region_defaulted" not in data["moving_bodies"][0]
    assert data["moving_bodies"][1]["region_defaulted"] is True
    assert load_design(out) == load_xml_design(xml)
    data["moving_bodies"][1]["region_defaulted"] = "yes"
    with pytest.raises(DesignError, match=r"moving_bodies\[1\]\.region_defaulted: expected "):
        parse_design(data, "two.json")


# The 2017 format: shapes in one <layer> per key pose, a subtype telling bodies from regions.
LAYERS = """<design author="Gen Nishida" version="1.0" date="07/24/2017">
    <layer>
        <shape type="rectangle" subtype="0"><pose x="0" y="0" theta="0"/>
            <params width="30" height="5"/></shape>
        <shape type="rectangle" subtype="0"><pose x="30" y="5" theta="0"/>
            <params width="5" height="-14"/></shape>
    </layer>
    <layer>
        <shape type="rectangle" subtype="0"><pose x="0" y="0" theta="0"/>
            <params width="30" height="5"/></shape>
        <shape type="rectangle" subtype="0"><pose x="29" y="18" theta="0.1"/>
            <params width="5" height="-14"/></shape>
    </layer>
</design>
"""


def test_the_2017_layer_format_is_refused_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    xml = write(tmp_path, LAYERS, "old.xml")
    out = tmp_path / "old.json"
    assert cli.main(["import", str(xml), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"linkwright import: {xml}: design/layer[1]: <layer> is the 2017 ")
    assert "no longer read it" in err and "<moving_body>" in err
    assert err.count("\n") == 1
    assert not out.exists()
    assert cli.main(["synth", str(xml), "-o", str(tmp_path / "out")]) == 2
    assert "design/layer[1]: <layer> is the 2017 format" in capsys.readouterr().err


ORIGINAL_MULTI_BODY = Path(__file__).resolve().parents[3] / "shared/original-designs/multi-body"


@pytest.mark.skipif(not ORIGINAL_MULTI_BODY.is_dir(), reason="the original files are not here")
@pytest.mark.parametrize(
    "name",
    sorted(p.name for p in ORIGINAL_MULTI_BODY.glob("*.xml"))
    if ORIGINAL_MULTI_BODY.is_dir()
    else [],
)
def test_every_original_multi_body_file_imports(tmp_path: Path, name: str) -> None:
    design = load_xml_design(ORIGINAL_MULTI_BODY / name)
    assert design.n_bodies >= 2
    save_design(design, tmp_path / "design.json")
    assert load_design(tmp_path / "design.json") == design
