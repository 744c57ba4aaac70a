"""``linkwright verify OUT``: the MuJoCo check of OUT's linkage, as a subcommand.

Thin: parse the arguments, call `sim.verify.verify`, write the files, print. The
design is re-read from ``OUT/design.json`` on every run, so an obstacle added there
is checked by the next run.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from linkwright.sim.servo import DEFAULT_SERVO, SERVOS
from linkwright.sim.settings import (
    DEFAULT_SAFETY_FACTOR,
    DEFAULT_SPEED_RPM,
    GRAVITY_MODES,
    MAX_PAYLOAD_G,
    VerificationError,
    VerifySettings,
)
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fileio import folder_lock, wrote_line


def register(subparsers: Any) -> None:
    """Add ``verify`` to the ``linkwright`` command line."""
    p = subparsers.add_parser(
        "verify",
        help="check OUT's linkage in MuJoCo physics",
        description="Drive OUT's linkage with a Dynamixel servo in MuJoCo from the first to the "
        "last pose and back; write OUT/model.xml (+ OUT/meshes/), OUT/verify.json, "
        "OUT/torque.png, OUT/clearance.png and OUT/animation.gif. Exit 1 if it does not pass.",
    )
    p.add_argument("out", type=Path, help="folder holding design.json and linkage.json")
    p.add_argument(
        "--servo",
        choices=sorted(SERVOS),
        default=DEFAULT_SERVO,
        help=f"the crank's servo (default {DEFAULT_SERVO})",
    )
    p.add_argument(
        "--speed-rpm",
        type=float,
        default=DEFAULT_SPEED_RPM,
        help=f"peak crank speed [rpm] (default {DEFAULT_SPEED_RPM:g})",
    )
    p.add_argument(
        "--gravity",
        choices=GRAVITY_MODES,
        default="plane",
        help="plane: -y, the design drawn as a side view (default); down: -z, "
        "the linkage lying on a table; none",
    )
    p.add_argument(
        "--payload",
        action="append",
        default=[],
        metavar="BODY=GRAMS",
        help="an extra mass at a moving body's centroid (repeatable)",
    )
    p.add_argument(
        "--safety-factor",
        type=float,
        default=DEFAULT_SAFETY_FACTOR,
        help="peak torque x this must stay under the stall torque (default 2)",
    )
    p.add_argument("--no-render", action="store_true", help="skip the animation (no OpenGL needed)")
    p.add_argument("--json", action="store_true", help="print the result record on stdout")
    p.set_defaults(handler=_verify)


def parse_payloads(values: list[str]) -> dict[str, float]:
    """``["bed=250", ...]`` -> ``{"bed": 250.0}``; `InputError` naming ``--payload`` otherwise."""
    payloads: dict[str, float] = {}
    for value in values:
        name, sep, grams = value.partition("=")
        try:
            mass = float(grams)
        except ValueError:
            mass = math.nan
        if not sep or not name or not (math.isfinite(mass) and 0 < mass <= MAX_PAYLOAD_G):
            raise InputError(
                "--payload",
                None,
                f"expected BODY=GRAMS with 0 < GRAMS <= {MAX_PAYLOAD_G:g}, got {value!r}",
            )
        payloads[name] = payloads.get(name, 0.0) + mass
    return payloads


def _verify(args: argparse.Namespace) -> int:
    # From reading the linkage to writing verify.json, the folder is this command's: a
    # re-synth into it meanwhile stops, so the verdict lands beside the linkage it is of.
    with folder_lock(args.out):
        return _verify_locked(args)


def _verify_locked(args: argparse.Namespace) -> int:
    # MuJoCo and trimesh when the command runs, not when the parser is built.
    from linkwright.sim.stage import write_verification
    from linkwright.sim.verify import verify_folder

    out: Path = args.out
    settings = VerifySettings(
        servo=args.servo,
        speed_rpm=args.speed_rpm,
        gravity=args.gravity,
        payloads_g=parse_payloads(args.payload),
        safety_factor=args.safety_factor,
    )
    from linkwright.progress import Progress

    with Progress() as progress:
        progress.update("verify: simulating")
        result = verify_folder(out, settings)
        record = write_verification(
            result, out, render=not args.no_render, progress=progress.update
        )
    if args.json:
        print(json.dumps({k: v for k, v in record.items() if k != "torque"}))
    else:
        print(_summary(record, out))
    if not result.passed:
        raise VerificationError("; ".join(result.failures))
    return 0


def _summary(record: dict[str, Any], out: Path) -> str:
    torque = record["torque"]
    clearance = record["clearance"]["min_mm"]
    lines = [
        f"{record['design']}: {'passed' if record['passed'] else 'FAILED'}",
        f"  loop closure {_g(record['loop_closure']['max_mm'])} mm, pose error "
        f"{_g(record['pose_error']['max_mm'])} mm at the pins / "
        f"{_g(record['pose_error']['max_deg'])} deg",
        f"  peak crank torque {torque['peak_Nm']:.3f} N m (allowed {torque['allowed_Nm']:.2f}), "
        f"inverse dynamics within {100 * (torque['inverse_agreement'] or 0):.2g}%",
        f"  least clearance {'n/a' if clearance is None else f'{clearance:.2f} mm'}, "
        f"transmission >= {record['transmission']['min_deg']:.1f} deg, "
        f"{len(record['contacts'])} forbidden contact(s)",
        wrote_line(out, _written(record, out)),
    ]
    return "\n".join(lines)


def _written(record: dict[str, Any], out: Path) -> list[str]:
    """What verify wrote: its record, the model (and its meshes: verify owns the folder,
    so it is there only when this run wrote it), the plots and the animation."""
    files = record["files"]
    names = ["verify.json", files["model"], *(["meshes/"] if (out / "meshes").is_dir() else [])]
    return names + [files[k] for k in ("torque_plot", "clearance_plot", "animation") if files[k]]


def _g(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2g}"
