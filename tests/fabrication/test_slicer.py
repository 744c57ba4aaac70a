"""Parts a real slicer takes: every plate `fabricate` writes for the bundled examples, and
so every part on it, is sliced by Debian's PrusaSlicer (its command line, headless) on the
bed the parts were laid out for, and of the STLs one of each kind of part (a link, a body's
piece, a spacer) per example. Before, the demo's plate.3mf (two beds side by side, and a
260 mm part on a 220 mm bed) stopped it with "Objects could not fit on the bed"."""

from __future__ import annotations

import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from linkwright.fabrication.pipeline import NoSolutionError, fabricate
from linkwright.synthesis.stack import FabParams
from tests.conftest import bundled_examples, debian_tool

SLICER = "/usr/bin/prusa-slicer"
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BUNDLED = bundled_examples(NoSolutionError)


@pytest.fixture(scope="module")
def slicer() -> str:
    return debian_tool(SLICER, "prusa-slicer")


def _slice(slicer: str, model: Path, bed_mm: float, gcode: Path) -> subprocess.CompletedProcess:
    """Slice ``model``: a part's STL is placed by the slicer, a plate as it is laid out (the
    slicer's own arrange packs by rules of its own, as a user loading the plate would not)."""
    b = f"{bed_mm:g}"
    bed = f"--bed-shape=0x0,{b}x0,{b}x{b},0x{b}"
    argv = [slicer, "--export-gcode", str(model), bed, "--output", str(gcode)]
    if model.suffix == ".3mf":
        argv.insert(2, "--dont-arrange")
    return subprocess.run(argv, capture_output=True, text=True, timeout=120)


def _within_bed(plate: Path, bed_mm: float) -> list[str]:
    """The objects of a plate file (read back by trimesh) that reach outside the bed, less
    the margin kept clear round its edge."""
    import trimesh

    from linkwright.fabrication.export import BED_MARGIN_MM

    scene = trimesh.load(plate)
    out = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        xy = trimesh.transform_points(scene.geometry[name].vertices, transform)[:, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        if lo.min() < BED_MARGIN_MM - 1e-6 or hi.max() > bed_mm - BED_MARGIN_MM + 1e-6:
            out.append(f"{node}: {lo.round(2).tolist()} - {hi.round(2).tolist()}")
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_every_part_and_plate_of_a_bundled_example_slices(
    slicer: str, name: str, tmp_path: Path
) -> None:
    folder = tmp_path / name
    folder.mkdir()
    for file in ("design.json", "linkage.json"):
        shutil.copy(EXAMPLES / name / file, folder / file)
    record = fabricate(folder, FabParams(), pictures=False).record
    bed = record["params"]["bed_size_mm"]
    # Every part is on a plate, so slicing the plates slices every part as it is laid out.
    # An STL holds the same mesh: the largest of each kind of part covers the STL files and
    # the slicer's own placement of a part alone on the bed.
    assert all(part["plates"] for part in record["parts"]), record["parts"]
    largest: dict[str, str] = {}
    for part in sorted(record["parts"], key=lambda part: part["volume_mm3"]):
        largest[part["kind"]] = part["file"]
    models = [folder / file for file in largest.values()]
    models += [folder / f for f in record["plate_files"]]
    assert len(models) >= 3
    gcodes = [tmp_path / f"{model.stem}.gcode" for model in models]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:  # one slicer per core
        runs = list(pool.map(lambda m, g: _slice(slicer, m, bed, g), models, gcodes))
    for model, gcode, done in zip(models, gcodes, runs, strict=True):
        assert done.returncode == 0, f"{model.name}: {done.stderr[-500:]}"
        assert gcode.stat().st_size > 1000, model.name
    for plate in record["plate_files"]:
        assert _within_bed(folder / plate, bed) == [], plate


def test_the_bed_check_sees_a_part_off_the_bed(tmp_path: Path) -> None:
    """The slicer, told not to arrange, slices a part hanging off the bed without a word:
    the plates' own check is what catches it."""
    import trimesh

    inside = trimesh.creation.box(extents=(30.0, 30.0, 5.0))
    inside.apply_translation((50.0, 50.0, 2.5))
    off = trimesh.creation.box(extents=(30.0, 30.0, 5.0))
    off.apply_translation((215.0, 100.0, 2.5))
    good, bad = tmp_path / "good.3mf", tmp_path / "bad.3mf"
    trimesh.Scene([inside]).export(good)
    trimesh.Scene([inside, off]).export(bad)
    assert _within_bed(good, 220.0) == []
    assert len(_within_bed(bad, 220.0)) == 1
