"""Files of `linkwright fabricate`: STL per part, the assembly's 3MF, one 3MF per print
plate, fabrication.json.

Everything is written into a temporary folder inside OUT and moved into place at the end,
``fabrication.json`` last, so OUT holds a whole result or the previous one.
"""

from __future__ import annotations

import io
import json
import math
import re
import uuid
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from manifold3d import Manifold

from linkwright.fabrication.assembly import Assembly, PartInstance
from linkwright.fabrication.parts import as_trimesh_arrays
from linkwright.synthesis.fileio import write_stage

FABRICATION_FORMAT = "linkwright/fabrication@1"
PLATE_SPACING_MM = 5.0  # between parts on a plate
PLATE_GAP_MM = 30.0  # between plates laid side by side in plate.png
# Kept clear round the edge of the bed: a slicer's skirt goes there, and a part on the
# very edge is "outside the print area" to it.
BED_MARGIN_MM = 5.0


@dataclass(frozen=True)
class PrintPart:
    """A distinct printable part: ``count`` copies of ``solid``, oriented for printing."""

    name: str
    file: str
    kind: str
    layer: int
    count: int
    solid: Manifold  # print orientation, on z = 0, min corner at the origin
    instances: tuple[PartInstance, ...]
    plate: int = 0


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "part"


def print_parts(assembly: Assembly) -> list[PrintPart]:
    """Unique parts in print orientation; identical spacers are one part with a count."""
    groups: dict[str, list[PartInstance]] = {}
    for part in assembly.parts:
        key = f"spacer-{part.note.replace(' ', '')}" if part.kind == "spacer" else part.name
        groups.setdefault(key, []).append(part)
    out = []
    files: set[str] = set()
    for key, instances in groups.items():
        # Part names come from the design's names: two that slug alike get numbers.
        file, n = f"parts/{_slug(key)}.stl", 1
        while file in files:
            n += 1
            file = f"parts/{_slug(key)}-{n}.stl"
        files.add(file)
        first = instances[0]
        solid = first.solid.rotate((180.0, 0.0, 0.0)) if first.flip else first.solid
        x0, y0, z0, _, _, _ = solid.bounding_box()
        solid = solid.translate((-x0, -y0, -z0))
        out.append(
            PrintPart(
                key,
                file,
                first.kind,
                first.layer,
                len(instances),
                solid,
                tuple(instances),
            )
        )
    return out


@dataclass(frozen=True)
class Split:
    """A part larger than the bed, printed as ``pieces`` cut apart at planes of x and y
    (print frame, mm) and glued edge to edge."""

    part: str
    pieces: tuple[str, ...]
    cuts_x_mm: tuple[float, ...]
    cuts_y_mm: tuple[float, ...]
    size_mm: tuple[float, float]

    def to_json(self) -> dict[str, Any]:
        return {
            "part": self.part,
            "pieces": list(self.pieces),
            "cuts_x_mm": [round(v, 3) for v in self.cuts_x_mm],
            "cuts_y_mm": [round(v, 3) for v in self.cuts_y_mm],
            "joint": "butt: glue the pieces edge to edge along the cuts",
        }

    def describe(self, bed_mm: float) -> str:
        w, h = self.size_mm
        return (
            f"part {self.part} is {w:.0f} x {h:.0f} mm, larger than the {bed_mm:g} mm print "
            f"bed (--bed-size): printed in {len(self.pieces)} pieces "
            f"({', '.join(self.pieces)}) to glue edge to edge"
        )


def split_oversized(
    parts: Sequence[PrintPart], bed_mm: float
) -> tuple[list[PrintPart], list[Split]]:
    """Parts that fit the bed (less `BED_MARGIN_MM` each side) as they are; a larger one cut
    into equal pieces by planes across its longer sides, each piece a part of its own."""
    usable = bed_mm - 2.0 * BED_MARGIN_MM
    out: list[PrintPart] = []
    splits: list[Split] = []
    for p in parts:
        w, h = footprint_mm(p)
        nx, ny = max(1, math.ceil(w / usable)), max(1, math.ceil(h / usable))
        if nx == ny == 1:
            out.append(p)
            continue
        cuts_x = tuple(w * i / nx for i in range(1, nx))
        cuts_y = tuple(h * j / ny for j in range(1, ny))
        names: list[str] = []
        stem = p.file.removesuffix(".stl")
        for i in range(nx):
            column = p.solid
            if i > 0:
                column = column.trim_by_plane((1.0, 0.0, 0.0), cuts_x[i - 1])
            if i < nx - 1:
                column = column.trim_by_plane((-1.0, 0.0, 0.0), -cuts_x[i])
            for j in range(ny):
                piece = column
                if j > 0:
                    piece = piece.trim_by_plane((0.0, 1.0, 0.0), cuts_y[j - 1])
                if j < ny - 1:
                    piece = piece.trim_by_plane((0.0, -1.0, 0.0), -cuts_y[j])
                if piece.is_empty():
                    continue  # an outline with a notch: this cell holds nothing
                x0, y0, z0, _, _, _ = piece.bounding_box()
                number = len(names) + 1
                name = f"{p.name}-piece{number}"  # as its file is called
                names.append(name)
                out.append(
                    replace(
                        p,
                        name=name,
                        file=f"{stem}-piece{number}.stl",
                        solid=piece.translate((-x0, -y0, -z0)),
                    )
                )
        splits.append(Split(p.name, tuple(names), cuts_x, cuts_y, (w, h)))
    return out, splits


def layout_plates(
    parts: Sequence[PrintPart], bed_mm: float
) -> list[tuple[PrintPart, int, float, float]]:
    """Shelf packing of every copy onto square beds, `BED_MARGIN_MM` clear of the edges:
    (part, plate, x, y) per copy.

    Tallest first in rows; a part larger than the bed gets a plate of its own.
    """
    copies = [p for p in parts for _ in range(p.count)]
    copies.sort(key=lambda p: -footprint_mm(p)[1])
    placed: list[tuple[PrintPart, int, float, float]] = []
    usable, margin = bed_mm - 2.0 * BED_MARGIN_MM, BED_MARGIN_MM
    plate, x, y, row = 0, 0.0, 0.0, 0.0
    for p in copies:
        w, h = footprint_mm(p)
        if w > usable or h > usable:  # (`split_oversized` leaves none)
            plate += 1 if (x or y) else 0
            placed.append((p, plate, margin, margin))
            plate, x, y, row = plate + 1, 0.0, 0.0, 0.0
            continue
        if x + w > usable:
            x, y, row = 0.0, y + row + PLATE_SPACING_MM, 0.0
        if y + h > usable:
            plate, x, y, row = plate + 1, 0.0, 0.0, 0.0
        placed.append((p, plate, margin + x, margin + y))
        x += w + PLATE_SPACING_MM
        row = max(row, h)
    return placed


def footprint_mm(p: PrintPart) -> tuple[float, float]:
    """Width and depth of a part as it lies on the print bed [mm]."""
    b = p.solid.bounding_box()
    return b[3] - b[0], b[4] - b[1]


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    vertices, faces = as_trimesh_arrays(solid)
    return trimesh.Trimesh(vertices, faces, process=False)


def plate_offsets_mm(
    placed: Sequence[tuple[PrintPart, int, float, float]], bed_mm: float
) -> list[float]:
    """x offset of each plate in plate.png: beds side by side, widened for oversized parts."""
    n_plates = 1 + max((k for _, k, _, _ in placed), default=0)
    widths = [bed_mm] * n_plates
    for p, k, x, _ in placed:
        widths[k] = max(widths[k], x + footprint_mm(p)[0])
    return [float(sum(widths[:k])) + k * PLATE_GAP_MM for k in range(n_plates)]


Placed = Sequence[tuple[PrintPart, int, float, float]]  # what `layout_plates` returns


def plate_solids(placed: Placed, bed_mm: float) -> list[tuple[str, int, float, Manifold]]:
    """Every copy of ``placed`` on its plate, the plates side by side (as plate.png shows
    them): (name, plate, plate x offset, solid)."""
    offsets = plate_offsets_mm(placed, bed_mm)
    out = []
    for k, (p, plate, x, y) in enumerate(placed):
        out.append(
            (
                f"{p.name}#{k}",
                plate,
                offsets[plate],
                p.solid.translate((offsets[plate] + x, y, 0.0)),
            )
        )
    return out


def fabrication_record(
    assembly: Assembly,
    parts: Sequence[PrintPart],
    placed: Placed,
    times_s: dict[str, float],
    extra: dict[str, Any],
) -> dict[str, Any]:
    plates: dict[str, set[int]] = {}
    for p, plate, _, _ in placed:
        plates.setdefault(p.name, set()).add(plate)
    records = []
    for p in parts:
        first = p.instances[0]
        lo = np.min([i.solid.bounding_box()[:3] for i in p.instances], axis=0)
        hi = np.max([i.solid.bounding_box()[3:] for i in p.instances], axis=0)
        size = np.subtract(p.solid.bounding_box()[3:], p.solid.bounding_box()[:3])
        records.append(
            {
                "name": p.name,
                "file": p.file,
                "kind": p.kind,
                "layer": p.layer,
                "count": p.count,
                "volume_mm3": round(float(p.solid.volume()), 3),
                "bbox_mm": {
                    "min": [round(float(v), 3) for v in lo],
                    "max": [round(float(v), 3) for v in hi],
                },
                "print_size_mm": [round(float(v), 3) for v in size],
                "print_orientation": "upside down (rotated 180 deg about x)"
                if first.flip
                else "as assembled, top face up",
                "supports": first.supports,
                "plates": sorted(plates.get(p.name, ())),
                "components": list(first.components),
                "note": first.note,
            }
        )
    levels = dict(sorted(assembly.stack.levels.items(), key=lambda kv: (kv[1], kv[0])))
    params = assembly.params
    return {
        "format": FABRICATION_FORMAT,
        "units": "mm",
        "params": params.to_json(),
        "layers": assembly.stack.n_layers,
        "layer_heights_mm": {
            str(k): [round(params.level_bottom_mm(k), 3), round(params.level_top_mm(k), 3)]
            for k in range(1, assembly.stack.n_layers + 1)
        },
        "layering": levels,
        "constraints": list(assembly.stack.constraints),
        "pins": [
            {
                "name": pin.name,
                "anchor": pin.anchor,
                "through": list(pin.holed),
                "xy": [float(v) for v in pin.xy],
            }
            for pin in assembly.pins
        ],
        "servo_hub": assembly.servo_hub,
        "parts": records,
        "times_s": {k: round(v, 4) for k, v in times_s.items()},
        "warnings": list(assembly.warnings),
        **extra,
    }


def write_outputs(
    out: Path,
    files: dict[str, Callable[[Path], None]],
    record: dict[str, Any],
    record_name: str = "fabrication.json",
) -> list[str]:
    """`synthesis.fileio.write_stage` of ``files`` and, last, the record (``record_name``)."""

    def write_record(path: Path) -> None:
        path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")

    return write_stage(out, {**files, record_name: write_record})


def write_stl_folder(parts: Sequence[PrintPart]) -> Callable[[Path], None]:
    def write(folder: Path) -> None:
        folder.mkdir()
        for p in parts:
            to_trimesh(p.solid).export(folder / Path(p.file).name, file_type="stl")

    return write


def write_plate_folder(placed: Placed) -> Callable[[Path], None]:
    """``plates/plate-N.3mf``: one file per print plate, its copies where `layout_plates`
    put them on the bed (a slicer loads one as it is: every part inside the print area)."""

    def write(folder: Path) -> None:
        folder.mkdir()
        plates: dict[int, list[tuple[str, Manifold]]] = {}
        for k, (p, plate, x, y) in enumerate(placed):
            plates.setdefault(plate, []).append((f"{p.name}#{k}", p.solid.translate((x, y, 0.0))))
        for plate, named in sorted(plates.items()):
            write_3mf(named)(folder / _plate_name(plate))

    return write


def _plate_name(plate: int) -> str:
    return f"plate-{plate + 1}.3mf"


def plate_files(placed: Placed) -> list[str]:
    """The files of the print plates of ``placed``, relative to OUT."""
    n_plates = 1 + max((k for _, k, _, _ in placed), default=0)
    return [f"plates/{_plate_name(k)}" for k in range(n_plates)]


def write_3mf(named: Sequence[tuple[str, Manifold]]) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        scene = trimesh.Scene()
        for name, solid in named:
            scene.add_geometry(to_trimesh(solid), node_name=name, geom_name=name)
        path.write_bytes(deterministic_3mf(scene.export(file_type="3mf")))

    return write


_UUID = re.compile(rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


def deterministic_3mf(data: bytes) -> bytes:
    """The same 3MF with its random UUIDs (trimesh draws one per object and build item)
    replaced by ones derived from their order, so that identical runs write identical
    files: the n-th UUID becomes uuid5(NAMESPACE_URL, "linkwright-3mf/n")."""
    source = zipfile.ZipFile(io.BytesIO(data))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as target:
        for info in source.infolist():
            content = source.read(info)
            if info.filename.endswith(".model"):
                content = _stable_uuids(content)
            fixed = zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0))
            fixed.compress_type = zipfile.ZIP_DEFLATED
            target.writestr(fixed, content)
    return out.getvalue()


def _stable_uuids(content: bytes) -> bytes:
    names: dict[bytes, bytes] = {}

    def stable(match: re.Match[bytes]) -> bytes:
        key = match.group(0)
        if key not in names:
            name = f"linkwright-3mf/{len(names)}"
            names[key] = str(uuid.uuid5(uuid.NAMESPACE_URL, name)).encode()
        return names[key]

    return _UUID.sub(stable, content)


def write_text(text: str) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.write_text(text, encoding="utf-8")

    return write
