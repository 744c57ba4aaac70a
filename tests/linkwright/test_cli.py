"""The command line: every command listed, exit statuses, simulate on every example."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from linkwright import cli
from linkwright.synthesis.design import Design, load_design, save_design
from linkwright.synthesis.linkage import Linkage, chain_linkage, save_linkage
from tests.synthesis.test_design_xml import BED

Problem = Callable[[list[float]], tuple[Design, Linkage]]

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(p.parent for p in (ROOT / "examples").glob("*/design.json"))
DESIGN_COMMANDS = (
    "synth",
    "simulate",
    "verify",
    "fabricate",
    "design",
    "path",
    "drive",
    "virtual-servo",
    "demo",
    "import",
    "studio",
    "batch",
    "report",
    "examples",
)


def test_every_bundled_example_is_here() -> None:
    names = {p.name for p in EXAMPLES}
    assert names >= {
        "wall-bed", "car-roof-2", "car-roof-3", "wall-chair", "power-shovel",
        "sofa-bed", "bulldozer", "garbage-truck", "folding-table",
    }  # fmt: skip


def test_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for command in DESIGN_COMMANDS:
        assert f"    {command} " in text or f"    {command}\n" in text, command


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.name)
def test_simulate_animates_every_example(
    example: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    status = cli.main(
        ["simulate", str(example / "design.json"), str(example / "linkage.json"),
         "-o", str(out), "--json"]
    )  # fmt: skip
    assert status == 0
    summary = json.loads(capsys.readouterr().out)
    motion = json.loads((out / "motion.json").read_text())
    design = load_design(example / "design.json")
    linkage = json.loads((example / "linkage.json").read_text())
    angles = linkage["pose_angles_deg"]
    assert motion["crank_deg"][0] == pytest.approx(angles[0])
    assert motion["crank_deg"][-1] == pytest.approx(angles[-1])
    assert summary["steps"] == len(motion["crank_deg"])
    assert set(motion["bodies"]) == {b.name for b in design.moving_bodies}
    # At every pose angle each body is where linkage.json says it is achieved.
    for body, achieved in linkage["achieved_poses"].items():
        for angle, pose in zip(angles, achieved, strict=True):
            a = int(np.argmin(np.abs(np.array(motion["crank_deg"]) - angle)))
            got = motion["bodies"][body][a]
            assert got["x"] == pytest.approx(pose["x"], abs=1e-3)
            assert got["y"] == pytest.approx(pose["y"], abs=1e-3)
    svg = (out / "animation.svg").read_text()
    assert svg.startswith("<svg") and "<animate " in svg


def test_a_bad_design_exits_2_naming_the_field_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    example = ROOT / "examples" / "garbage-truck"
    data = json.loads((example / "design.json").read_text())
    data["moving_bodies"][0]["poses"][1]["theta_deg"] = "abc"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    out = tmp_path / "out"
    status = cli.main(["simulate", str(bad), str(example / "linkage.json"), "-o", str(out)])
    assert status == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "bad.json: moving_bodies[0].poses[1].theta_deg: expected a finite number" in err
    assert not out.exists()


def test_a_linkage_that_does_not_close_exits_1_and_writes_nothing(
    four_bar_problem: Problem, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    design, linkage = four_bar_problem([100.0, 171.3])
    save_design(design, tmp_path / "design.json")
    # The crank of this crank-rocker turns fully, but its rocker does not: move the
    # crank tip out so the coupler can no longer reach at some angle.
    xy = {n: j.xy for n, j in zip(linkage.joint_names, linkage.joints, strict=True)}
    xy["p1"] = np.array([48.0, 64.0])
    angles = [np.degrees(np.arctan2(64.0, 48.0)), 200.0, 400.0]
    save_linkage(chain_linkage(xy, ["plate"], angles), tmp_path / "linkage.json")
    out = tmp_path / "out"
    status = cli.main(
        ["simulate", str(tmp_path / "design.json"), str(tmp_path / "linkage.json"), "-o", str(out)]
    )
    assert status == 1
    err = capsys.readouterr().err
    assert err.startswith("linkwright simulate: the linkage cannot be assembled at crank angle")
    assert not out.exists()


@pytest.mark.parametrize("step", ["0", "1e-9", "nan", "90"])
def test_the_step_is_bounded(tmp_path: Path, capsys: pytest.CaptureFixture[str], step: str) -> None:
    """1e-9 deg used to ask for billions of steps."""
    example = ROOT / "examples" / "garbage-truck"
    status = cli.main(
        ["simulate", str(example / "design.json"), str(example / "linkage.json"),
         "-o", str(tmp_path / "o"), "--step-deg", step]
    )  # fmt: skip
    assert status == 2
    assert "--step-deg: must be in [0.01, 45]" in capsys.readouterr().err


def test_an_internal_error_is_exit_3_in_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A bug (not bad input, not a "no") is exit 3 with one line and how to report it; the
    traceback only on request."""
    from linkwright.synthesis import cli as synthesis_cli

    def boom(args: object) -> int:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(synthesis_cli, "_synth", boom)
    argv = ["synth", str(ROOT / "examples" / "garbage-truck" / "design.json"), "-o", "o"]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LINKWRIGHT_TRACEBACK", raising=False)
    assert cli.main(argv) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: ZeroDivisionError: a bug" in err
    assert "please report it" in err and "Traceback" not in err
    monkeypatch.setenv("LINKWRIGHT_TRACEBACK", "1")
    assert cli.main(argv) == 3
    assert "Traceback" in capsys.readouterr().err


def test_a_stop_that_breaks_a_lock_on_its_way_out_is_the_stop_not_a_bug(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """SIGTERM landing inside a thread pool's wait (a Condition's own Python code) can make
    its way out fail ("cannot release un-acquired lock", seen once as exit 3 in the
    threaded synth's Ctrl-C test): the RuntimeError raised while handling the stop is the
    stop's exit status and words."""
    import threading

    from linkwright.synthesis import cli as synthesis_cli
    from linkwright.synthesis.errors import Terminated

    def stopped_in_a_wait(args: object) -> int:
        lock = threading.Lock()
        try:
            raise Terminated  # the signal handler's stop, inside the wait
        finally:
            lock.release()  # the wait's way out: RuntimeError, the stop its context

    monkeypatch.setattr(synthesis_cli, "_synth", stopped_in_a_wait)
    argv = ["synth", str(ROOT / "examples" / "garbage-truck" / "design.json"), "-o", "o"]
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 143
    err = capsys.readouterr().err
    assert err.strip() == "linkwright synth: terminated (SIGTERM)", err


def test_import_replaces_no_device_nor_its_input_and_names_a_bad_place(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """-o /dev/null (run as root it became a regular file), -o the input itself (it was
    overwritten with JSON) and -o under a regular file (exit 3) are exit 2, naming what is
    wrong, and nothing is replaced (issue 26, items 1 and 11); so is -o NAME/, which names a
    folder (a file NAME was written)."""
    import stat

    xml = tmp_path / "bed.xml"
    xml.write_text(BED)
    before = xml.read_text()
    (tmp_path / "file").write_text("mine")
    cases = {
        "/dev/null": "is not a regular file",
        str(xml): "is the input file",
        str(tmp_path / "file" / "x.json"): "is a file, not a folder",
        f"{tmp_path / 'new.json'}/": "is a folder",  # NAME/ names a folder
    }
    for out, said in cases.items():
        assert cli.main(["import", str(xml), "-o", out]) == 2, out
        assert said in capsys.readouterr().err, out
    assert stat.S_ISCHR(Path("/dev/null").stat().st_mode)
    assert xml.read_text() == before
    assert (tmp_path / "file").read_text() == "mine"
    assert not (tmp_path / "new.json").exists()
    assert cli.main(["import", str(xml), "-o", str(tmp_path / "bed.json")]) == 0


def test_fabricate_names_a_missing_out_once_and_an_output_that_is_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["fabricate"]) == 2
    err = capsys.readouterr().err
    assert err.count("fabricate") == 1 and "OUT" in err, err
    afile = tmp_path / "afile"
    afile.write_text("mine")
    truck = ROOT / "examples" / "garbage-truck"
    assert cli.main(["fabricate", str(truck), "-o", str(afile), "--no-render"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert afile.read_text() == "mine"


# The command as its console script runs it, an ``atexit`` function of the caller's first.
_AS_THE_COMMAND = """
import atexit, sys
atexit.register(lambda: print("atexit ran", file=sys.stderr, flush=True))
sys.argv[0] = "linkwright"
from linkwright.entry import run
run()
"""


def _as_the_command(argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``linkwright ARGV`` run as its console script runs it, its atexit function checked
    to have run (its line is stderr's last)."""
    done = subprocess.run(
        [sys.executable, "-c", _AS_THE_COMMAND, *argv],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )
    assert done.stderr.splitlines()[-1:] == ["atexit ran"], done.stderr
    return done


@pytest.mark.parametrize("command", sorted(cli.ENDS_AT_ONCE))
def test_a_command_that_ends_at_once_exits_as_the_interpreter_would(
    tmp_path: Path, command: str
) -> None:
    # `cli._end_now` skips the interpreter's teardown, not what can be seen of its exit:
    # the atexit functions run, and the exit status is the command's.
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    argv = {
        "synth": ["synth", str(bad), "-o", str(tmp_path / "out")],
        "simulate": ["simulate", str(bad), str(bad), "-o", str(tmp_path / "out")],
        "import": ["import", str(bad), "-o", str(tmp_path / "d.json")],
    }[command]
    done = _as_the_command(argv, tmp_path)
    assert done.returncode == 2, done.stderr
    assert "bad.json" in done.stderr


def test_a_synth_that_ends_at_once_hands_over_its_whole_output(tmp_path: Path) -> None:
    # Through a pipe, stdout is flushed before the process ends: the whole record, the same
    # as the synthesis.json written, and an exit status 0.
    design = ROOT / "examples" / "folding-table" / "design.json"
    out = tmp_path / "out"
    argv = ["synth", str(design), "-o", str(out), "--samples", "1000", "--jobs", "2", "--json"]
    done = _as_the_command(argv, tmp_path)
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    assert record == json.loads((out / "synthesis.json").read_text())
