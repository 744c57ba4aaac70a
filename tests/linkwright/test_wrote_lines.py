"""Each stage's "wrote" line lists every file it wrote into OUT, and nothing else: the
line is checked against the folder's listing before and after the stage."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from linkwright import cli
from linkwright.pipeline import EXAMPLES


def _entries(out: Path) -> dict[str, float]:
    """OUT's top-level entries (a folder's with ``/``) and their change times."""
    if not out.is_dir():
        return {}
    return {p.name + ("/" if p.is_dir() else ""): p.stat().st_mtime_ns for p in out.iterdir()}


def _wrote(text: str, out: Path) -> list[str]:
    line = next(line for line in text.splitlines() if line.startswith("wrote "))
    match = re.fullmatch(rf"wrote {re.escape(str(out))}/: (.+)", line)
    assert match, line
    return match.group(1).split(", ")


def _stage(argv: list[str], out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = _entries(out)
    assert cli.main(argv) == 0
    names = _wrote(capsys.readouterr().out, out)
    after = _entries(out)
    changed = {n for n, t in after.items() if before.get(n) != t}
    assert len(names) == len(set(names)), names
    assert set(names) == changed, (argv[0], sorted(names), sorted(changed))


def test_synth_simulate_verify_fabricate_say_what_they_wrote(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "truck"
    design = EXAMPLES / "garbage-truck" / "design.json"
    _stage(["synth", str(design), "-o", str(out), "--jobs", "1"], out, capsys)
    _stage(["verify", str(out)], out, capsys)
    _stage(["fabricate", str(out)], out, capsys)
    assert (out / "animation.gif").is_file() and (out / "plate.png").is_file()
    motion = tmp_path / "motion"
    argv = ["simulate", str(out / "design.json"), str(out / "linkage.json"), "-o", str(motion)]
    _stage(argv, motion, capsys)


def test_path_says_what_it_wrote(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "kidney"
    argv = ["path", str(EXAMPLES / "curves" / "kidney.json"), "-o", str(out)]
    _stage([*argv, "--time-limit", "4", "--jobs", "1", "--threshold", "50"], out, capsys)
