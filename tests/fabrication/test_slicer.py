"""Parts a real slicer takes: every STL and every plate `fabricate` writes for the bundled
examples is sliced by Debian's PrusaSlicer (its command line, headless) on the bed the
parts were laid out for. Before, the demo's plate.3mf (two beds side by side, and a 260 mm
part on a 220 mm bed) stopped it with "Objects could not fit on the bed"."""

from __future__ import annotations

import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fabrication.pipeline import NoSolutionError, fabricate
from synthesis.stack import FabParams
from tests.conftest import bundled_examples, debian_tool

SLICER = "/usr/bin/prusa-slicer"
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
BUNDLED = bundled_examples(NoSolutionError)


@pytest.fixture(scope="module")
def slicer() -> str:
    return debian_tool(SLICER, "prusa-slicer")


def _slice(slicer: str, model: Path, bed_mm: float, gcode: Path) -> subprocess.CompletedProcess:
    b = f"{bed_mm:g}"
    bed = f"--bed-shape=0x0,{b}x0,{b}x{b},0x{b}"
    argv = [slicer, "--export-gcode", str(model), bed, "--output", str(gcode)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120)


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
    models = [folder / p["file"] for p in record["parts"]]
    models += [folder / f for f in record["plate_files"]]
    assert len(models) >= 3
    gcodes = [tmp_path / f"{model.stem}.gcode" for model in models]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:  # one slicer per core
        runs = list(pool.map(lambda m, g: _slice(slicer, m, bed, g), models, gcodes))
    for model, gcode, done in zip(models, gcodes, runs, strict=True):
        assert done.returncode == 0, f"{model.name}: {done.stderr[-500:]}"
        assert gcode.stat().st_size > 1000, model.name
