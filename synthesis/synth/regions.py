"""The linkage regions as the search uses them: the original tools' enlargement of them
when no candidate is found, and how far a linkage's joints lie outside them (the location
term is soft, so a winner may leave them; ``synthesis.json`` says by how much).
"""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import numpy as np
import shapely

from linkwright.synthesis.geometry import FloatArray
from linkwright.synthesis.synth.mechanisms import Family
from linkwright.synthesis.synth.problem import Problem

# The scales the original tools draw joints at, in turn, while no candidate is found: the
# regions as drawn, then enlarged 2x and 3x about the centres of their bounding boxes
# (``Canvas::calculateSolutions``, ``enlargePolygon``).
REGION_SCALES = (1.0, 2.0, 3.0)
# A joint nearer its region than this is inside it: the polish may leave one on the edge.
INSIDE_MM = 0.01


def joint_distances_mm(problem: Problem, family: Family, xy: FloatArray) -> FloatArray:
    """``(J,) float64``: how far each joint of ``xy (J, 2)`` [mm] lies outside the linkage
    region it is drawn in (`Family.joint_region`), as drawn; 0 inside it."""
    bodies = problem.design.moving_bodies
    # One Polygon each: regions of different vertex counts make no (J, R, 2) array.
    regions = [shapely.Polygon(bodies[int(k)].linkage_region) for k in family.joint_region]
    return np.asarray(shapely.distance(shapely.points(xy), regions), dtype=np.float64)


def outside_record(problem: Problem, family: Family, xy: FloatArray) -> dict[str, Any]:
    """``synthesis.json``'s ``outside_regions`` for the linkage of joints ``xy (J, 2)``:
    ``distance_mm`` per joint; the farthest joint, its region's body, whether it is a
    ground pivot, and ``largest_mm`` (0 and None when every joint is inside)."""
    distance = joint_distances_mm(problem, family, xy)
    names = family.joint_names
    far = int(np.argmax(distance))
    outside = float(distance[far]) > INSIDE_MM
    return {
        "largest_mm": float(distance[far]) if outside else 0.0,
        "joint": names[far] if outside else None,
        "ground": bool(family.arrays.joint_body[far] < 0) if outside else None,
        "region": problem.body_names[int(family.joint_region[far])] if outside else None,
        "joints_outside": int(np.sum(distance > INSIDE_MM)),
        "distance_mm": {n: round(float(d), 3) for n, d in zip(names, distance, strict=True)},
    }


def describe_outside(record: dict[str, Any]) -> str | None:
    """One line for the terminal on a record's ``outside_regions``, or None when every
    joint is inside its region."""
    out = record.get("outside_regions")
    if not out or out["joint"] is None:
        return None
    kind = "fixed pivot" if out["ground"] else "moving joint"
    n, total = out["joints_outside"], len(out["distance_mm"])
    return (
        f"outside the linkage regions: {n} of {total} joints; the farthest, {kind} "
        f"{out['joint']}, is {out['largest_mm']:.1f} mm outside {out['region']}'s region "
        "(the location term is soft: it prices the distance, it does not forbid it)"
    )


def describe_enlargement(record: dict[str, Any]) -> list[str]:
    """The terminal's lines on a record's ``region_enlargement``: one per enlargement the
    search needed, none when the regions as drawn held a candidate."""
    attempts = record.get("region_enlargement", {}).get("attempts", [])
    lines = []
    for before, now in pairwise(attempts):
        inside = "it" if before["scale"] == 1.0 else f"the {before['scale']:g}x one"
        found = f"{now['valid']} valid" if now["valid"] else "none"
        lines.append(
            f"region enlarged {now['scale']:g}x: none inside {inside} (no valid linkage in "
            f"{before['samples']} samples); {found} in the regions enlarged "
            f"{now['scale']:g}x about their centres"
        )
    return lines
