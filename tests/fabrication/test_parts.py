"""Every part is a closed volume, parts never intersect, pins fit their holes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from manifold3d import Manifold

from linkwright.fabrication.assembly import Assembly, PinGeometry, posed
from linkwright.fabrication.parts import as_trimesh_arrays, hole_radius, pin
from linkwright.fabrication.pipeline import check_angles_deg, closed_volume_failures, collisions


def test_every_part_is_a_closed_volume(assembly: Assembly) -> None:
    assert assembly.parts
    for part in assembly.parts:
        vertices, faces = as_trimesh_arrays(part.solid)
        mesh = trimesh.Trimesh(vertices, faces)
        assert mesh.is_volume, part.name
        assert len(part.solid.decompose()) == 1, f"{part.name} falls apart"
        assert part.solid.volume() > 0.0
    assert closed_volume_failures(assembly) == []


def test_no_two_parts_intersect_through_the_motion(assembly: Assembly) -> None:
    angles = check_angles_deg(assembly.linkage, 7)
    assert angles[0] == pytest.approx(assembly.linkage.pose_angles_deg[0])
    assert collisions(assembly, angles) == []


def test_the_collision_check_can_fail(assembly: Assembly) -> None:
    # Drop every link half a layer: the plates then cut into the ones below.
    sunk = [
        p
        if p.kind != "link"
        else type(p)(**{**p.__dict__, "solid": p.solid.translate((0, 0, -1.5))})
        for p in assembly.parts
    ]
    broken = type(assembly)(**{**assembly.__dict__, "parts": tuple(sunk)})
    assert collisions(broken, check_angles_deg(assembly.linkage, 2))


def _holed_part(assembly: Assembly, component: str) -> Manifold:
    # The guide's pin runs in the carriage, not in the guide plate.
    if component == "guide":
        return assembly.part("carriage").solid
    return assembly.part_of_component(component).solid


def _plate_z(assembly: Assembly, component: str) -> tuple[float, float]:
    level = assembly.stack.levels[component]
    return assembly.params.level_bottom_mm(level), assembly.params.level_top_mm(level)


def _within(solid: Manifold, z0: float, z1: float) -> Manifold:
    return solid.trim_by_plane((0, 0, 1), z0).trim_by_plane((0, 0, -1), -z1)


def _pins(assembly: Assembly) -> list[PinGeometry]:
    assert assembly.pins
    return list(assembly.pins)


def test_pins_clear_their_holes_by_the_clearance(assembly: Assembly) -> None:
    params = assembly.params
    # A polygon pin inside a polygon hole: the gap is the clearance plus at most the
    # pin's own polygon error r (1 - cos(pi / n)).
    slack = params.pin_radius_mm * (1 - math.cos(math.pi / params.segments)) + 1e-3
    for p in _pins(assembly):
        for component in p.holed:
            z0, z1 = _plate_z(assembly, component)
            shaft = _within(p.solid, z0 + 0.05, z1 - 0.05)
            gap = shaft.min_gap(_holed_part(assembly, component), 2.0)
            assert params.clearance_mm - 1e-3 <= gap <= params.clearance_mm + slack, (
                p.name,
                component,
                gap,
            )
        # Axially, the cap sits the clearance above the plate it holds.
        whole = p.solid.min_gap(_holed_part(assembly, p.top), 2.0)
        assert whole == pytest.approx(params.clearance_mm, abs=slack)


def test_caps_overhang_the_hole_by_the_lip(assembly: Assembly) -> None:
    params = assembly.params
    for p in _pins(assembly):
        section = p.solid.slice(p.cap_z_mm + 1e-4)  # just above the flat catch face
        points = np.concatenate([np.asarray(c) for c in section.to_polygons()])
        reach = float(np.max(np.hypot(*(points - p.xy).T)))
        assert reach - params.hole_radius_mm == pytest.approx(params.lip_mm, abs=2e-3), p.name
        # and the lip really stands over the plate: it overlaps the hole's column.
        column = Manifold.cylinder(
            params.link_height_mm,
            params.hole_radius_mm / math.cos(math.pi / params.segments),
            -1.0,
            params.segments,
        ).translate((*p.xy, p.cap_z_mm))
        assert (p.solid ^ column).volume() < (p.solid.trim_by_plane((0, 0, 1), p.cap_z_mm)).volume()


def test_hole_radius_corrects_for_the_polygon() -> None:
    # The inscribed circle of the n-gon is the nominal radius.
    for n in (12, 48, 200):
        assert hole_radius(2.2, n) * math.cos(math.pi / n) == pytest.approx(2.2)
        assert hole_radius(2.2, n) > 2.2


def test_split_lets_the_cap_through(assembly: Assembly) -> None:
    # Squeezed by the split, each half moves in by half its width: more than the lip
    # overhangs the hole, so the cap passes; and the slot is really cut.
    params = assembly.params
    assert 0.5 * params.split_width_mm >= params.lip_mm
    p = _pins(assembly)[0]
    section = p.solid.slice(p.cap_z_mm + 0.5)
    assert section.decompose() and len(section.decompose()) == 2


def test_a_pin_without_clearance_is_caught() -> None:
    # Cross-check of the clearance test itself: a pin as wide as its hole leaves no gap.
    from dataclasses import replace

    from linkwright.synthesis.stack import FabParams

    params = FabParams()
    fat = replace(params, pin_diameter_mm=params.pin_diameter_mm + 2 * params.clearance_mm)
    solid = pin(np.zeros(2), 0.0, 5.0, 2.0, 3.0, fat)
    plate = Manifold.cylinder(3.0, 6.0, -1.0, 48).translate((0, 0, 1.0)) - Manifold.cylinder(
        5.0, hole_radius(params.hole_radius_mm, 48), -1.0, 48
    )
    assert solid.min_gap(plate, 2.0) < 0.1 * params.clearance_mm


def test_posed_parts_follow_the_kinematics(assembly: Assembly) -> None:
    # Each pin stays concentric with the holes of its plates at every sampled angle.
    angles = check_angles_deg(assembly.linkage, 3)
    rows = posed(assembly, angles)
    names = [p.name for p in assembly.parts]
    for row in rows:
        for p in assembly.pins:
            anchor = row[names.index(assembly.part_of_component(p.anchor).name)]
            for component in p.holed:
                part = (
                    "carriage"
                    if component == "guide"
                    else assembly.part_of_component(component).name
                )
                assert (anchor ^ row[names.index(part)]).volume() < 1e-3
