"""`synthesis.fileio`: a stage's outputs all or none and only its own (`write_stage`), and
one command at a time in a folder (`folder_lock`)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from linkwright.cli import main
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fileio import MANIFEST, finite_json, folder_lock, write_stage


def _text(value: str) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.write_text(value)

    return write


def _folder(files: dict[str, str]) -> Callable[[Path], None]:
    def write(path: Path) -> None:
        path.mkdir()
        for name, value in files.items():
            (path / name).write_text(value)

    return write


def _in(names: list[str], value: str) -> Callable[[Path], None]:
    """Write each of ``names`` into the stage's folder."""

    def write(folder: Path) -> None:
        for name in names:
            (folder / name).write_text(value)

    return write


def _state(out: Path) -> dict[str, str]:
    """Every file under ``out`` but the owned folders' manifests, with its text."""
    return {
        str(p.relative_to(out)): p.read_text()
        for p in out.rglob("*")
        if p.is_file() and p.name != MANIFEST
    }


def test_a_rerun_replaces_its_own_names_and_keeps_the_rest(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_stage(out, {"a.json": _text("1"), "parts": _folder({"x.stl": "1", "y.stl": "1"})})
    (out / "mine.txt").write_text("mine")
    (out / "rig").mkdir()
    (out / "rig" / "log.csv").write_text("log")
    (out / "parts" / "my-bracket.stl").write_text("mine too")
    write_stage(out, {"a.json": _text("2"), "parts": _folder({"x.stl": "2"})})
    # y.stl of the first run does not linger in parts/; the user's own file there stays
    # (issue 26: fabricate replaced the folder whole and deleted it).
    assert _state(out) == {
        "a.json": "2",
        "parts/x.stl": "2",
        "parts/my-bracket.stl": "mine too",
        "mine.txt": "mine",
        "rig/log.csv": "log",
    }
    # A run that writes no parts/ removes its own files there, not the user's.
    write_stage(out, ["a.json", "parts"], _in(["a.json"], "3"))
    assert _state(out) == {
        "a.json": "3",
        "parts/my-bracket.stl": "mine too",
        "mine.txt": "mine",
        "rig/log.csv": "log",
    }


def test_an_owned_name_this_run_does_not_write_is_removed(tmp_path: Path) -> None:
    out = tmp_path / "out"
    owned = ["a.json", "anim.gif"]
    write_stage(out, owned, _in(owned, "1"))
    write_stage(out, owned, _in(["a.json"], "2"))
    assert _state(out) == {"a.json": "2"}


def test_a_failing_writer_changes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_stage(out, {"a.json": _text("1"), "b.json": _text("1")})

    def fail(path: Path) -> None:
        raise OSError("disk full")

    with pytest.raises(InputError, match="cannot write there: disk full"):
        write_stage(out, {"a.json": _text("2"), "b.json": fail})
    assert _state(out) == {"a.json": "1", "b.json": "1"}
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []


HOLD = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDONLY)
fcntl.flock(fd, fcntl.LOCK_EX)
print("held", flush=True)
time.sleep(30)
"""


def test_a_folder_another_command_holds_is_exit_2_for_every_writer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another process holds the folder: verify, fabricate, synth and design into it stop at
    once with exit 2 and the reason, and write nothing; once it is free, the lock nests."""
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "mine.txt").write_text("mine")
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        design = Path(__file__).parents[2] / "examples" / "garbage-truck" / "design.json"
        for argv in (
            ["verify", str(folder)],
            ["fabricate", str(folder)],
            ["synth", str(design), "-o", str(folder), "--samples", "100", "--jobs", "1"],
            ["design", str(design), "-o", str(folder), "--samples", "100", "--jobs", "1"],
        ):
            assert main(argv) == 2, argv
            assert "another linkwright command is using this folder" in capsys.readouterr().err
        with pytest.raises(InputError, match="another linkwright command"), folder_lock(folder):
            pass
        assert sorted(p.name for p in folder.iterdir()) == ["mine.txt"]
    finally:
        holder.kill()
        holder.wait()
    with folder_lock(folder), folder_lock(folder):  # free now; taken again it nests
        write_stage(folder, {"a.json": _text("1")})
    assert (folder / "a.json").read_text() == "1"


@pytest.mark.parametrize("where", ["under-a-file", "proc"])
def test_a_place_that_cannot_be_written_is_exit_2(
    tmp_path: Path, where: str, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("mine")
    out = blocker / "out" if where == "under-a-file" else Path("/proc/linkwright-test/out")
    design = Path(__file__).parents[2] / "examples" / "garbage-truck" / "design.json"
    argv = ["synth", str(design), "-o", str(out), "--samples", "200", "--jobs", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{out}: cannot write there" in err and "Traceback" not in err
    assert blocker.read_text() == "mine"


def test_unbounded_figures_become_null_so_that_the_record_is_json() -> None:
    import json
    import math

    record = {"Q": math.inf, "rows": [{"e": math.nan, "n": 3}, (1.5, -math.inf)], "ok": True}
    safe = finite_json(record)
    assert safe == {"Q": None, "rows": [{"e": None, "n": 3}, [1.5, None]], "ok": True}
    assert json.loads(json.dumps(safe, allow_nan=False)) == safe


def test_a_stage_puts_every_file_on_disk_before_any_is_moved_in(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The stage's files are synced together, after all are written (`fileio._UNSYNCED`):
    # each must still be, and before the first of them replaces anything in the folder.
    import os

    from linkwright.synthesis import fileio

    out = tmp_path / "out"
    out.mkdir()
    synced: list[str] = []
    fsync = os.fsync

    def noting(fd: int) -> None:
        fsync(fd)
        name = Path(f"/proc/self/fd/{fd}").readlink().name
        assert not (out / name).exists(), f"{name} was moved in before it was on disk"
        synced.append(name)

    monkeypatch.setattr(os, "fsync", noting)
    names = ["a.json", "b.svg", "c.json"]
    writers = {n: (lambda p, n=n: fileio.write_text_atomic(n, p)) for n in names}
    assert write_stage(out, writers) == names
    assert sorted(synced) == names
    assert [(out / n).read_text() for n in names] == names
    # Outside a stage, a file is synced as it is written.
    synced.clear()
    fileio.write_text_atomic("alone", tmp_path / "alone.txt")
    assert len(synced) == 1
