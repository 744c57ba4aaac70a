"""Features of a part too thin to print well: walls a nozzle cannot lay down, and holes or
slots that close up as the plastic squeezes into them.

A part's cross-section at each height where it changes is opened and closed by the
smallest printable feature (a disc of that diameter rolled along its inside and its
outside, `CrossSection.offset` out and back): what opening removes is material thinner
than it, what closing fills is a gap narrower than it. Only long pieces count: rounding a
corner leaves short ones, and so does a snap pin's slot, as narrow as it is on purpose but
no longer than the pin's head is wide (the caller's ``shortest_mm``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from manifold3d import CrossSection, JoinType, Manifold

# A thin piece counts when it runs at least this many times the smallest feature along.
LONG = 3.0


@dataclass(frozen=True)
class ThinFeature:
    """A wall or a gap of a part narrower than the smallest printable feature."""

    kind: str  # "wall" or "gap"
    width_mm: float  # its mean width, as of a rectangle of its area and perimeter
    length_mm: float
    z_mm: float  # the height of the section it was found in

    def describe(self, part: str, smallest_mm: float) -> str:
        what = "a wall thinner" if self.kind == "wall" else "a gap (a hole or slot) narrower"
        fate = "may not print" if self.kind == "wall" else "may close up when printed"
        return (
            f"{part}: {what} than {smallest_mm:g} mm over {self.length_mm:.0f} mm at z = "
            f"{self.z_mm:.1f} mm (the smallest printable feature, --min-feature): it {fate}"
        )


def thin_features(
    solid: Manifold, smallest_mm: float, shortest_mm: float = 0.0
) -> list[ThinFeature]:
    """The thinnest wall and the narrowest gap of ``solid`` under ``smallest_mm`` (at most
    one of each) that run at least ``shortest_mm`` and `LONG` times ``smallest_mm`` along,
    over its cross-sections at the middle of every band between two heights where its
    outline changes."""
    if smallest_mm <= 0.0 or solid.is_empty():
        return []
    z = np.unique(np.round(solid.to_mesh().vert_properties[:, 2], 4))
    worst: dict[str, ThinFeature] = {}
    half = 0.5 * smallest_mm
    for z_mm in 0.5 * (z[:-1] + z[1:]):
        section = solid.slice(float(z_mm))
        if section.is_empty():
            continue
        opened = section.offset(-half, JoinType.Round).offset(half, JoinType.Round)
        closed = section.offset(half, JoinType.Round).offset(-half, JoinType.Round)
        for kind, region in (("wall", section - opened), ("gap", closed - section)):
            for piece in region.decompose():
                found = _measure(piece, kind, float(z_mm))
                if found is None or found.width_mm >= smallest_mm:
                    continue
                if found.length_mm < max(LONG * smallest_mm, shortest_mm):
                    continue
                if kind not in worst or found.width_mm < worst[kind].width_mm:
                    worst[kind] = found
    return [worst[k] for k in ("wall", "gap") if k in worst]


def _measure(piece: CrossSection, kind: str, z_mm: float) -> ThinFeature | None:
    """A thin piece's width and length, as of the rectangle of its area and perimeter."""
    area = piece.area()
    perimeter = sum(
        float(np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1).sum())
        for p in piece.to_polygons()
    )
    if area <= 1e-6 or perimeter <= 0.0:
        return None
    half = 0.5 * perimeter  # width + length
    root = max(half * half - 4.0 * area, 0.0) ** 0.5
    width, length = 0.5 * (half - root), 0.5 * (half + root)
    return ThinFeature(kind, width, length, z_mm)
