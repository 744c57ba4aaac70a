"""The clearance coupon: one print that shows which pin/hole clearance suits a printer.

A base plate carries five snap pins; five tabs have holes with clearances from 0.1 to
0.5 mm, tab k marked by k notches. Snap each tab on a pin: the smallest clearance that
turns freely without wobble is the one to pass as ``--clearance``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from manifold3d import Manifold

from linkwright.fabrication import parts as geo
from linkwright.synthesis.stack import FabParams

COUPON_CLEARANCES_MM = (0.1, 0.2, 0.3, 0.4, 0.5)
_PITCH_MM = 16.0  # between pins on the base


def coupon_assembly(
    params: FabParams, clearances_mm: Sequence[float] = COUPON_CLEARANCES_MM
) -> dict[str, Manifold]:
    """The base (pins standing on it) and each tab snapped on its pin, as assembled."""
    params = params.snapped()
    n = params.segments
    ld = params.link_height_mm
    width = params.link_width_mm + 4.0
    length = _PITCH_MM * len(clearances_mm)
    base = geo.slab(
        geo.rectangle(np.array([0.5 * length, 0.5 * width]), np.array([1.0, 0.0]), length, width),
        0.0,
        ld,
    )
    tabs: dict[str, Manifold] = {}
    pins = []
    for k, clearance in enumerate(clearances_mm):
        # Same pin for every tab; the hole (and the cap's catch, hole + lip) follow the clearance.
        p = replace(params, clearance_mm=clearance, gap_mm=max(params.gap_mm, clearance + 0.1))
        centre = np.array([_PITCH_MM * (k + 0.5), 0.5 * width])
        tab_lo = ld + p.gap_mm
        cap_z = tab_lo + ld + clearance
        pins.append(geo.pin(centre, ld - geo.FUSE_MM, cap_z, p.cap_mm, tab_lo, p))
        tabs[f"coupon-tab-{clearance:.1f}mm"] = _tab(p, k + 1, n).translate((*centre, tab_lo))
    return {"coupon-base": geo.union([base, *pins]), **tabs}


def coupon_parts(
    params: FabParams, clearances_mm: Sequence[float] = COUPON_CLEARANCES_MM
) -> dict[str, Manifold]:
    """The coupon's parts for printing: each flat on z = 0, its corner at the origin."""
    out = {}
    for name, solid in coupon_assembly(params, clearances_mm).items():
        b = solid.bounding_box()
        out[name] = solid.translate((-b[0], -b[1], -b[2]))
    return out


def _tab(params: FabParams, notches: int, n: int) -> Manifold:
    """A disc around the origin with a hole of the given clearance; ``notches`` name it."""
    radius = 0.5 * params.link_width_mm + 2.0
    centre = np.zeros(2)
    section = geo.circle(centre, radius, n) - geo.circle(
        centre, params.hole_radius_mm, n, hole=True
    )
    grip = geo.rectangle(np.array([0.0, -(radius + 4.0)]), np.array([0.0, 1.0]), 10.0, 5.0)
    section = geo.union2d([section, grip])
    for k in range(notches):
        a = math.pi / 2 + (k - (notches - 1) / 2) * 0.45
        at = (radius + 0.3) * np.array([math.cos(a), math.sin(a)])
        section = section - geo.circle(at, 0.9, 16)
    return geo.slab(section, 0.0, params.link_height_mm)


def write_coupon(out: str | os.PathLike[str], params: FabParams | None = None) -> dict[str, Any]:
    """STL per coupon part, a plate 3MF and ``coupon.json`` into ``out`` (whole or not at all)."""
    from linkwright.fabrication.export import to_trimesh, write_3mf, write_outputs

    params = (params or FabParams()).snapped()
    solids = coupon_parts(params)
    placed: list[tuple[str, Manifold]] = []
    y = 0.0
    for name, solid in solids.items():
        b = solid.bounding_box()
        placed.append((name, solid.translate((-b[0], y - b[1], 0.0))))
        y += b[4] - b[1] + 5.0

    def parts_folder(folder: Path) -> None:
        folder.mkdir()
        for name, solid in solids.items():
            to_trimesh(solid).export(folder / f"{name}.stl", file_type="stl")

    files: dict[str, Callable[[Path], None]] = {
        "coupon-parts": parts_folder,
        "coupon-plate.3mf": write_3mf(placed),
    }
    record = {
        "format": "linkwright/coupon@1",
        "units": "mm",
        "clearances_mm": list(COUPON_CLEARANCES_MM),
        "pin_diameter_mm": params.pin_diameter_mm,
        "parts": [
            {"name": name, "file": f"coupon-parts/{name}.stl", "volume_mm3": round(s.volume(), 3)}
            for name, s in solids.items()
        ],
        "how_to_read": (
            "tab k (k notches) has clearance 0.1*k mm: pick the tightest that turns freely"
        ),
    }
    write_outputs(Path(out), files, record, record_name="coupon.json")
    return record
