"""`linkwright fabricate`: printable parts for a stage folder, or the clearance coupon."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from linkwright.flags import renamed
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fab_params import (
    MAX_MIN_FEATURE_MM,
    MIN_FEATURE_MM,
    FabParams,
    ParamError,
)
from linkwright.synthesis.fileio import check_output_folder, folder_lock, wrote_line

# Crank angles the fabrication check may step through: a tenth of a degree over a turn.
MAX_CHECK_ANGLES = 3600

# option -> (FabParams field, help); every length in mm.
LENGTH_OPTIONS = {
    "--link-height": ("link_height_mm", "LD, height of a link plate"),
    "--cap-height": ("cap_height_mm", "JD, height of a snap cap (and of the room for it)"),
    "--gap": ("gap_mm", "GP, gap between plates of adjacent layers"),
    "--link-width": ("link_width_mm", "width of links and connector arms"),
    "--clearance": ("clearance_mm", "radial pin/hole play (print the coupon to choose it)"),
    "--layer-height": ("layer_height_mm", "printer layer height; heights snap to whole layers"),
    "--body-height": ("body_height_mm", "thickness of the extruded bodies"),
    "--pin-diameter": ("pin_diameter_mm", "diameter of the snap pins"),
    "--lip": ("lip_mm", "how far a snap cap overhangs its hole"),
    "--bed-size": ("bed_size_mm", "side of the square print bed"),
}


def register(subparsers: Any) -> None:
    """Add ``fabricate`` to the ``linkwright`` command line."""
    defaults = FabParams()
    p = subparsers.add_parser(
        "fabricate",
        help="printable parts (STL/3MF) for a synthesized linkage",
        description="Joint connectors, a collision-free depth ordering and snap-fit parts for "
        "OUT/design.json + OUT/linkage.json; writes OUT/parts/*.stl, OUT/assembly.3mf, "
        "OUT/plates/plate-N.3mf (one per print plate), OUT/fabrication.json, "
        "OUT/assembly.svg and pictures. "
        "With --coupon, writes a clearance test piece into -o DIR instead.",
    )
    p.add_argument(
        "out", nargs="?", metavar="OUT", help="folder holding design.json and linkage.json"
    )
    p.add_argument("--coupon", action="store_true", help="write the clearance coupon (0.1-0.5 mm)")
    out = p.add_argument(
        "-o", "--out", dest="output", metavar="DIR", help="where to write (default: OUT)"
    )
    renamed(p, "--output", out)
    for option, (name, text) in LENGTH_OPTIONS.items():
        p.add_argument(
            option,
            type=float,
            dest=name,
            default=getattr(defaults, name),
            metavar="MM",
            help=f"{text} [mm] (default {getattr(defaults, name):g})",
        )
    p.add_argument(
        "--segments",
        type=int,
        default=defaults.segments,
        help=f"polygon sides of circles (default {defaults.segments})",
    )
    p.add_argument("--no-servo-hub", action="store_true", help="no Dynamixel horn hub on the crank")
    p.add_argument(
        "--min-feature",
        type=float,
        default=MIN_FEATURE_MM,
        metavar="MM",
        help="the narrowest wall or gap the printer makes well: thinner ones are warned about "
        f"[mm] (default {MIN_FEATURE_MM:g})",
    )
    p.add_argument(
        "--check-angles",
        type=int,
        default=5,
        metavar="N",
        help="crank angles at which the parts are checked not to intersect (default 5)",
    )
    no_render = p.add_argument(
        "--no-render",
        dest="no_pictures",
        action="store_true",
        help="skip assembly.png and plate.png",
    )
    renamed(p, "--no-pictures", no_render)
    p.add_argument("--json", action="store_true", help="print the fabrication record on stdout")
    p.set_defaults(handler=run)


def params_from_args(args: argparse.Namespace) -> FabParams:
    """`FabParams` from the parsed options; `InputError` names the option at fault."""
    values = {name: getattr(args, name) for name, _ in LENGTH_OPTIONS.values()}
    try:
        return FabParams(**values, segments=args.segments, servo_hub=not args.no_servo_hub)
    except ParamError as exc:
        options = {n: o for o, (n, _) in LENGTH_OPTIONS.items()} | {"segments": "--segments"}
        raise InputError(options.get(exc.field, "fabricate"), None, str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    from linkwright.fabrication.coupon import write_coupon
    from linkwright.fabrication.pipeline import fabricate

    params = params_from_args(args)
    if not 0.0 <= args.min_feature <= MAX_MIN_FEATURE_MM:
        raise InputError(
            "--min-feature",
            None,
            f"expected 0 (no check) to {MAX_MIN_FEATURE_MM:g} mm, got {args.min_feature:g}",
        )
    if not 1 <= args.check_angles <= MAX_CHECK_ANGLES:
        raise InputError(
            "--check-angles",
            None,
            f"expected 1 to {MAX_CHECK_ANGLES} (a tenth of a degree), got {args.check_angles}",
        )
    if args.coupon:
        if args.output is None:
            raise InputError("--coupon", None, "give the folder to write with -o DIR")
        check_output_folder(args.output)
        record = write_coupon(args.output, params)
        where = args.output
    else:
        if args.out is None:
            raise InputError("OUT", None, "give the folder holding design.json and linkage.json")
        where = args.output or args.out
        check_output_folder(where)
        with folder_lock(args.out):
            result = fabricate(
                args.out, params, where, args.check_angles, not args.no_pictures, args.min_feature
            )
        record = result.record
    if args.json:
        json.dump(record, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        if args.coupon:
            print(f"coupon: {len(record['parts'])} parts in {where}")
        else:
            count = sum(p["count"] for p in record["parts"])
            print(
                f"{count} parts ({len(record['parts'])} distinct) on {record['layers']} layers, "
                f"{record['plates']} plates\n" + wrote_line(where, result.files)
            )
            for warning in record["warnings"]:
                print(f"warning: {warning}", file=sys.stderr)
    return 0
