"""The wheel is whole: built from this checkout, installed in a fresh venv outside it, it
puts `linkwright` alone at the top of site-packages, carries its kernels compiled ahead of
time (so the first `linkwright demo` there, with an empty cache, compiles nothing, starts no
numba and writes nothing into site-packages), and runs on the examples it carries."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_LIST_FILES = (
    "from importlib.metadata import distribution; "
    "print(*(f.as_posix() for f in distribution('linkwright').files))"
)


# A synthesis in the installed linkwright: its kernels are the extension's, and numba is
# never imported.
_NO_NUMBA = """
import sys
from linkwright.kernels import EXAMPLES
from linkwright.synthesis.design import load_design
from linkwright.synthesis.synth import jit
from linkwright.synthesis.synth.run import synthesize
synthesize(load_design(EXAMPLES / "folding-table" / "design.json"), samples=1000, jobs=2)
print(jit.AHEAD_OF_TIME, "numba" in sys.modules)
"""


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and modification time (ns)."""
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }


@pytest.mark.slow
def test_the_installed_wheel_runs_the_demo(tmp_path: Path) -> None:
    # What an earlier build left in the checkout's build folder, from before the one import
    # name: a top-level package there must not ship.
    plat = f"lib.{sysconfig.get_platform()}-{sys.implementation.cache_tag}"
    leftover = ROOT / "build" / plat / "sim" / "__init__.py"
    leftover.parent.mkdir(parents=True, exist_ok=True)
    leftover.write_text("")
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

    # An empty cache of this test's own: nothing is compiled into it.
    cache = tmp_path / "cache"
    env = {**os.environ, "XDG_CACHE_HOME": str(cache)}
    for name in (
        "NUMBA_CACHE_DIR",
        "LINKWRIGHT_KERNEL_CACHE",
        "NUMBA_CPU_NAME",
        "LINKWRIGHT_KERNELS",
    ):
        env.pop(name, None)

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
    # One import name: the distribution's files all sit under linkwright/ (and its
    # dist-info, and the console script outside site-packages).
    files = subprocess.run(
        [str(python), "-c", _LIST_FILES], check=True, capture_output=True, text=True, cwd=work
    ).stdout.split()
    top = {f.split("/")[0] for f in files if not f.startswith("..")}
    assert top == {"linkwright", "linkwright-0.1.0.dist-info"}, top
    suffix = sysconfig.get_config_var("EXT_SUFFIX")
    assert f"linkwright/synthesis/synth/_kernels{suffix}" in files
    assert "linkwright/synthesis/synth/_kernels.json" in files
    assert not [f for f in files if "/_compiled/" in f or "/.build-" in f]
    for generic in ("synthesis", "sim", "rig", "fabrication"):
        found = subprocess.run(
            [str(python), "-c", f"import {generic}"], cwd=work, capture_output=True, text=True
        )
        assert found.returncode != 0, f"`import {generic}` works: a top-level package"
    installed = Path(where).parent
    before = _tree(installed)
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
    # Warm from the first run: the kernels came with the wheel, compiled, and site-packages
    # is only read (it may be read-only).
    assert "compiling" not in demo.stderr, demo.stderr
    assert not list(cache.glob("linkwright/numba-*")), list(cache.rglob("*"))[:5]
    assert _tree(installed) == before
    started = subprocess.run(
        [str(python), "-c", _NO_NUMBA], cwd=work, env=env, capture_output=True, text=True
    )
    assert started.returncode == 0, started.stderr
    assert started.stdout.split() == ["True", "False"], started.stderr
    assert (work / "demo" / "report.html").is_file()
    assert (work / "demo" / "linkage.json").is_file()


# The stage folders, importable by these names only in a checkout's venv (the checkout is
# on its path): every module must import them as linkwright.<stage>, as the wheel has them.
STAGES = ("synthesis", "sim", "fabrication", "rig")


def _bare_stage_imports(source: str) -> set[str]:
    """The stages that ``source`` imports by their bare top-level names."""
    tops = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            tops |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            tops.add(node.module.split(".")[0])
    return tops & set(STAGES)


def test_no_module_imports_a_stage_by_its_bare_name() -> None:
    probe = "from sim.stage import x\nimport rig.cli, os\nfrom . import fabrication\n"
    assert _bare_stage_imports(probe) == {"sim", "rig"}
    folders = [*STAGES, "linkwright", "tests", "benchmarks"]
    # Each file once: linkwright/synthesis is a link to synthesis/.
    sources = {p.resolve() for f in folders for p in (ROOT / f).rglob("*.py")}
    assert len(sources) > 100, len(sources)
    bare = {
        str(p.relative_to(ROOT)): sorted(found)
        for p in sorted(sources)
        if (found := _bare_stage_imports(p.read_text()))
    }
    assert bare == {}, bare
