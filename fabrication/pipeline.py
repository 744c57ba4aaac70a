"""`linkwright fabricate` as a library call: connectors, depth ordering, solids, checks, files."""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from manifold3d import Manifold
from numpy.typing import ArrayLike

from linkwright.fabrication.assembly import Assembly, build_assembly, posed
from linkwright.synthesis.design import Design
from linkwright.synthesis.errors import InputError, NoSolutionError
from linkwright.synthesis.fab_params import MIN_FEATURE_MM
from linkwright.synthesis.fileio import read_json
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.stack import STACK_FILE, FabParams, plan_stack, save_stack, stack_for
from linkwright.synthesis.stage import read_stage

if TYPE_CHECKING:
    from linkwright.fabrication.export import PrintPart

# Overlap below this volume is the boolean kernel's rounding, not a collision.
COLLISION_VOLUME_MM3 = 1e-3


@dataclass(frozen=True)
class Timings:
    sweep_s: float
    solve_s: float
    geometry_s: float
    check_s: float
    export_s: float = 0.0


def plan_assembly(design: Design, linkage: Linkage, params: FabParams) -> tuple[Assembly, Timings]:
    """Plan the stack (`synthesis.stack.plan_stack`) and build every part at the first pose."""
    stack = plan_stack(design, linkage, params)
    start = time.perf_counter()
    assembly = build_assembly(design, linkage, stack)
    return assembly, Timings(stack.sweep_s, stack.solve_s, time.perf_counter() - start, 0.0)


def check_angles_deg(linkage: Linkage, count: int) -> np.ndarray:
    """``count`` crank angles from the first to the last pose angle, both included."""
    angles = linkage.pose_angles_deg
    return np.linspace(float(angles[0]), float(angles[-1]), count)


def collisions(assembly: Assembly, crank_deg: ArrayLike) -> list[tuple[float, str, str, float]]:
    """Every pair of parts that intersects at one of ``crank_deg``: (angle, a, b, volume mm3)."""
    found = []
    names = [p.name for p in assembly.parts]
    angles = np.asarray(crank_deg, dtype=np.float64).reshape(-1)
    for angle, solids in zip(angles, posed(assembly, angles), strict=True):
        boxes = [np.array(s.bounding_box()) for s in solids]
        for i, j in itertools.combinations(range(len(solids)), 2):
            bi, bj = boxes[i], boxes[j]
            if np.any(bi[:3] > bj[3:]) or np.any(bj[:3] > bi[3:]):
                continue
            volume = (solids[i] ^ solids[j]).volume()
            if volume > COLLISION_VOLUME_MM3:
                found.append((float(angle), names[i], names[j], float(volume)))
    return found


def closed_volume_failures(assembly: Assembly) -> list[str]:
    """Parts that are not one closed, consistently oriented volume (trimesh ``is_volume``)."""
    import trimesh

    from linkwright.fabrication.parts import as_trimesh_arrays

    bad = []
    for part in assembly.parts:
        vertices, faces = as_trimesh_arrays(part.solid)
        mesh = trimesh.Trimesh(vertices, faces, process=True)
        if not mesh.is_volume or len(part.solid.decompose()) != 1:
            bad.append(part.name)
    return bad


def verify(assembly: Assembly, n_angles: int = 5) -> list[str]:
    """The checks every output passes, as messages (empty: all good)."""
    problems = [f"part {name} is not a closed volume" for name in closed_volume_failures(assembly)]
    for angle, a, b, volume in collisions(assembly, check_angles_deg(assembly.linkage, n_angles)):
        problems.append(f"{a} and {b} intersect ({volume:.3f} mm3) at crank {angle:.1f} deg")
    return problems


@dataclass(frozen=True)
class FabricationResult:
    """What `fabricate` wrote: the ``fabrication.json`` record and the assembly it describes."""

    record: dict[str, Any]
    assembly: Assembly
    files: tuple[str, ...] = ()  # the names written, for the "wrote" line


def fabricate(
    folder: str | os.PathLike[str],
    params: FabParams | None = None,
    out: str | os.PathLike[str] | None = None,
    check_angles: int = 5,
    pictures: bool = True,
    min_feature_mm: float = MIN_FEATURE_MM,
) -> FabricationResult:
    """Parts, assembly, plates, pictures and ``fabrication.json`` for a stage folder.

    Reads ``folder``/design.json and linkage.json; writes into ``out`` (default: the same
    folder), whole or not at all. Every part is checked to be a closed volume and the parts
    not to intersect at ``check_angles`` crank angles; bodies that run into each other are
    the linkage's doing and are reported as warnings, any other collision is an error.
    """
    from linkwright.fabrication import export, render

    design, linkage = read_stage(folder)
    target = Path(out) if out is not None else Path(folder)
    stack, source = stack_for(folder, design, linkage, params)
    params = stack.params
    start = time.perf_counter()
    assembly = build_assembly(design, linkage, stack)
    timings = Timings(stack.sweep_s, stack.solve_s, time.perf_counter() - start, 0.0)
    start = time.perf_counter()
    problems = [f"part {name} is not a closed volume" for name in closed_volume_failures(assembly)]
    kinds = {p.name: p.kind for p in assembly.parts}
    body_hits: dict[tuple[str, str], tuple[float, float]] = {}
    for angle, a, b, volume in collisions(assembly, check_angles_deg(linkage, check_angles)):
        if kinds[a] == kinds[b] == "body":
            worst = body_hits.get((a, b), (angle, 0.0))
            body_hits[(a, b)] = (angle, volume) if volume > worst[1] else worst
        else:
            problems.append(f"{a} and {b} intersect ({volume:.3f} mm3) at crank {angle:.1f} deg")
    if problems:
        raise NoSolutionError("fabrication check failed: " + "; ".join(problems))
    warnings = list(assembly.warnings) + [
        f"bodies {a} and {b} overlap ({v:.1f} mm3 at crank {angle:.1f} deg): the linkage "
        "does not keep them apart, so the printed bodies will collide"
        for (a, b), (angle, v) in body_hits.items()
    ]
    checked = _verified_stack(target)
    if checked is not None and checked != stack.digest():
        warnings.append(
            f"verify.json checked another stack than these parts ({source}): run "
            "`linkwright verify` on the folder again to check what is printed"
        )
    assembly = replace(assembly, warnings=tuple(warnings))
    check_s = time.perf_counter() - start

    start = time.perf_counter()
    bed = params.bed_size_mm
    parts, splits = export.split_oversized(export.print_parts(assembly), bed)
    if splits:
        notes = tuple(split.describe(bed) for split in splits)
        assembly = replace(assembly, warnings=(*assembly.warnings, *notes))
    thin = _thin_feature_warnings(parts, params, min_feature_mm)
    if thin:
        assembly = replace(assembly, warnings=(*assembly.warnings, *thin))
    placed = export.layout_plates(parts, bed)
    plates = export.plate_solids(placed, bed)
    files: dict[str, Callable[[Path], None]] = {
        # The stack these parts are: verify's contact geometry is built from it.
        STACK_FILE: lambda path: save_stack(stack, path),
        "parts": export.write_stl_folder(parts),
        "assembly.3mf": export.write_3mf([(p.name, p.solid) for p in assembly.parts]),
        "plates": export.write_plate_folder(placed),
        # the one-file plate of earlier versions (plates side by side, which a slicer
        # refuses): owned, so a re-run removes it
        "plate.3mf": lambda path: None,
        "assembly.svg": export.write_text(render.assembly_sheet_svg(assembly)),
    }
    if pictures:
        files["assembly.png"] = lambda path: render.render_assembly_png(assembly, path)
        files["plate.png"] = lambda path: render.render_plate_png(plates, params.bed_size_mm, path)
    times = {
        "sweep": timings.sweep_s,
        "ordering": timings.solve_s,
        "geometry": timings.geometry_s,
        "checks": check_s,
    }
    files_of_plates = export.plate_files(placed)
    record = export.fabrication_record(
        assembly,
        parts,
        placed,
        times,
        {
            "design": design.name,
            "plates": len(files_of_plates),
            "plate_files": files_of_plates,
            "split": [split.to_json() for split in splits],
            "stack": {"file": STACK_FILE, "source": source, "sha256": stack.digest()},
        },
    )
    written = export.write_outputs(target, files, record)
    record["times_s"]["export"] = round(time.perf_counter() - start, 4)
    return FabricationResult(record, assembly, tuple(written))


def _thin_feature_warnings(
    parts: Sequence[PrintPart], params: FabParams, smallest_mm: float
) -> list[str]:
    """A warning per printed part (by its file's name) with a wall or gap thinner than
    ``smallest_mm``; a snap pin's slot, no longer than the pin's head, is not one."""
    from linkwright.fabrication.features import thin_features

    head = params.pin_diameter_mm + 2.0 * params.lip_mm + 2.0 * smallest_mm
    warnings = []
    for part in {p.file: p for p in parts}.values():
        for feature in thin_features(part.solid, smallest_mm, head):
            warnings.append(feature.describe(Path(part.file).name, smallest_mm))
    return warnings


def _verified_stack(folder: Path) -> str | None:
    """The digest of the stack ``folder``/verify.json checked, if it names one."""
    path = folder / "verify.json"
    if not path.is_file():
        return None
    try:
        record = read_json(path, InputError)
    except InputError:  # a broken record checked nothing
        return None
    stack = record.get("stack") if isinstance(record, dict) else None
    digest = stack.get("sha256") if isinstance(stack, dict) else None
    return digest if isinstance(digest, str) else None


def manifold_volume(solid: Manifold) -> float:
    return float(solid.volume())


__all__ = [
    "COLLISION_VOLUME_MM3",
    "FabricationResult",
    "NoSolutionError",
    "Timings",
    "check_angles_deg",
    "closed_volume_failures",
    "collisions",
    "fabricate",
    "plan_assembly",
    "verify",
]
