"""``linkwright path CURVE -o OUT``: argument parsing and printing over `synthesize`.

Writes OUT/fourbar.json, OUT/fourbar.png, OUT/linkage.json and OUT/design.json
(a coupler body riding E, so ``linkwright simulate OUT/design.json
OUT/linkage.json`` sweeps the answer); exit 1 when Q misses the threshold.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

from synthesis.design import MAX_SEED
from synthesis.errors import MAX_JOBS, NoSolutionError, check_option
from synthesis.fileio import check_output_folder
from synthesis.path.curve import load_curve
from synthesis.path.portfolio import COUPLERS, METHODS, PathSettings, synthesize
from synthesis.path.stage import write_path


def register(sub: Any) -> None:
    p = sub.add_parser(
        "path",
        help="synthesize a four-bar whose coupler traces CURVE",
        description="Path synthesis of a collinear four-bar (curve.json or an SVG with one "
        "path). Writes OUT/fourbar.json, OUT/fourbar.png, OUT/linkage.json, OUT/design.json.",
    )
    p.add_argument("curve", type=Path, help="curve.json or .svg")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--time-limit", type=float, default=30.0, help="seconds (default 30)")
    p.add_argument("--threshold", type=float, default=5.0, help="Q [%%] to stop at (default 5)")
    p.add_argument("--method", choices=METHODS, default="auto", help="solver (default auto)")
    p.add_argument(
        "--coupler",
        choices=COUPLERS,
        default="collinear",
        help="where the coupler point may be: on the line C-D (collinear, the paper's "
        "model; default), anywhere on the coupler (general), or both tried (auto)",
    )
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="processes")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print the result record on stdout")
    p.set_defaults(handler=_path)


MAX_TIME_LIMIT_S = 24 * 3600.0


def _path(args: argparse.Namespace) -> int:
    check_option("--time-limit", args.time_limit, 0.1, MAX_TIME_LIMIT_S)
    check_option("--threshold", args.threshold, 1e-6, 100.0)
    check_option("--jobs", args.jobs, 1, MAX_JOBS)
    check_option("--seed", args.seed, 0, MAX_SEED)
    check_output_folder(args.out)
    curve = load_curve(args.curve)
    settings = PathSettings(
        args.method, args.time_limit, args.threshold, args.jobs, args.seed, coupler=args.coupler
    )
    result = synthesize(curve, settings)
    out: Path = args.out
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
        "time_s": fb.time_s,
        "files": written,
        "note": note,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{curve.name}: Q = {fb.Q:.2f} % by {fb.stage} ({fb.method}) in {fb.time_s:.1f} s"
            + (f"; {fb.bound_text()}" if fb.bound else "")
            + "\n"
            f"wrote {', '.join(written)}" + (f"\n{note}" if note else "")
        )
    if not result.met_threshold:
        raise NoSolutionError(
            f"no four-bar with Q below {args.threshold:g} % within {args.time_limit:g} s; "
            f"best Q = {fb.Q:.2f} % (files written)"
        )
    return 0
