"""Every command's entry point, in-process, on inputs mutated from the bundled examples.

The property, for each run: the exit status is 0, 1 or 2 (never 3, an internal error),
nothing says "Traceback", the command ends within a time bound, nothing is written
outside OUT and no file of the user's (the inputs beside OUT) changes, and a run that
ends with exit 2 (bad input) leaves OUT as it was.

Each command starts from the garbage truck (one body: the commands take seconds) and
mutates the files it reads. synth's fuzzing leaves ``search`` alone: its budget is the
user's to set within the stated limits, and the readers' fuzzing covers its bounds.
The long profile: ``make fuzz`` (see conftest.py).
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from linkwright import cli
from tests.fuzz.conftest import EXAMPLES, budget
from tests.fuzz.mutate import json_file, xml_file
from tests.synthesis.test_design_xml import BED

# Most of the commands' inputs stay valid (the readers' own fuzzing is hostile throughout),
# so that the work behind the readers meets odd geometry.
PLAUSIBLE = 0.7
# A hang guard, not a speed target: the slowest command here takes a few seconds.
TIME_BOUND_S = 120.0


@dataclass(frozen=True)
class Place:
    """A working folder three levels down in a scratch root: a name that climbs out of
    OUT (``../../../..``) still lands inside the root, where the check sees it."""

    root: Path
    work: Path

    @property
    def out(self) -> Path:
        return self.work / "out"


@contextmanager
def place() -> Iterator[Place]:
    with tempfile.TemporaryDirectory() as root:
        work = Path(root) / "a" / "b" / "work"
        work.mkdir(parents=True)
        yield Place(Path(root), work)


def _snapshot(folder: Path, skip: Path | None = None) -> dict[str, str]:
    """Every file under ``folder`` (but ``skip``) -> a hash of its bytes."""
    found = {}
    for path in sorted(folder.rglob("*")):
        if skip is not None and path.is_relative_to(skip):
            continue
        found[str(path.relative_to(folder))] = (
            hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "dir"
        )
    return found


def run(where: Place, argv: list[str], out: Path | None = None) -> int:
    """Run ``linkwright ARGV`` in-process and check the property; its exit status."""
    out = where.out if out is None else out
    outside = _snapshot(where.root, skip=out)
    inside = _snapshot(out) if out.is_dir() else None
    stdout, stderr = io.StringIO(), io.StringIO()
    start = time.monotonic()
    with redirect_stdout(stdout), redirect_stderr(stderr):
        status = cli.main(argv)
    took_s = time.monotonic() - start
    err = stderr.getvalue()
    assert status in (0, 1, 2), f"exit {status}: {err}"
    assert "Traceback" not in err + stdout.getvalue()
    assert took_s < TIME_BOUND_S, f"{argv[0]} took {took_s:.0f} s"
    assert _snapshot(where.root, skip=out) == outside, "wrote or changed a file outside OUT"
    if status == 2:
        assert err.startswith(f"linkwright {argv[0]}: "), err
        assert (_snapshot(out) if out.is_dir() else None) == inside, "exit 2 changed OUT"
    return status


def _truck_file(name: str) -> dict[str, object]:
    loaded: dict[str, object] = json.loads((EXAMPLES / "garbage-truck" / name).read_text())
    return loaded


DESIGN = _truck_file("design.json")
LINKAGE = _truck_file("linkage.json")


@st.composite
def truck_folder(draw: st.DrawFn, truck: Path, names: tuple[str, ...]) -> dict[str, bytes]:
    """The truck's files (design, linkage, stack, verify) with one of ``names`` mutated."""
    files = {
        name: (truck / name).read_bytes()
        for name in ("design.json", "linkage.json", "stack.json", "verify.json")
    }
    name = draw(st.sampled_from(names))
    files[name] = draw(json_file(json.loads(files[name]), plausible=PLAUSIBLE))
    return files


def _write(folder: Path, files: dict[str, bytes]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        (folder / name).write_bytes(content)


@settings(max_examples=budget(12))
@given(st.data())
def test_synth(truck: Path, data: st.DataObject) -> None:
    content = data.draw(json_file(DESIGN, avoid=("search",), plausible=PLAUSIBLE))
    with place() as where:
        (where.work / "design.json").write_bytes(content)
        argv = ["synth", str(where.work / "design.json"), "-o", str(where.out)]
        run(where, [*argv, "--samples", "300", "--jobs", "1"])


@settings(max_examples=budget(3))
@given(st.data())
def test_design(truck: Path, data: st.DataObject) -> None:
    """synth, verify, fabricate and the report in one: the stages meet odd designs too."""
    content = data.draw(json_file(DESIGN, avoid=("search",), plausible=PLAUSIBLE))
    with place() as where:
        (where.work / "design.json").write_bytes(content)
        argv = ["design", str(where.work / "design.json"), "-o", str(where.out)]
        run(where, [*argv, "--samples", "300", "--jobs", "1", "--no-render"])


@settings(max_examples=budget(15))
@given(st.data())
def test_simulate(truck: Path, data: st.DataObject) -> None:
    files = data.draw(truck_folder(truck, ("design.json", "linkage.json")))
    with place() as where:
        _write(where.work, files)
        argv = ["simulate", str(where.work / "design.json"), str(where.work / "linkage.json")]
        run(where, [*argv, "-o", str(where.out), "--step-deg", "5"])


@settings(max_examples=budget(8))
@given(st.data())
def test_verify(truck: Path, data: st.DataObject) -> None:
    files = data.draw(truck_folder(truck, ("design.json", "linkage.json", "stack.json")))
    with place() as where:
        _write(where.out, files)
        (where.out / "notes.txt").write_text("the user's own file")
        # 30 rpm, under the XM430's 46 rpm at no load: a third of the default's simulated
        # seconds for the same checks of the same mutated files.
        run(where, ["verify", str(where.out), "--no-render", "--speed-rpm", "30"])
        assert (where.out / "notes.txt").read_text() == "the user's own file"


@settings(max_examples=budget(6))
@given(st.data())
def test_fabricate(truck: Path, data: st.DataObject) -> None:
    files = data.draw(truck_folder(truck, ("design.json", "linkage.json", "stack.json")))
    with place() as where:
        _write(where.out, files)
        run(where, ["fabricate", str(where.out), "--no-render"])


@settings(max_examples=budget(20))
@given(st.data())
def test_drive_dry_run(truck: Path, data: st.DataObject) -> None:
    files = data.draw(truck_folder(truck, ("linkage.json", "verify.json")))
    with place() as where:
        _write(where.out, files)
        run(where, ["drive", str(where.out), "--dry-run", "--speed-rpm", "60"])


@settings(max_examples=budget(10))
@given(st.data())
def test_path(data: st.DataObject) -> None:
    curve = json.loads((EXAMPLES / "curves" / "kidney.json").read_text())
    content = data.draw(json_file(curve, plausible=PLAUSIBLE))
    with place() as where:
        (where.work / "curve.json").write_bytes(content)
        argv = ["path", str(where.work / "curve.json"), "-o", str(where.out)]
        run(where, [*argv, "--time-limit", "0.5", "--method", "local", "--jobs", "1"])


@settings(max_examples=budget(5))
@given(st.data())
def test_path_with_a_task(data: st.DataObject) -> None:
    task = json.loads((EXAMPLES / "gripper" / "curve.json").read_text())
    content = data.draw(json_file(task, plausible=PLAUSIBLE))
    with place() as where:
        (where.work / "curve.json").write_bytes(content)
        argv = ["path", str(where.work / "curve.json"), "-o", str(where.out)]
        run(where, [*argv, "--time-limit", "0.5", "--jobs", "1"])


@settings(max_examples=budget(40))
@given(st.data())
def test_import(data: st.DataObject) -> None:
    content = data.draw(xml_file(BED))
    with place() as where:
        (where.work / "bed.xml").write_bytes(content)
        where.out.mkdir()
        target = where.out / "design.json"
        run(where, ["import", str(where.work / "bed.xml"), "-o", str(target)])


# Where ``import -o`` may be told to write, each made in the working folder: only a new
# file, or a regular file of the user's, may be written; every other place is exit 2 with
# nothing changed (the FIFO still a FIFO, the link still a link to the same file).
PLACES = ("new", "regular", "fifo", "link", "link-to-dir", "input", "input-by-link",
          "under-a-file", "folder", "dot-dot-input")  # fmt: skip


def _make_place(work: Path, kind: str, name: str) -> tuple[str, bool]:
    """Make an output place of ``kind`` called ``name`` in ``work``; the path to give ``-o``
    and whether the command may write there."""
    import os

    (work / "outside.txt").write_text("the user's")
    if kind == "regular":
        (work / name).write_text("old")
    elif kind == "fifo":
        os.mkfifo(work / name)
    elif kind == "link":
        (work / name).symlink_to("outside.txt")
    elif kind == "link-to-dir":
        (work / "sub").mkdir()
        (work / name).symlink_to("sub")
    elif kind == "input":
        return str(work / "bed.xml"), False
    elif kind == "input-by-link":
        (work / name).symlink_to(".")
        return str(work / name / "bed.xml"), False
    elif kind == "under-a-file":
        (work / name).write_text("a file")
        return str(work / name / "design.json"), False
    elif kind == "folder":
        (work / name).mkdir()
    elif kind == "dot-dot-input":
        (work / "sub").mkdir(exist_ok=True)
        return str(work / "sub" / ".." / "bed.xml"), False
    return str(work / name), kind in ("new", "regular")


@settings(max_examples=budget(20))
@given(st.sampled_from(PLACES), st.sampled_from(["design.json", "d", "x.xml", ".hidden"]))
def test_import_writes_only_a_file_it_may(kind: str, name: str) -> None:
    with place() as where:
        (where.work / "bed.xml").write_text(BED)
        target, allowed = _make_place(where.work, kind, name)
        before = _snapshot(where.root)
        kinds = {p: (p.is_symlink(), p.is_fifo()) for p in where.work.rglob("*")}
        stderr = io.StringIO()
        with redirect_stdout(io.StringIO()), redirect_stderr(stderr):
            status = cli.main(["import", str(where.work / "bed.xml"), "-o", target])
        err = stderr.getvalue()
        assert "Traceback" not in err
        if allowed:
            assert status == 0, err
            assert json.loads(Path(target).read_text())["format"] == "linkwright/design@1"
            return
        assert status == 2 and err.startswith("linkwright import: ") and err.count("\n") == 1
        assert _snapshot(where.root) == before, f"{kind}: changed something"
        assert {p: (p.is_symlink(), p.is_fifo()) for p in where.work.rglob("*")} == kinds


def test_the_property_can_fail(monkeypatch: pytest.MonkeyPatch) -> None:
    """The checks see what they are for: a file written outside OUT, and exit 3."""
    with place() as where:
        shutil.copy(EXAMPLES / "garbage-truck" / "design.json", where.work / "design.json")
        argv = ["synth", str(where.work / "design.json"), "-o", str(where.out)]
        stray = where.root / "a" / "elsewhere"

        def leaky(args: object) -> int:
            stray.write_text("pwned")
            return 0

        monkeypatch.setattr(cli, "_handle", leaky)
        with pytest.raises(AssertionError, match="outside OUT"):
            run(where, argv)
        stray.unlink()
        monkeypatch.setattr(cli, "_handle", lambda args: 3)
        with pytest.raises(AssertionError, match="exit 3"):
            run(where, argv)
