"""Curve input: curve.json validation (exit 2 naming the field) and the SVG reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from linkwright.cli import main
from linkwright.synthesis.errors import CurveError
from linkwright.synthesis.path.curve import load_curve

GOOD = [[0, 0], [10, 0], [10, 5], [0, 5]]


def _write(tmp_path: Path, data: object) -> Path:
    path = tmp_path / "curve.json"
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_a_good_curve_loads_and_drops_its_repeated_closing_point(tmp_path: Path) -> None:
    data = {"format": "linkwright/curve@1", "points": [*GOOD, [0, 0]], "closed": True}
    curve = load_curve(_write(tmp_path, data))
    assert curve.points.shape == (4, 2)
    assert curve.size == 10.0


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"points": GOOD, "closed": True}, "format"),
        ({"format": "linkwright/curve@2", "points": GOOD, "closed": True}, "format"),
        ({"format": "linkwright/curve@1", "closed": True}, "points"),
        ({"format": "linkwright/curve@1", "points": GOOD, "closed": False}, "closed"),
        ({"format": "linkwright/curve@1", "points": GOOD, "closed": True, "color": 1}, "color"),
        (
            {"format": "linkwright/curve@1", "points": [[0, 0], [1, "a"]], "closed": True},
            "points[1][1]",
        ),
        ({"format": "linkwright/curve@1", "points": [[0, 0], [1]], "closed": True}, "points[1]"),
        ({"format": "linkwright/curve@1", "points": GOOD[:3], "closed": True}, "points"),
        (
            {
                "format": "linkwright/curve@1",
                "points": [[0, 0], [1, 1], [2, 2], [3, 3]],
                "closed": True,
            },
            "points",
        ),
        ({"format": "linkwright/curve@1", "points": GOOD, "closed": True, "units": "in"}, "units"),
        # Bounds: coordinates near 1e200 used to write NaN into fourbar.json.
        (
            {"format": "linkwright/curve@1", "points": [*GOOD, [1e200, 0.0]], "closed": True},
            f"points[{len(GOOD)}]",
        ),
        (
            {"format": "linkwright/curve@1", "points": [[0, 0]] * 100_001, "closed": True},
            "points",
        ),
        (
            {
                "format": "linkwright/curve@1",
                "points": [[x * 1e-300, y * 1e-300] for x, y in GOOD],
                "closed": True,
            },
            "points",
        ),
    ],
)
def test_bad_curve_files_exit_2_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], data: object, field: str
) -> None:
    path = _write(tmp_path, data)
    with pytest.raises(CurveError) as info:
        load_curve(path)
    assert info.value.field == field
    assert main(["path", str(path), "-o", str(tmp_path / "out")]) == 2
    assert f"{path}: {field}:" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_not_json_exits_2(tmp_path: Path) -> None:
    assert main(["path", str(_write(tmp_path, "{nope")), "-o", str(tmp_path / "o")]) == 2


SVG = """<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">
  <g transform="translate(10, 20)">
    <path d="M 0 0 L 40 0 L 40 30 C 40 50, 0 50, 0 30 Z" fill="none" stroke="black"/>
  </g>
</svg>
"""


def test_svg_reader_applies_transforms_and_flips_y(tmp_path: Path) -> None:
    path = tmp_path / "drawn.svg"
    path.write_text(SVG)
    curve = load_curve(path)
    lo, hi = curve.points.min(axis=0), curve.points.max(axis=0)
    # x from 10 to 50; SVG y from 20 to 20 + 45 (the Bezier bulges to 45), flipped to negative.
    assert np.allclose(lo[0], 10.0) and np.allclose(hi[0], 50.0)
    assert np.isclose(hi[1], -20.0) and np.isclose(lo[1], -65.0, atol=0.1)
    assert curve.name == "drawn"
    assert len(curve.points) > 100


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ('<path d="M 0 0 L 40 0 L 40 30"/>', "path.d"),
        ('<path d="M 0 0 L 4 0 L 4 3 Z"/><path d="M 9 9 L 12 9 L 12 12 Z"/>', "path"),
        ("", "path"),
    ],
)
def test_svg_reader_rejects_open_or_several_paths(tmp_path: Path, body: str, field: str) -> None:
    path = tmp_path / "bad.svg"
    path.write_text(f'<svg xmlns="http://www.w3.org/2000/svg">{body}</svg>')
    with pytest.raises(CurveError) as info:
        load_curve(path)
    assert info.value.field == field
