"""``linkwright report OUT`` over the stages run one by one, and ``linkwright examples``:
the listing, and a copy that starts a run."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from linkwright import cli
from linkwright.pipeline import EXAMPLES


def _stages(page: str) -> dict[str, tuple[str, str]]:
    """The summary table of a report page: stage -> (status, time)."""
    rows = re.findall(
        r'<tr class="[\w-]+"><td><code>(\w+)</code></td><td>([\w ]+)</td><td>([^<]*)</td>', page
    )
    return {name: (status, time) for name, status, time in rows}


def test_examples_lists_every_bundled_design_and_curve(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["examples"]) == 0
    listed = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    designs = {p.parent.name for p in EXAMPLES.glob("*/design.json")}
    curves = {p.parent.name for p in EXAMPLES.glob("*/curve.json")}
    curves |= {p.stem for p in (EXAMPLES / "curves").iterdir()}
    assert set(listed) == designs | curves
    for name in designs:
        k = len(json.loads((EXAMPLES / name / "design.json").read_text())["moving_bodies"])
        assert f"{k} moving bod" in listed[name] and f"--example {name}" in listed[name]


def test_report_over_stages_run_one_by_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A copied example (its design and linkage), verified: the report says verify passed
    in the time verify.json gives, and that fabricate has not run; after fabricate, that
    it has, and its command box makes the folder again."""
    out = tmp_path / "truck"
    assert cli.main(["examples", "--copy", "garbage-truck", str(out)]) == 0
    copied = sorted(p.name for p in out.iterdir())
    assert copied == sorted(p.name for p in (EXAMPLES / "garbage-truck").iterdir() if p.is_file())
    assert cli.main(["verify", str(out), "--no-render"]) == 0
    capsys.readouterr()
    assert cli.main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out / 'report.html'}"
    page = (out / "report.html").read_text()
    stages = _stages(page)
    verify_s = json.loads((out / "verify.json").read_text())["timing_s"]["total"]
    assert stages["verify"] == ("passed", f"{verify_s:.1f} s")
    assert stages["fabricate"] == ("not reached", "")
    assert "not run yet: fabricate" in page
    assert f"linkwright verify {out}" in page
    # No synthesis.json came with the copy: no run is on record that made its linkage, and
    # the synth line, which would replace it, is only a comment.
    (command,) = [b for b in re.findall(r"<pre>(.*?)</pre>", page, re.S) if "verify" in b]
    assert command.startswith("# no synthesis.json"), command
    assert not re.search(r"^linkwright synth", command, re.M), command

    assert cli.main(["fabricate", str(out), "--no-render", "--gap", "0.6"]) == 0
    assert cli.main(["report", str(out)]) == 0
    page = (out / "report.html").read_text()
    assert _stages(page)["fabricate"][0] == "passed"
    assert "Passed: synthesized, verified" in page
    assert f"linkwright fabricate {out} --gap 0.6" in page


def test_report_of_a_folder_without_a_linkage_names_what_is_missing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "design.json" in err or "linkage.json" in err, err
    assert not (tmp_path / "report.html").exists()


def test_examples_copy_refuses_a_folder_with_files_and_an_unknown_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "mine.txt").write_text("mine")
    assert cli.main(["examples", "--copy", "kidney", str(tmp_path)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]
    assert cli.main(["examples", "--copy", "no-such", str(tmp_path / "new")]) == 2
    assert "no example 'no-such'" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
