"""``linkwright path CURVE -o OUT``: argument parsing and printing over `synthesize`.

Writes OUT/fourbar.json, OUT/fourbar.png, OUT/linkage.json and OUT/design.json
(a coupler body riding E, so ``linkwright simulate OUT/design.json
OUT/linkage.json`` sweeps the answer); exit 1 when Q misses the threshold.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from linkwright.synthesis.errors import (
    MAX_JOBS,
    CurveError,
    InputError,
    NoSolutionError,
    check_option,
)
from linkwright.synthesis.fileio import check_output_folder, folder_lock, wrote_line
from linkwright.synthesis.limits import MAX_SEED
from linkwright.synthesis.path.options import COUPLERS, METHODS

# The solvers (numpy, SciPy, SCIP) are imported by the handler when it runs: building the
# parser, and ``--help``, stays light.
if TYPE_CHECKING:
    from linkwright.synthesis.path.curve import Curve
    from linkwright.synthesis.path.fourbar import FourBar


def register(sub: Any) -> None:
    p = sub.add_parser(
        "path",
        help="synthesize a four-bar whose coupler traces CURVE",
        description="Path synthesis of a collinear four-bar (curve.json or an SVG with one "
        "path). Writes OUT/fourbar.json, OUT/fourbar.png, OUT/linkage.json, OUT/design.json.",
    )
    p.add_argument("curve", type=Path, help="curve.json or .svg")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--time-limit",
        type=float,
        default=30.0,
        help="seconds for the whole command, from its start (default 30)",
    )
    p.add_argument(
        "--threshold",
        type=float,
        default=5.0,
        help="Q [%%] to stop at (default 5); for a task of targets alone, the worst target's "
        "error in %% of its tolerance",
    )
    p.add_argument("--method", choices=METHODS, default="auto", help="solver (default auto)")
    p.add_argument(
        "--coupler",
        choices=COUPLERS,
        default="collinear",
        help="where the coupler point may be: on the line C-D (collinear, the paper's "
        "model; default), anywhere on the coupler (general), or both tried (auto)",
    )
    p.add_argument(
        "--anchor-box",
        type=_floats(4),
        metavar="XMIN,YMIN,XMAX,YMAX",
        help="task: both fixed pivots inside this box [mm] (replaces the file's anchor_region)",
    )
    p.add_argument(
        "--link-mm",
        type=_floats(2),
        metavar="MIN,MAX",
        help="task: the moving links' pin spacings within [MIN, MAX] mm (replaces link_mm)",
    )
    p.add_argument(
        "--frame-mm",
        type=_floats(2),
        metavar="MIN,MAX",
        help="task: the fixed link A-B within [MIN, MAX] mm (replaces frame_mm)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="cores: the portfolio's worker processes (default: all cores)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print the result record on stdout")
    p.set_defaults(handler=_path)


MAX_TIME_LIMIT_S = 24 * 3600.0


def _floats(n: int) -> Callable[[str], list[float]]:
    """An argparse type: ``n`` comma-separated finite numbers."""

    def parse(text: str) -> list[float]:
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) != n or not all(math.isfinite(v) for v in values):
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return values

    return parse


def with_options(curve: Curve, args: argparse.Namespace) -> Curve:
    """``curve`` with the task options of the command line in place of the file's."""
    from linkwright.synthesis.path.task import parse_task

    given = {
        "anchor_region": None
        if args.anchor_box is None
        else [[args.anchor_box[0], args.anchor_box[1]], [args.anchor_box[2], args.anchor_box[1]],
              [args.anchor_box[2], args.anchor_box[3]], [args.anchor_box[0], args.anchor_box[3]]],
        "link_mm": args.link_mm,
        "frame_mm": args.frame_mm,
    }  # fmt: skip
    options = {"anchor_region": "--anchor-box", "link_mm": "--link-mm", "frame_mm": "--frame-mm"}
    if all(v is None for v in given.values()):
        return curve
    data = {} if curve.task is None else curve.task.to_json()
    for key, value in given.items():
        if value is not None:
            try:
                parse_task({key: value}, options[key])
            except CurveError as exc:
                raise InputError(options[key], None, exc.reason) from None
            data[key] = value
    return replace(curve, task=parse_task(data, "the command line"))


def failure(curve: Curve, fourbar: FourBar, threshold: float, time_limit: float) -> str:
    """Why the answer is not one: the task's constraints it misses (and what SCIP proved
    cannot be met together), or Q above the threshold."""
    from linkwright.synthesis.path.portfolio import infeasibility_text

    task = fourbar.task
    if task is None or task["met"]:
        return (
            f"no four-bar with Q below {threshold:g} % within {time_limit:g} s; "
            f"best Q = {fourbar.Q:.2f} % (files written)"
        )
    missed = [r for r in task["constraints"] if not r["met"]]
    what = "; ".join(
        r["constraint"]
        + (f" by {-r['slack_mm']:.3g} mm" if r["slack_mm"] is not None else " (out of order)")
        for r in missed
    )
    told = infeasibility_text(task.get("infeasible") or {})
    return f"the task is not met: the best four-bar misses {what}. {told} (files written)"


def _path(args: argparse.Namespace) -> int:
    from linkwright.synthesis.path.curve import load_curve
    from linkwright.synthesis.path.portfolio import PathSettings, synthesize
    from linkwright.synthesis.path.stage import synthesis_deadline, write_path

    check_option("--time-limit", args.time_limit, 0.1, MAX_TIME_LIMIT_S)
    check_option("--threshold", args.threshold, 1e-6, 100.0)
    check_option("--jobs", args.jobs, 1, MAX_JOBS)
    check_option("--seed", args.seed, 0, MAX_SEED)
    check_output_folder(args.out)
    curve = with_options(load_curve(args.curve), args)
    if curve.task is not None and args.method == "ga":
        raise InputError(
            "--method", None, "the GA takes no task constraints; use auto, local or global"
        )
    settings = PathSettings(
        args.method, args.time_limit, args.threshold, args.jobs, args.seed, coupler=args.coupler
    )
    out: Path = args.out
    deadline = synthesis_deadline(args.started, args.time_limit)
    with folder_lock(out):  # an existing folder: nothing else writes it meanwhile
        result = synthesize(curve, settings, deadline=deadline)
        written, note = write_path(curve, result, out)
    fb = result.fourbar
    summary = {
        "Q": fb.Q,
        "threshold": args.threshold,
        "met": result.met_threshold,
        "method": fb.method,
        "stage": fb.stage,
        "coupler": fb.coupler,
        "bound": fb.bound,
        "task": fb.task,
        "time_s": fb.time_s,
        "files": written,
        "note": note,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{curve.name}: {fb.result_text()} by {fb.stage} ({fb.method}) in {fb.time_s:.1f} s"
            + (f"; {fb.bound_text()}" if fb.bound else "")
            + "".join(f"\n  {line}" for line in fb.slack_lines())
            + "\n"
            + wrote_line(out, [Path(p).name for p in written])
            + (f"\n{note}" if note else "")
        )
    if not result.met_threshold:
        raise NoSolutionError(failure(curve, fb, args.threshold, args.time_limit))
    return 0
