"""Solid primitives of the parametric linkage model (Sec. 7.3), built with manifold3d.

Plates are 2D cross-sections (capsules around joints, holes) extruded between two heights;
pins carry a tapered, split snap cap. Circles are polygons: holes are enlarged so that
their inscribed circle has the nominal radius, pins keep their vertices on it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from manifold3d import CrossSection, Manifold, OpType
from numpy.typing import ArrayLike

from linkwright.synthesis.fab_params import (
    HORN_BOLT_CLEARANCE_MM,
    HORN_BOLTS,
    HORN_BOSS_CLEARANCE_MM,
    HORN_PCD_MM,
    HORN_SCREW_HEAD_DEPTH_MM,
    HORN_SCREW_HEAD_MM,
    FabParams,
)
from linkwright.synthesis.geometry import FloatArray

# Solids meant to fuse overlap by this much, so the union never leaves a zero-thickness seam.
FUSE_MM = 0.05


def hole_radius(radius_mm: float, segments: int) -> float:
    """Vertex radius of an n-gon whose inscribed circle has ``radius_mm``."""
    return radius_mm / math.cos(math.pi / segments)


def circle(centre: ArrayLike, radius_mm: float, segments: int, hole: bool = False) -> CrossSection:
    r = hole_radius(radius_mm, segments) if hole else radius_mm
    x, y = np.asarray(centre, dtype=np.float64)[:2]
    return CrossSection.circle(r, segments).translate((float(x), float(y)))


def capsule(a: FloatArray, b: FloatArray, radius_mm: float, segments: int) -> CrossSection:
    """Points within ``radius_mm`` of segment a-b: the hull of two discs."""
    return CrossSection.batch_hull([circle(a, radius_mm, segments), circle(b, radius_mm, segments)])


def union2d(sections: Sequence[CrossSection]) -> CrossSection:
    return CrossSection.batch_boolean(list(sections), OpType.Add)


def union(solids: Sequence[Manifold]) -> Manifold:
    return Manifold.batch_boolean(list(solids), OpType.Add)


def slab(section: CrossSection, z0_mm: float, z1_mm: float) -> Manifold:
    """``section`` extruded from height z0 to z1."""
    return Manifold.extrude(section, z1_mm - z0_mm).translate((0.0, 0.0, z0_mm))


def cylinder(
    centre: ArrayLike, radius_mm: float, z0: float, z1: float, segments: int, hole: bool = False
) -> Manifold:
    return slab(circle(centre, radius_mm, segments, hole), z0, z1)


def rectangle(
    centre: FloatArray, direction: FloatArray, length_mm: float, width_mm: float
) -> CrossSection:
    """A rectangle ``length x width`` centred at ``centre``, its length along ``direction``."""
    angle = math.degrees(math.atan2(float(direction[1]), float(direction[0])))
    return (
        CrossSection.square((length_mm, width_mm), center=True)
        .rotate(angle)
        .translate((float(centre[0]), float(centre[1])))
    )


def pin(
    centre: FloatArray,
    z_base_mm: float,
    z_cap_mm: float,
    cap_mm: float,
    split_from_mm: float,
    params: FabParams,
) -> Manifold:
    """A snap pin standing on ``z_base_mm``; its cap's flat underside at ``z_cap_mm``.

    The cap is a frustum from the hole radius + lip (the catch) down to a lead-in tip; a
    slot of `FabParams.split_width_mm` from the tip down to ``split_from_mm`` lets the two
    halves close by the lip while the cap passes through a hole.
    """
    n = params.segments
    r = params.pin_radius_mm
    catch = params.cap_radius_mm
    tip = max(r - params.lip_mm, 0.5 * r)
    shaft = cylinder(centre, r, z_base_mm, z_cap_mm + FUSE_MM, n)
    cap = Manifold.cylinder(cap_mm, catch, tip, n).translate(
        (float(centre[0]), float(centre[1]), z_cap_mm)
    )
    solid = union([shaft, cap])
    top = z_cap_mm + cap_mm
    slot = Manifold.cube((params.split_width_mm, 2.0 * catch + 2.0, top - split_from_mm + 1.0))
    slot = slot.translate(
        (
            float(centre[0]) - 0.5 * params.split_width_mm,
            float(centre[1]) - catch - 1.0,
            split_from_mm,
        )
    )
    return solid - slot


def spacer(centre: FloatArray, z0_mm: float, z1_mm: float, params: FabParams) -> Manifold:
    """A ring between two plates on one pin: it keeps the upper plate at its layer."""
    n = params.segments
    ring = circle(centre, params.spacer_outer_radius_mm, n) - circle(
        centre, params.hole_radius_mm, n, hole=True
    )
    return slab(ring, z0_mm, z1_mm)


def servo_hub(centre: FloatArray, z0_mm: float, params: FabParams) -> tuple[Manifold, Manifold]:
    """The horn mount on the crank's top face, and what to cut from the crank under it.

    A ring of the horn's bolt pattern around a bore that clears both the snap cap below and
    the horn's centre boss above; the M2 screws come up from the crank's underside, their
    heads sunk in counterbores so nothing stands proud below the crank.
    Returns (hub solid, cut through hub and crank).
    """
    n = params.segments
    height = params.hub_height_mm
    bore_r = 0.5 * HORN_BOSS_CLEARANCE_MM + 0.2
    # A step in from the crank's own disc: coincident walls would pinch the mesh.
    ring = circle(centre, params.hub_radius_mm - 0.5, n) - circle(centre, bore_r, n, hole=True)
    hub = slab(ring, z0_mm - FUSE_MM, z0_mm + height)
    cuts = []
    crank_bottom = z0_mm - params.link_height_mm
    for k in range(HORN_BOLTS):
        a = 2.0 * math.pi * (k + 0.5) / HORN_BOLTS
        at = np.asarray(centre) + 0.5 * HORN_PCD_MM * np.array([math.cos(a), math.sin(a)])
        cuts.append(
            cylinder(
                at,
                0.5 * HORN_BOLT_CLEARANCE_MM,
                crank_bottom - 1.0,
                z0_mm + height + 1.0,
                16,
                hole=True,
            )
        )
        cuts.append(
            cylinder(
                at,
                0.5 * HORN_SCREW_HEAD_MM,
                crank_bottom - 1.0,
                crank_bottom + HORN_SCREW_HEAD_DEPTH_MM,
                16,
                hole=True,
            )
        )
    return hub, union(cuts)


def as_trimesh_arrays(solid: Manifold) -> tuple[FloatArray, np.ndarray]:
    """``(V, 3) float64`` vertices and ``(F, 3) int64`` faces of a manifold."""
    mesh = solid.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return vertices, faces
