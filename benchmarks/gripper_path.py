"""The gripper's path search as a user runs it: how long each run takes, at which stage it
ends, and when the first SCIP answer that meets the task arrived.

Each run is ``linkwright path examples/gripper/curve.json -o DIR --time-limit T --jobs J``
under ``/usr/bin/time -v`` (wall and CPU time of the whole process), with one addition: the
portfolio's answers are time-stamped as they arrive (`run_portfolio`'s ``on_result``
wrapped before the command line runs), so each SCIP record of fourbar.json gets the time
since the process started. With several ``--python`` (the interpreters of two checkouts'
venvs, e.g. main and a branch), the runs alternate between them, run by run, so both see
the same load; ``--vary-seed`` gives run i ``--seed i`` (SCIP's seeds and the local
stage's), so that the runs are not all one luck. The machine's load average is read before
each run. Writes one JSON line a run to ``--out`` and a table on stdout; nothing else
outside a temporary folder.

    .venv/bin/python benchmarks/gripper_path.py --runs 20 --time-limit 60 \\
        --python new=.venv/bin/python --python main=/work/main-tree/.venv/bin/python
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
GRIPPER = ROOT / "examples" / "gripper" / "curve.json"
# Run inside the measured process before the command line: each portfolio answer's arrival
# is written (time.monotonic, the call of run_portfolio it belongs to) to $STAMPS.
_STAMPING = """
import json, os, time
import linkwright.synthesis.path.portfolio as portfolio
_run, _calls, _stamps = portfolio.run_portfolio, [0], []
def _stamped(tasks, jobs, deadline, on_result, *rest, **named):
    call = _calls[0]
    _calls[0] += 1
    def on_result_stamped(index, result):
        _stamps.append([time.monotonic(), call])
        return on_result(index, result)
    try:
        return _run(tasks, jobs, deadline, on_result_stamped, *rest, **named)
    finally:
        with open(os.environ["STAMPS"], "w") as f:
            json.dump(_stamps, f)
portfolio.run_portfolio = _stamped
import sys
from linkwright.cli import main
sys.exit(main())
"""


def load_average() -> float:
    """The machine's one-minute load average."""
    return os.getloadavg()[0]


def one_run(python: str, out: Path, time_limit: float, jobs: int, seed: int) -> dict[str, Any]:
    """One measured run of the command into ``out``: its stage, times and first answer."""
    stamps = out.with_suffix(".stamps.json")
    env = {**os.environ, "STAMPS": str(stamps)}
    argv = [python, "-c", _STAMPING, "path", str(GRIPPER), "-o", str(out),
            "--time-limit", f"{time_limit:g}", "--jobs", str(jobs),
            "--seed", str(seed)]  # fmt: skip
    load = load_average()
    t0 = time.monotonic()
    done = subprocess.run(
        ["/usr/bin/time", "-v", *argv], capture_output=True, text=True, env=env, check=False
    )
    wall = time.monotonic() - t0

    def timed(name: str) -> float:
        return float(re.search(rf"{name}: ([0-9.]+)", done.stderr).group(1))  # type: ignore[union-attr]

    record = json.loads((out / "fourbar.json").read_text())
    models = (record.get("scip") or {}).get("models", [])
    arrived = json.loads(stamps.read_text()) if stamps.is_file() else []
    # The first call of run_portfolio is the SCIP portfolio; its answers come in the order
    # the records were appended.
    portfolio = [t - t0 for t, call in arrived if call == 0]
    first = None
    for i, (model, at) in enumerate(zip(models, portfolio, strict=False)):
        if model.get("violation") == 0.0:
            first = {
                "at_s": round(at, 2),
                "of": f"{i + 1} of {len(models)}",
                "model": [model["configuration"], model.get("direction"), model.get("seed")],
                "model_s": round(model["time_s"], 2),
            }
            break
    return {
        "exit": done.returncode,
        "met": bool(record.get("task", {}).get("met")),
        "stage": record["stage"],
        "wall_s": round(wall, 2),
        "search_s": round(record["time_s"], 2),
        "cpu_s": round(timed("User time \\(seconds\\)") + timed("System time \\(seconds\\)"), 2),
        "load": round(load, 2),
        "models": len(models),
        "cpu_share": (record.get("scip") or {}).get("cpu_share"),
        "first_met": first,
        "clock_utc": time.strftime("%H:%M:%S", time.gmtime()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=20, help="runs of each interpreter")
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--python",
        action="append",
        default=[],
        help="LABEL=PATH of an interpreter whose linkwright to run (repeat to alternate)",
    )
    parser.add_argument("--out", type=Path, default=Path("gripper_path.jsonl"))
    parser.add_argument(
        "--vary-seed", action="store_true", help="run i passes --seed i (default: --seed 0)"
    )
    args = parser.parse_args()
    pythons = [p.split("=", 1) for p in args.python] or [["this", sys.executable]]
    rows: dict[str, list[dict[str, Any]]] = {label: [] for label, _ in pythons}
    with tempfile.TemporaryDirectory() as tmp, args.out.open("a") as log:
        for run in range(args.runs):
            for label, python in pythons:
                seed = run if args.vary_seed else 0
                row = {"label": label, "run": run, "seed": seed, **one_run(
                    python, Path(tmp) / f"{label}-{run}", args.time_limit, args.jobs, seed
                )}  # fmt: skip
                rows[label].append(row)
                log.write(json.dumps(row) + "\n")
                log.flush()
                print(json.dumps(row), flush=True)
    for label, done in rows.items():
        walls = sorted(r["wall_s"] for r in done)
        print(
            f"{label}: {len(done)} runs, {sum(r['met'] for r in done)} met; wall s median "
            f"{statistics.median(walls):.1f}, max {walls[-1]:.1f}; "
            f"CPU s median {statistics.median(r['cpu_s'] for r in done):.1f}"
        )


if __name__ == "__main__":
    main()
