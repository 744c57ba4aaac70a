"""The wheel is whole: built from this checkout, installed in a fresh venv outside it,
`linkwright demo` runs there on the examples the wheel carries."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_the_installed_wheel_runs_the_demo(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    pip = [sys.executable, "-m", "pip"]
    build = ["wheel", "--quiet", "--no-deps", "--no-build-isolation", "--wheel-dir", str(dist)]
    subprocess.run([*pip, *build, str(ROOT)], check=True, cwd=tmp_path)
    (wheel,) = dist.glob("linkwright-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    install = ["--python", str(python), "install", "--quiet", "--no-deps", "--no-index"]
    subprocess.run([*pip, *install, str(wheel)], check=True)
    # The dependencies come from this venv (a plain path: its .pth files, linkwright's
    # editable install among them, are not read), linkwright itself from the wheel.
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "elsewhere"
    work.mkdir()

    # The installed kernels compile once (about a minute) into a cache of this test's own:
    # numba keys its cache by the source files' paths, and each run's venv is a new one.
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}

    def linkwright(*argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(venv / "bin" / "linkwright"), *argv],
            cwd=work,
            capture_output=True,
            text=True,
            env=env,
        )

    where = subprocess.run(
        [str(python), "-c", "import linkwright; print(linkwright.__file__)"],
        cwd=work,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(venv), where
    # The studio's page ships whole: every file of its static folder.
    static = Path(where).parent / "studio" / "static"
    shipped = {p.name for p in static.iterdir()}
    assert shipped == {p.name for p in (ROOT / "linkwright" / "studio" / "static").iterdir()}
    assert "index.html" in shipped
    unknown = linkwright("demo", "--example", "nope")
    assert unknown.returncode == 2
    assert (
        "bundled: bulldozer, car-roof-2, " in unknown.stderr and "garbage-truck" in unknown.stderr
    )
    demo = linkwright("demo", "-o", "demo", "--samples", "300", "--jobs", "1", "--no-render")
    assert demo.returncode == 0, demo.stderr
    assert (work / "demo" / "report.html").is_file()
    assert (work / "demo" / "linkage.json").is_file()
