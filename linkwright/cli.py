"""The ``linkwright`` command line: argument parsing and printing over library calls.

Every command of DESIGN.md is listed; stages register their own subcommands
(``<stage>.cli.register``). Exit status: 0 success, 1 the work ran and its
answer is no, 2 bad input or usage, each failure on one line.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from fabrication import cli as fabrication_cli
from linkwright import __version__, pipeline
from rig import cli as rig_cli
from sim import cli as sim_cli
from synthesis import cli as synthesis_cli
from synthesis.design import MAX_STEP_DEG, MIN_STEP_DEG, read_design
from synthesis.errors import LinkwrightError, Terminated, check_option
from synthesis.fileio import check_output_folder, write_json_atomic, write_stage, write_text_atomic
from synthesis.linkage import load_linkage
from synthesis.motion import simulate_motion
from synthesis.path import cli as path_cli
from synthesis.render import motion_svg

# Each stage's command line, in the order of the pipeline; each adds its subcommands
# with ``register(subparsers)``.
STAGES = (synthesis_cli, sim_cli, fabrication_cli, rig_cli, pipeline, path_cli)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="linkwright",
        description="From a sketch of rigid bodies and key poses to a printed, "
        "servo-driven planar linkage.",
    )
    parser.add_argument("--version", action="version", version=f"linkwright {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sim = sub.add_parser(
        "simulate",
        help="sweep a linkage's crank and write motion.json and an animation",
        description="Sweep the crank from the first to the last pose angle; write "
        "OUT/motion.json and OUT/animation.svg (open it in a browser).",
    )
    sim.add_argument("design", type=Path, help="design.json, or the original tool's .xml")
    sim.add_argument("linkage", type=Path, help="linkage.json")
    sim.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    sim.add_argument("--step-deg", type=float, default=1.0, help="crank step (default 1)")
    sim.add_argument("--json", action="store_true", help="print the result record on stdout")
    sim.set_defaults(handler=_simulate)

    for stage in STAGES:
        stage.register(sub)
    return parser


def _simulate(args: argparse.Namespace) -> int:
    check_option("--step-deg", args.step_deg, MIN_STEP_DEG, MAX_STEP_DEG)
    check_output_folder(args.out)
    design = read_design(args.design)
    linkage = load_linkage(args.linkage)
    motion = simulate_motion(design, linkage, args.step_deg)
    record = motion.to_json()
    svg = motion_svg(design, linkage, motion)
    out: Path = args.out
    write_stage(
        out,
        {
            "motion.json": lambda p: write_json_atomic(record, p),
            "animation.svg": lambda p: write_text_atomic(svg, p),
        },
    )
    first, last = float(motion.crank_deg[0]), float(motion.crank_deg[-1])
    worst = float(motion.transmission_deg.min())
    summary = {
        "motion": str(out / "motion.json"),
        "animation": str(out / "animation.svg"),
        "steps": int(motion.crank_deg.size),
        "crank_deg": [first, last],
        "min_transmission_deg": worst,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{design.name}: {motion.crank_deg.size} steps from {first:.1f} to {last:.1f} deg, "
            f"worst transmission angle {worst:.1f} deg\n"
            f"wrote {summary['motion']} and {summary['animation']}"
        )
    return 0


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise Terminated


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # SIGTERM stops a command as Ctrl-C does (exit 143 rather than 130). Only the main
    # thread of the main interpreter may set handlers: in-process callers elsewhere keep
    # theirs.
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return _handle(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _handle(args: argparse.Namespace) -> int:
    try:
        status: int = args.handler(args)
    except LinkwrightError as exc:
        print(f"linkwright {args.command}: {exc}", file=sys.stderr)
        return exc.exit_status
    except Terminated:
        print(f"linkwright {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"linkwright {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`| head`): nothing left to say, and no traceback.
        sys.stderr.close()
        return 1
    except Exception as exc:
        # A bug, not bad input nor a "no": exit 3, so that a script can tell the three apart.
        hint = "; run again with LINKWRIGHT_TRACEBACK=1 for the traceback"
        if os.environ.get("LINKWRIGHT_TRACEBACK"):
            traceback.print_exc()
            hint = ""
        print(
            f"linkwright {args.command}: internal error: {type(exc).__name__}: {exc}{hint}; "
            "please report it with the command and its input files",
            file=sys.stderr,
        )
        return 3
    return status


if __name__ == "__main__":
    sys.exit(main())
