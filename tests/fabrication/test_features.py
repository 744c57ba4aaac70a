"""Walls and gaps too thin to print, found in a part's cross-sections: plates with a slot
or a web of known width, each just under and just over the smallest feature."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from manifold3d import CrossSection, Manifold

from linkwright.fabrication.features import thin_features
from linkwright.fabrication.parts import circle


def _plate_with_slot(slot_mm: float, length_mm: float = 20.0) -> Manifold:
    """A 40 x 30 x 3 mm plate with a through slot ``slot_mm`` wide, ``length_mm`` long."""
    plate = CrossSection.square((40.0, 30.0))
    slot = CrossSection.square((length_mm, slot_mm)).translate((10.0, 15.0 - 0.5 * slot_mm))
    return (plate - slot).extrude(3.0)


def _two_bars(web_mm: float) -> Manifold:
    """Two 10 mm holes in a 40 x 20 mm plate, ``web_mm`` of material between them (5 mm
    beside them elsewhere)."""
    plate = CrossSection.square((40.0, 20.0))
    left = circle((20.0 - 0.5 * web_mm - 5.0, 10.0), 5.0, 96, hole=True)
    right = circle((20.0 + 0.5 * web_mm + 5.0, 10.0), 5.0, 96, hole=True)
    web = (plate - left - right).extrude(3.0)
    return web


@pytest.mark.parametrize(("slot_mm", "found"), [(1.2, True), (1.8, False)])
def test_a_slot_narrower_than_the_smallest_feature_is_found(slot_mm: float, found: bool) -> None:
    features = thin_features(_plate_with_slot(slot_mm), 1.5)
    gaps = [f for f in features if f.kind == "gap"]
    assert bool(gaps) == found, features
    if found:
        assert gaps[0].width_mm == pytest.approx(slot_mm, abs=0.05)
        assert gaps[0].length_mm == pytest.approx(20.0, abs=0.6)
        assert 0.0 < gaps[0].z_mm < 3.0
    assert not [f for f in features if f.kind == "wall"], features


def test_a_short_slot_like_a_snap_pins_is_not_one() -> None:
    assert thin_features(_plate_with_slot(0.6, length_mm=5.0), 1.5, shortest_mm=7.8) == []
    assert thin_features(_plate_with_slot(0.6, length_mm=12.0), 1.5, shortest_mm=7.8) != []


@pytest.mark.parametrize(("web_mm", "found"), [(0.8, True), (2.5, False)])
def test_a_web_thinner_than_the_smallest_feature_is_found(web_mm: float, found: bool) -> None:
    features = thin_features(_two_bars(web_mm), 1.5, shortest_mm=0.0)
    assert [f.kind for f in features] == (["wall"] if found else []), features


def test_no_check_at_zero() -> None:
    assert thin_features(_plate_with_slot(0.5), 0.0) == []


def test_the_wall_beds_rocker_is_warned_about_and_a_finer_printer_is_not(
    tmp_path: Path,
) -> None:
    """wall-bed's rocker1 has a narrow slot between its bars (1.8 mm at its widest): named
    in fabricate's warnings at the default, and not with --min-feature 0.5."""
    import shutil

    from linkwright import cli
    from linkwright.pipeline import EXAMPLES

    out = tmp_path / "bed"
    shutil.copytree(EXAMPLES / "wall-bed", out)
    assert cli.main(["fabricate", str(out), "--no-render"]) == 0
    warnings = json.loads((out / "fabrication.json").read_text())["warnings"]
    thin = [w for w in warnings if "--min-feature" in w]
    assert [w.split(":")[0] for w in thin] == ["rocker1.stl"], thin
    assert cli.main(["fabricate", str(out), "--no-render", "--min-feature", "0.5"]) == 0
    warnings = json.loads((out / "fabrication.json").read_text())["warnings"]
    assert not [w for w in warnings if "--min-feature" in w], warnings
