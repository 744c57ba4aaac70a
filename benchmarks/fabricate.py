"""Time `linkwright fabricate` on every bundled example: sweep, ordering solve, geometry, checks.

Run: ``.venv/bin/python benchmarks/fabricate.py [FOLDER ...]``; prints a markdown table.
The paper reports a few ms for the ordering with Gecode; ours is SCIP (column "order").
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import platform
import sys
import tempfile
import time
from pathlib import Path

from linkwright.fabrication.pipeline import fabricate
from linkwright.synthesis.design import save_design
from linkwright.synthesis.errors import LinkwrightError
from linkwright.synthesis.layering import NoLayeringError, layering_problem, solve_layering
from linkwright.synthesis.linkage import save_linkage
from linkwright.synthesis.stack import FabParams
from linkwright.synthesis.stage import read_stage

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _test_cases(into: Path) -> list[Path]:
    """The fabrication tests' hand-made four-bar and slider-crank, as stage folders."""
    spec = importlib.util.spec_from_file_location(
        "cases", ROOT / "tests" / "fabrication" / "cases.py"
    )
    assert spec is not None and spec.loader is not None
    cases = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cases)
    folders = []
    for name in ("four_bar", "slider_crank"):
        folder = into / f"{name.replace('_', '-')} (test case)"
        folder.mkdir()
        design, linkage = getattr(cases, name)()
        save_design(design, folder / "design.json")
        save_linkage(linkage, folder / "linkage.json")
        folders.append(folder)
    return folders


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "folders",
        nargs="*",
        type=Path,
        help="stage folders (design.json + linkage.json, e.g. what synth wrote); default: "
        "the bundled examples' linkages and the tests' two mechanisms",
    )
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as work:
        if args.folders:
            folders = list(args.folders)
        else:
            folders = sorted(p for p in EXAMPLES.iterdir() if (p / "linkage.json").exists())
            folders += _test_cases(Path(work))
        for folder in folders:
            rows.append(_row(folder))
    _print(rows)
    return 0


def _row(folder: Path) -> tuple[str, ...]:
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        try:
            design, linkage = read_stage(folder)
            result = fabricate(folder, out=tmp, pictures=False)
        except NoLayeringError as exc:
            total = time.perf_counter() - start
            problem = layering_problem(design, linkage, FabParams().layering_settings())
            t0 = time.perf_counter()
            with contextlib.suppress(NoLayeringError):
                solve_layering(problem)
            proof = time.perf_counter() - t0
            return (
                folder.name,
                linkage.mechanism,
                "-",
                "-",
                f"{1000 * problem.sweep_time_s:.1f}",
                f"{1000 * proof:.1f}",
                "-",
                f"{total:.2f}",
                "no ordering: " + ", ".join(exc.parts),
            )
        except LinkwrightError as exc:
            return (folder.name, "-", "-", "-", "-", "-", "-", "-", str(exc)[:70])
        total = time.perf_counter() - start
    r = result.record
    t = r["times_s"]
    count = sum(p["count"] for p in r["parts"])
    note = "; ".join(w.split(":")[0] if len(w) > 60 else w for w in r["warnings"]) or ""
    return (
        folder.name,
        linkage.mechanism,
        f"{count} ({len(r['parts'])})",
        str(r["layers"]),
        f"{1000 * t['sweep']:.1f}",
        f"{1000 * t['ordering']:.1f}",
        f"{t['geometry'] + t['checks']:.2f}",
        f"{total:.2f}",
        note[:70],
    )


def _print(rows: list[tuple[str, ...]]) -> None:
    print(
        f"fabricate on {platform.processor() or platform.machine()}, "
        f"Python {platform.python_version()}\n"
    )
    print(
        "| example | mechanism | parts | layers | sweep ms | order ms "
        "| geometry+checks s | total s | notes |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    print("\nparts: copies (distinct files); order ms: the SCIP solve (with the minimal-conflict")
    print("search when there is no ordering); totals include checks at 5 crank angles and export.")


if __name__ == "__main__":
    sys.exit(main())
