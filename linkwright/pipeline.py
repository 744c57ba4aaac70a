"""``linkwright design`` and ``linkwright demo``: synth, verify and fabricate in turn, then
``report.html``.

The stages are called as library functions and write their usual files into OUT; the run
stops at the first stage whose answer is no, and the report written then says which.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from linkwright.synthesis.cli import check_synth_options
from linkwright.synthesis.errors import InputError, LinkwrightError
from linkwright.synthesis.fileio import (
    check_output_folder,
    folder_lock,
    write_bytes_atomic,
    write_text_atomic,
)

# The stages and the report (numpy, MuJoCo, trimesh) are imported by `run_design` when it
# runs: building the parser, and ``--help``, stays light.
if TYPE_CHECKING:
    from linkwright.report import StageOutcome

STAGES = ("synth", "verify", "fabricate")
# Share of the whole run's progress bar per stage (synth dominates; see benchmarks).
_WEIGHTS = {"synth": 0.6, "verify": 0.25, "fabricate": 0.1, "report": 0.05}
# The demo: the front loader's four-bar passes all three stages in seconds, and its crank
# has room for the servo-horn hub, so the report ends with a prototype that can be driven.
DEMO_EXAMPLE = "garbage-truck"
DEMO_OUT = Path("linkwright-demo")
EXAMPLES = Path(__file__).resolve().parent / "examples"  # package data: in the wheel too


class StageFailedError(LinkwrightError):
    """A stage of ``design`` said no (exit 1) or found bad input (exit 2); names the stage."""

    def __init__(self, stage: str, cause: LinkwrightError, report: Path | None) -> None:
        where = f"; {report} says so" if report is not None else ""
        super().__init__(f"stopped at {stage}: {cause}{where}")
        self.stage = stage
        self.cause = cause
        self.exit_status = cause.exit_status


@dataclass(frozen=True)
class DesignOptions:
    """What ``design`` passes to its stages; None leaves the design's own setting."""

    samples: int | None = None
    seed: int | None = None
    jobs: int | None = None
    servo: str = "xm430-w350"
    render: bool = True


@dataclass(frozen=True)
class PipelineResult:
    """A finished run: every stage's outcome and the report's path."""

    design: str
    out: Path
    report: Path
    stages: tuple[StageOutcome, ...]
    records: dict[str, Any] = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(s.passed for s in self.stages)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "design": self.design,
            "out": str(self.out),
            "report": str(self.report),
            "passed": self.passed,
            "stages": [s.to_json() for s in self.stages],
        }
        synthesis = self.records.get("synthesis")
        if synthesis is not None:
            out["cost"] = synthesis["cost"]
        verification = self.records.get("verification")
        if verification is not None:
            out["torque_peak_Nm"] = verification["torque"]["peak_Nm"]
        fabrication = self.records.get("fabrication")
        if fabrication is not None:
            out["parts"] = sum(p["count"] for p in fabrication["parts"])
        return out


class PipelineProgress:
    """The stage (k of 3), what it is doing, and a bar over the whole run: one line redrawn
    on a terminal, plain lines elsewhere (`linkwright.progress.Progress`)."""

    def __init__(self, stream: TextIO, tty: bool | None = None) -> None:
        from linkwright.progress import Progress

        self.bar = Progress(stream, tty=tty)
        self.done = 0.0  # weight of the finished stages
        self.stage = ""
        self.best = 0.0  # the bar never moves back within a stage

    def start(self, stage: str) -> None:
        self.stage, self.best = stage, 0.0
        self.show(stage, 0.0)

    def finish(self) -> None:
        self.done += _WEIGHTS[self.stage]

    def show(self, detail: str, fraction: float) -> None:
        self.best = max(self.best, min(1.0, fraction))
        total = self.done + _WEIGHTS.get(self.stage, 0.0) * self.best
        step = f"[{STAGES.index(self.stage) + 1}/{len(STAGES)}] " if self.stage in STAGES else ""
        self.bar.update(f"{step}{detail}", total)

    def message(self, text: str) -> None:
        self.show(text, self.best)

    def close(self) -> None:
        self.bar.close()


def run_design(
    design_path: Path,
    out: Path,
    options: DesignOptions | None = None,
    progress: PipelineProgress | None = None,
    command: str = "",
) -> PipelineResult:
    """Synth, verify and fabricate ``design_path`` into ``out`` and write ``out/report.html``.

    Raises `StageFailedError` (after writing a report that names the failed stage) when a
    stage's answer is no; a bad design file raises its `InputError` before anything runs.
    """
    from linkwright.report import ReportInput, StageOutcome, build_report, part_pictures
    from linkwright.sim.servo import get_servo
    from linkwright.sim.stage import write_verification
    from linkwright.sim.verify import VerifySettings, verify_folder
    from linkwright.synthesis.design import read_design
    from linkwright.synthesis.stack import FabParams
    from linkwright.synthesis.stage import write_synth
    from linkwright.synthesis.synth.run import check_pose_gaps, synthesize

    options = options or DesignOptions()
    get_servo(options.servo)  # an unknown servo is bad input, before any work
    design = read_design(design_path)  # design.json or the original tool's .xml
    # Key poses nearer than the printing gap: bad input, before anything is written.
    check_pose_gaps(design, FabParams().snapped().gap_mm)
    out = Path(out)
    check_output_folder(out)
    report = out / "report.html"
    stages: list[StageOutcome] = []
    state: dict[str, Any] = {"linkage": None, "pictures": {}}
    records: dict[str, Any] = {}

    def page(failed: bool) -> Path:
        if progress is not None:
            progress.start("report")
            progress.message("report: writing")
        reached = {s.name for s in stages}
        outcomes = stages + [StageOutcome(n, False) for n in STAGES if n not in reached]
        html_text = build_report(
            ReportInput(
                design=design,
                out=out,
                stages=tuple(outcomes),
                linkage=state["linkage"],
                synthesis=records.get("synthesis"),
                verification=records.get("verification"),
                fabrication=records.get("fabrication"),
                part_pictures=state["pictures"],
                servo=options.servo,
                command=command,
            )
        )
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(html_text, report)
        if progress is not None:
            progress.show("report written" if not failed else "stopped", 1.0)
            progress.close()
        return report

    def attempt(stage: str, work: Callable[[], None]) -> None:
        if progress is not None:
            progress.start(stage)
        start = time.perf_counter()
        try:
            work()
        except LinkwrightError as exc:
            stages.append(StageOutcome(stage, False, time.perf_counter() - start, str(exc)))
            raise StageFailedError(stage, exc, page(failed=True)) from exc
        stages.append(StageOutcome(stage, True, time.perf_counter() - start))
        if progress is not None:
            progress.finish()

    def synth() -> None:
        sub = None
        if progress is not None:
            bar = progress

            def sub(stage: str, fraction: float, /, **detail: Any) -> None:
                bar.show(f"synth: {stage}", fraction)

        result = synthesize(design, options.samples, options.seed, options.jobs, sub)
        if progress is not None:
            progress.message("synth: writing")
        write_synth(design, result, out, design.search.step_deg)
        state["linkage"] = result.linkage
        records["synthesis"] = result.record

    def check() -> None:
        # Re-read from the folder, as `linkwright verify OUT` does.
        if progress is not None:
            progress.message("verify: simulating")
        result = verify_folder(out, VerifySettings(servo=options.servo))
        records["verification"] = write_verification(
            result,
            out,
            render=options.render,
            progress=progress.message if progress is not None else None,
        )
        if not result.passed:
            from linkwright.sim.verify import VerificationError

            raise VerificationError("; ".join(result.failures))

    def make() -> None:
        from linkwright.fabrication.pipeline import fabricate

        if progress is not None:
            progress.message("fabricate: parts and checks")
        record = fabricate(out, None, out, pictures=options.render).record
        records["fabrication"] = record
        if options.render:
            if progress is not None:
                progress.message("fabricate: part pictures")
            state["pictures"] = part_pictures(out, sorted({p["file"] for p in record["parts"]}))

    # The folder is this run's until it ends: a verify or a second design into it meanwhile
    # stops at once (`folder_lock`); the report is written even when synth fails.
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        attempt("synth", synth)
        attempt("verify", check)
        attempt("fabricate", make)
        path = page(failed=False)
    return PipelineResult(design.name, out, path, tuple(stages), records)


# The command line ------------------------------------------------------------------------


def register(subparsers: Any) -> None:
    """Add ``design`` and ``demo`` to the ``linkwright`` command line."""
    from linkwright.sim.servo import DEFAULT_SERVO, SERVOS

    p = subparsers.add_parser(
        "design",
        help="synth, verify and fabricate DESIGN.json into OUT, with OUT/report.html",
        description="Run synth, verify and fabricate in turn into OUT and write "
        "OUT/report.html, one self-contained page over the whole run. Stops at the first "
        "stage whose answer is no (exit 1, naming the stage); the report then says which.",
    )
    p.add_argument("design", type=Path, help="design.json, or the original tool's .xml")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    _common(p, DEFAULT_SERVO, sorted(SERVOS))
    p.set_defaults(handler=_design)

    d = subparsers.add_parser(
        "demo",
        help=f"run design on the bundled {DEMO_EXAMPLE} into ./{DEMO_OUT}/",
        description=f"`linkwright design examples/{DEMO_EXAMPLE}/design.json -o DIR`: the "
        "whole pipeline on a bundled example; prints where the report is.",
    )
    d.add_argument("-o", "--out", type=Path, default=DEMO_OUT, help=f"default ./{DEMO_OUT}")
    d.add_argument(
        "--example",
        default=DEMO_EXAMPLE,
        help=f"a folder of examples/ (default {DEMO_EXAMPLE})",
    )
    _common(d, DEFAULT_SERVO, sorted(SERVOS))
    d.set_defaults(handler=_demo)

    r = subparsers.add_parser(
        "report",
        help="write OUT/report.html over whatever stages OUT holds",
        description="One self-contained page over a stage folder: synth's (design.json, "
        "linkage.json) at least, with verify's and fabricate's records where they ran. "
        "Stages run one by one end with the same page `design` writes.",
    )
    r.add_argument("out", type=Path, metavar="OUT", help="a folder synth wrote")
    r.set_defaults(handler=_report)

    e = subparsers.add_parser(
        "examples",
        help="list the bundled designs and curves, or copy one out to start from",
        description="Without options, one line per bundled example: its name, what it is "
        "and the command that runs it. With --copy NAME DIR, copies that example's files "
        "into DIR (a new or empty folder).",
    )
    e.add_argument(
        "--copy", nargs=2, metavar=("NAME", "DIR"), help="copy example NAME into folder DIR"
    )
    e.set_defaults(handler=_examples)


def _common(p: argparse.ArgumentParser, default_servo: str, servos: list[str]) -> None:
    p.add_argument("--samples", type=int, help="initial samples (default: the design's search)")
    p.add_argument("--seed", type=int, help="random seed (default: the design's search.seed)")
    p.add_argument("--jobs", type=int, help="threads for synth (default: all cores)")
    p.add_argument(
        "--servo",
        choices=servos,
        default=default_servo,
        help=f"the crank's servo (default {default_servo})",
    )
    p.add_argument(
        "--no-render",
        action="store_true",
        help="skip the MuJoCo animation and the part pictures (no OpenGL needed)",
    )
    p.add_argument("--json", action="store_true", help="print the run's record on stdout")


def _options(args: argparse.Namespace) -> DesignOptions:
    check_synth_options(args.samples, args.seed, args.jobs)
    return DesignOptions(args.samples, args.seed, args.jobs, args.servo, not args.no_render)


def _command_line(args: argparse.Namespace) -> str:
    """The command that made this run, from its parsed arguments (shown in the report)."""
    words = ["linkwright", args.command]
    words += [str(args.design)] if args.command == "design" else []
    if args.command == "demo" and args.example != DEMO_EXAMPLE:
        words += ["--example", args.example]
    words += ["-o", str(args.out)]
    for option in ("samples", "seed", "jobs"):
        if getattr(args, option) is not None:
            words += [f"--{option}", str(getattr(args, option))]
    if args.servo != DesignOptions.servo:
        words += ["--servo", args.servo]
    words += ["--no-render"] if args.no_render else []
    return shlex.join(words)


def _design(args: argparse.Namespace) -> int:
    return _run(args.design, args.out, args)


def bundled_examples() -> list[str]:
    """The names of the examples that ship with linkwright (each a folder with a design)."""
    return sorted(p.parent.name for p in EXAMPLES.glob("*/design.json"))


def _demo(args: argparse.Namespace) -> int:
    names = bundled_examples()
    if args.example not in names:
        raise InputError("--example", None, f"no {args.example!r}; bundled: {', '.join(names)}")
    design = EXAMPLES / args.example / "design.json"
    status = _run(design, args.out, args)
    if not args.json:
        print(f"open {(args.out / 'report.html').resolve().as_uri()} in a browser")
    return status


def _run(design: Path, out: Path, args: argparse.Namespace) -> int:
    options = _options(args)
    command = _command_line(args)
    progress = PipelineProgress(sys.stderr)
    start = time.perf_counter()
    try:
        result = run_design(design, out, options, progress, command)
    except StageFailedError as exc:
        if args.json:
            print(
                json.dumps(
                    {
                        "design": str(design),
                        "passed": False,
                        "stage": exc.stage,
                        "reason": str(exc.cause),
                    }
                )
            )
        raise
    finally:
        progress.close()  # cleared before the last line, whatever ended the run
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        parts = ", ".join(f"{s.name} {s.seconds:.1f} s" for s in result.stages if s.seconds)
        print(
            f"{result.design}: passed synth, verify and fabricate ({parts}; "
            f"{time.perf_counter() - start:.1f} s in all)\nwrote {result.report}"
        )
    return 0


def _report(args: argparse.Namespace) -> int:
    from linkwright.report import folder_report
    from linkwright.synthesis.stage import read_stage

    read_stage(args.out)  # a folder that holds no synth output is bad input, named
    with folder_lock(args.out):
        report = folder_report(args.out)
    print(f"wrote {report}")
    return 0


@dataclass(frozen=True)
class Example:
    """A bundled example: its name, its files' folder or file, and what it is."""

    name: str
    files: tuple[Path, ...]
    about: str
    command: str


def bundled() -> list[Example]:
    """Every bundled example, designs first, then curves, each in name order."""
    found = []
    for design in sorted(EXAMPLES.glob("*/design.json")):
        data = json.loads(design.read_text())
        bodies = data.get("moving_bodies", [])
        poses = len(bodies[0].get("poses", [])) if bodies else 0
        k = len(bodies)
        about = f"{k} moving bod{'y' if k == 1 else 'ies'} x {poses} poses, {data['mechanism']}"
        if not (design.parent / "linkage.json").is_file():
            about += " (no printable linkage known for it yet)"
        files = tuple(sorted(p for p in design.parent.iterdir() if p.is_file()))
        name = design.parent.name
        found.append(Example(name, files, about, f"linkwright demo --example {name}"))
    curves = sorted(EXAMPLES.glob("*/curve.json")) + sorted((EXAMPLES / "curves").glob("*"))
    for curve in curves:
        name = curve.parent.name if curve.name == "curve.json" else curve.stem
        if curve.suffix == ".json":
            points = json.loads(curve.read_text()).get("points")
            kind = "a path task (targets)" if points is None else f"a curve of {len(points)} points"
        else:
            kind = f"a drawn curve ({curve.suffix[1:].upper()})"
        command = f"linkwright examples --copy {name} DIR; linkwright path DIR/{curve.name} -o OUT"
        found.append(Example(name, (curve,), f"for path, {kind}", command))
    return found


def _examples(args: argparse.Namespace) -> int:
    examples = {e.name: e for e in bundled()}
    if args.copy is None:
        width = max(len(name) for name in examples)
        for e in examples.values():
            print(f"{e.name:<{width}}  {e.about}: {e.command}")
        return 0
    name, where = args.copy[0], Path(args.copy[1])
    if name not in examples:
        raise InputError("--copy", None, f"no example {name!r}; bundled: {', '.join(examples)}")
    check_output_folder(where, "--copy")
    if where.is_dir() and any(where.iterdir()):
        raise InputError("--copy", None, f"{where} is not empty: copy into a new or empty folder")
    where.mkdir(parents=True, exist_ok=True)
    written = []
    for source in examples[name].files:
        target = where / source.name
        write_bytes_atomic(source.read_bytes(), target)
        written.append(target)
    print(f"wrote {', '.join(str(p) for p in written)}")
    return 0
