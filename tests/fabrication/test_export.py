"""`linkwright fabricate` end to end: files, record, command line, coupon, atomic writes."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from linkwright.fabrication import pipeline
from linkwright.fabrication.assembly import Assembly
from linkwright.fabrication.cli import register
from linkwright.fabrication.coupon import COUPON_CLEARANCES_MM, coupon_assembly, coupon_parts
from linkwright.fabrication.export import print_parts
from linkwright.fabrication.parts import as_trimesh_arrays
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.stack import FabParams


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="linkwright")
    register(parser.add_subparsers())
    return parser


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return int(args.handler(args))


def test_fabricate_writes_every_output(stage_folder: Path) -> None:
    assert _run(["fabricate", str(stage_folder), "--no-render"]) == 0
    record = json.loads((stage_folder / "fabrication.json").read_text())
    assert record["format"] == "linkwright/fabrication@1"
    assert record["layers"] >= 2
    assert record["servo_hub"] is True
    stls = sorted((stage_folder / "parts").glob("*.stl"))
    assert {Path(p["file"]).name for p in record["parts"]} == {p.name for p in stls}
    for part in record["parts"]:
        mesh = trimesh.load(stage_folder / part["file"], file_type="stl")
        assert mesh.is_volume, part["name"]
        assert mesh.volume == pytest.approx(part["volume_mm3"], rel=1e-3)
        size = np.subtract(part["bbox_mm"]["max"], part["bbox_mm"]["min"])
        if part["count"] == 1:  # the assembled box (of all copies) is the printed one, turned
            assert sorted(np.round(size, 2)) == sorted(np.round(part["print_size_mm"], 2))
    assembly = trimesh.load(stage_folder / "assembly.3mf", file_type="3mf")
    assert len(assembly.geometry) == sum(p["count"] for p in record["parts"])
    # One 3MF per plate; on each, every copy sits on the bed, inside it with a margin,
    # and none overlaps another.
    bed = record["params"]["bed_size_mm"]
    assert record["plate_files"] == [f"plates/plate-{k + 1}.3mf" for k in range(record["plates"])]
    copies = 0
    for name in record["plate_files"]:
        plate = trimesh.load(stage_folder / name, file_type="3mf")
        bounds = [g.bounds for g in plate.dump()]
        copies += len(bounds)
        assert all(abs(b[0][2]) < 1e-6 for b in bounds)
        assert all(b[0][0] >= 5.0 - 1e-6 and b[1][0] <= bed - 5.0 + 1e-6 for b in bounds)
        assert all(b[0][1] >= 5.0 - 1e-6 and b[1][1] <= bed - 5.0 + 1e-6 for b in bounds)
        for i in range(len(bounds)):
            for j in range(i + 1, len(bounds)):
                (a0, a1), (b0, b1) = bounds[i], bounds[j]
                assert np.any(a1[:2] <= b0[:2] + 1e-6) or np.any(b1[:2] <= a0[:2] + 1e-6)
    assert copies == sum(p["count"] for p in record["parts"])
    sheet = (stage_folder / "assembly.svg").read_text()
    assert sheet.startswith("<svg") and "pin q0" in sheet
    spacers = [p for p in record["parts"] if p["kind"] == "spacer"]
    assert spacers and sum(p["count"] for p in spacers) >= len(spacers)


def test_options_reach_the_parts(stage_folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "wide"
    assert (
        _run(
            [
                "fabricate",
                str(stage_folder),
                "-o",
                str(out),
                "--clearance",
                "0.3",
                "--link-width",
                "12",
                "--no-servo-hub",
                "--no-render",
            ]
        )
        == 0
    )
    record = json.loads((out / "fabrication.json").read_text())
    assert record["params"]["clearance_mm"] == 0.3
    assert record["params"]["link_width_mm"] == 12.0
    assert record["servo_hub"] is False
    assert not (stage_folder / "fabrication.json").exists()


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--gap", "0.1"], "--clearance"),  # clearance must be smaller than the gap
        (["--link-height", "-1"], "--link-height"),
        (["--link-width", "5"], "--link-width"),
        # one number must not ask for unbounded work (issue 15)
        (["--link-height", "1e308"], "--link-height"),
        (["--segments", "100000"], "--segments"),
        (["--segments", "4"], "--segments"),
        (["--check-angles", "100000"], "--check-angles"),
    ],
)
def test_bad_options_name_themselves(stage_folder: Path, argv: list[str], option: str) -> None:
    with pytest.raises(InputError) as info:
        _run(["fabricate", str(stage_folder), *argv])
    assert info.value.source == option or option.lstrip("-").replace("-", "_") in str(info.value)
    assert not (stage_folder / "fabrication.json").exists()


def test_heights_snap_to_layers() -> None:
    params = FabParams(link_height_mm=3.07, gap_mm=0.33, layer_height_mm=0.2).snapped()
    assert params.link_height_mm == pytest.approx(3.0)
    assert params.gap_mm == pytest.approx(0.4)
    for value in (
        params.link_height_mm,
        params.cap_height_mm,
        params.gap_mm,
        params.body_height_mm,
    ):
        assert math.isclose(value / 0.2, round(value / 0.2), abs_tol=1e-9)


def test_failed_run_keeps_the_previous_output(
    stage_folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert _run(["fabricate", str(stage_folder), "--no-render"]) == 0
    before = (stage_folder / "fabrication.json").read_text()
    stl_before = sorted(p.name for p in (stage_folder / "parts").iterdir())

    def broken(*_: object) -> str:
        raise RuntimeError("disk full")

    monkeypatch.setattr("linkwright.fabrication.render.assembly_sheet_svg", broken)
    with pytest.raises(RuntimeError):
        _run(["fabricate", str(stage_folder), "--clearance", "0.3", "--no-render"])
    assert (stage_folder / "fabrication.json").read_text() == before
    assert sorted(p.name for p in (stage_folder / "parts").iterdir()) == stl_before
    assert not list(stage_folder.glob(".fabricate-*"))


def test_pictures_are_written(stage_folder: Path) -> None:
    """Both pictures, with no empty band across the assembly view (a row with nothing
    drawn is white from edge to edge: at most a margin's worth of them)."""
    from PIL import Image

    result = pipeline.fabricate(stage_folder, check_angles=2)
    for name in ("assembly.png", "plate.png"):
        data = (stage_folder / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    with Image.open(stage_folder / "assembly.png") as image:
        pixels = np.asarray(image.convert("L"))
    empty = np.all(pixels > 250, axis=1).mean()
    assert empty < 0.2, f"{empty:.0%} of assembly.png's rows are empty"
    assert result.record["times_s"]["ordering"] < 5.0


def test_the_legend_lists_the_layers_that_hold_a_part(
    assembly: Assembly, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import matplotlib.figure

    from linkwright.fabrication import render

    labels: list[str] = []
    save = matplotlib.figure.Figure.savefig

    def keep_labels(fig: matplotlib.figure.Figure, *args: object, **kwargs: object) -> None:
        legend = fig.axes[0].get_legend()
        labels.extend(t.get_text() for t in legend.get_texts())
        save(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep_labels)
    render.render_assembly_png(assembly, tmp_path / "a.png")
    held = {p.layer for p in assembly.parts}
    expected = ["bodies, connectors"] * (0 in held) + [f"layer {k}" for k in sorted(held) if k]
    assert labels == expected


def test_coupon_covers_the_clearances(tmp_path: Path) -> None:
    assert _run(["fabricate", "--coupon", "-o", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "coupon.json").read_text())
    assert record["clearances_mm"] == list(COUPON_CLEARANCES_MM)
    assert len(list((tmp_path / "coupon-parts").glob("*.stl"))) == 1 + len(COUPON_CLEARANCES_MM)
    solids = coupon_parts(FabParams())
    for name, solid in solids.items():
        vertices, faces = as_trimesh_arrays(solid)
        assert trimesh.Trimesh(vertices, faces).is_volume, name
    # Assembled, each tab clears its pin by its own clearance, and nothing intersects.
    assembled = coupon_assembly(FabParams())
    base = assembled["coupon-base"]
    for clearance in COUPON_CLEARANCES_MM:
        tab = assembled[f"coupon-tab-{clearance:.1f}mm"]
        _, _, z0, _, _, z1 = tab.bounding_box()
        shaft = base.trim_by_plane((0, 0, 1), z0 + 0.05).trim_by_plane((0, 0, -1), -(z1 - 0.05))
        assert shaft.min_gap(tab, 1.0) == pytest.approx(clearance, abs=0.005)
        assert (base ^ tab).volume() < 1e-6


def test_missing_folder_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        _run(["fabricate", str(tmp_path / "nope")])
    with pytest.raises(InputError):
        _run(["fabricate", "--coupon"])


def test_part_files_are_distinct_when_names_slug_alike(assembly: Assembly) -> None:
    """Part names come from the design: "a b", "a/b" and "a-b" all slug to "a-b", and each
    still gets its own file, inside parts/."""
    movable = [i for i, p in enumerate(assembly.parts) if p.kind != "spacer"][:3]
    assert len(movable) == 3
    parts = list(assembly.parts)
    for i, name in zip(movable, ("a b", "a/b", "a-b"), strict=True):
        parts[i] = replace(parts[i], name=name)
    files = [p.file for p in print_parts(replace(assembly, parts=tuple(parts)))]
    assert len(files) == len(set(files))
    assert {"parts/a-b.stl", "parts/a-b-2.stl", "parts/a-b-3.stl"} <= set(files)
    assert all(f.count("/") == 1 and f.startswith("parts/") for f in files)


def test_a_part_larger_than_the_bed_is_printed_in_pieces_that_fit(
    stage_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default bed takes every part of the four-bar whole; a 40 mm bed does not. Each
    part too large for it is cut into pieces that fit inside its 5 mm margin, named in a
    warning and in the record's split; together the pieces hold the part's whole volume."""
    assert _run(["fabricate", str(stage_folder), "--no-render"]) == 0
    whole = json.loads((stage_folder / "fabrication.json").read_text())
    assert not [w for w in whole["warnings"] if "print bed" in w] and whole["split"] == []
    big = {p["name"]: p for p in whole["parts"] if max(p["print_size_mm"][:2]) > 30.0}
    assert big  # the test means something: some part is over the 30 mm usable
    capsys.readouterr()
    assert _run(["fabricate", str(stage_folder), "--no-render", "--bed-size", "40"]) == 0
    record = json.loads((stage_folder / "fabrication.json").read_text())
    warned = [w for w in record["warnings"] if "larger than the 40 mm print bed" in w]
    assert {w.split()[1] for w in warned} == set(big)
    assert "printed in" in capsys.readouterr().err
    assert {s["part"] for s in record["split"]} == set(big)
    by_name = {p["name"]: p for p in record["parts"]}
    for split in record["split"]:
        pieces = [by_name[name] for name in split["pieces"]]
        assert len(pieces) >= 2 and split["part"] not in by_name
        # A piece is called as its file is, in the pictures and the warning too.
        assert all(Path(p["file"]).stem == p["name"] for p in pieces), pieces
        assert all(max(p["print_size_mm"][:2]) <= 30.0 + 1e-6 for p in pieces)
        volume = sum(p["volume_mm3"] for p in pieces)
        assert volume == pytest.approx(big[split["part"]]["volume_mm3"], rel=1e-3)


def test_identical_runs_write_identical_3mf_files(stage_folder: Path, tmp_path: Path) -> None:
    """trimesh draws a random UUID per object; the written 3MF replaces them by stable ones,
    so two runs are byte-identical, and the file still loads with every part."""
    first = tmp_path / "first"
    assert _run(["fabricate", str(stage_folder), "--no-render", "-o", str(first)]) == 0
    assert _run(["fabricate", str(stage_folder), "--no-render"]) == 0
    for name in ("assembly.3mf", "plates/plate-1.3mf"):
        assert (first / name).read_bytes() == (stage_folder / name).read_bytes(), name
    record = json.loads((stage_folder / "fabrication.json").read_text())
    loaded = trimesh.load(stage_folder / "assembly.3mf", file_type="3mf")
    assert len(loaded.geometry) == sum(p["count"] for p in record["parts"])
