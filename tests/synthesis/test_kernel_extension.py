"""The kernels compiled ahead of time (`synthesis.synth.jit`, `linkwright.kernels`): the
checkout's extension is built from its own sources, a process that uses it never imports
numba, and it finds bit for bit what numba's run-time compile finds."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from linkwright import kernels
from linkwright.synthesis.synth import jit

# Synthesizes each design briefly and prints what it found, and which compiler ran it. The
# designs between them run every entry point with every signature the extension exports
# (the build's own workload: a K = 1 multi-bar, a slider-crank, the K = 2 and K = 3 chains).
_SYNTHESIZE = """
import json, sys
from linkwright.kernels import EXAMPLES, WORKLOAD
from linkwright.synthesis.design import load_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.synth import jit
from linkwright.synthesis.synth.run import synthesize

def untimed(value):
    # without its timings and versions, which differ from run to run
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in ("times_s", "versions")}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value

found = {}
for name, samples in WORKLOAD:
    try:
        design = load_design(EXAMPLES / name / "design.json")
        result = synthesize(design, samples=samples, jobs=2, candidates=3)
    except NoSolutionError as error:
        found[name] = str(error)
        continue
    found[name] = {
        "winner": result.linkage.to_json(),
        "candidates": [c.linkage.to_json() for c in result.candidates],
        "record": untimed(result.record),
    }
print(json.dumps({"ahead_of_time": jit.AHEAD_OF_TIME, "numba": "numba" in sys.modules,
                  "found": found}))
"""


def _synthesize(mode: str | None) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k != jit.MODE_VARIABLE}
    if mode is not None:
        env[jit.MODE_VARIABLE] = mode
    ran = subprocess.run(
        [sys.executable, "-c", _SYNTHESIZE], env=env, capture_output=True, text=True
    )
    assert ran.returncode == 0, ran.stderr
    out: dict[str, object] = json.loads(ran.stdout.splitlines()[-1])
    return out


def test_the_checkouts_extension_is_built_from_its_sources() -> None:
    assert kernels.extension_fits(kernels.PACKAGE_KERNELS), (
        "the kernels' extension is missing or built from other sources: run `make kernels` "
        "(make test does)"
    )
    manifest = jit.read_manifest(jit.EXTENSION_MANIFEST)
    assert manifest is not None
    assert sorted(manifest["exports"]) == sorted(jit.ENTRY_POINTS)


@pytest.mark.slow
def test_the_extension_finds_what_numba_finds_without_importing_it() -> None:
    compiled = _synthesize(None)
    assert compiled["ahead_of_time"] is True
    assert compiled["numba"] is False  # nothing imported numba: no compiler's start-up
    by_numba = _synthesize("jit")
    assert by_numba["ahead_of_time"] is False and by_numba["numba"] is True
    found = compiled["found"]
    assert isinstance(found, dict)
    assert any(isinstance(v, dict) and v["candidates"] for v in found.values()), found
    assert compiled["found"] == by_numba["found"]


def test_a_kernel_only_compiled_code_calls_says_so_when_python_calls_it() -> None:
    script = (
        "from linkwright.synthesis.synth import jit, sweep\n"
        "assert jit.AHEAD_OF_TIME\n"
        "print(type(sweep.kinematic_batch).__name__)\n"
        "sweep.collision_pass()\n"
    )
    env = {k: v for k, v in os.environ.items() if k != jit.MODE_VARIABLE}
    ran = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert ran.stdout.split() == ["builtin_function_or_method"], ran.stderr
    assert "NotExportedError: the kernel sweep.collision_pass runs only inside" in ran.stderr
    assert "ENTRY_POINTS" in ran.stderr and "LINKWRIGHT_KERNELS=jit" in ran.stderr


def test_an_extension_of_other_sources_is_not_used(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(jit.MODE_VARIABLE, raising=False)
    manifest = jit.read_manifest(jit.EXTENSION_MANIFEST)
    assert manifest is not None, "run `make kernels`"
    other = tmp_path / "_kernels.json"
    monkeypatch.setattr(jit, "EXTENSION_MANIFEST", other)
    other.write_text(json.dumps(manifest))
    assert jit._load_extension() is not None
    other.write_text(json.dumps({**manifest, "sources": "0" * 16}))
    assert jit._load_extension() is None
    other.write_text(json.dumps({**manifest, "exports": {"sweep.kinematic_batch": ["nope"]}}))
    assert jit._load_extension() is None
    other.write_text("{")
    assert jit._load_extension() is None
    other.write_text(json.dumps(manifest))
    monkeypatch.setenv(jit.MODE_VARIABLE, "jit")
    assert jit._load_extension() is None


def test_several_signatures_of_an_entry_point_go_to_the_one_that_takes_the_arguments() -> None:
    def ints(x: object) -> str:
        if not isinstance(x, int):
            raise TypeError("not an int")
        return "int"

    def floats(x: object) -> str:
        if not isinstance(x, float):
            raise TypeError("not a float")
        return "float"

    call = jit._first_that_takes("m.f", [ints, floats])
    assert (call(1), call(1.5), call.__name__) == ("int", "float", "m.f")
    with pytest.raises(TypeError, match="not a float"):
        call("x")


def test_a_build_takes_the_checkouts_extension_only_where_it_fits(tmp_path: Path) -> None:
    into = tmp_path / "wheel"
    assert kernels.copy_extension(kernels.PACKAGE_KERNELS, into)
    assert kernels.extension_fits(into)
    assert kernels.extension_file(into).read_bytes() == (
        kernels.extension_file(kernels.PACKAGE_KERNELS).read_bytes()
    )
    other = tmp_path / "other"
    assert kernels.copy_extension(into, other)
    manifest = json.loads((other / "_kernels.json").read_text())
    (other / "_kernels.json").write_text(json.dumps({**manifest, "numba": "0.0.1"}))
    elsewhere = tmp_path / "elsewhere"
    assert not kernels.extension_fits(other)
    assert not kernels.copy_extension(other, elsewhere)
    assert not elsewhere.exists()


def test_without_a_c_compiler_the_build_leaves_the_kernels_to_numba(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv(jit.MODE_VARIABLE, "jit")  # main sets it; restored after the test
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))
    assert kernels.main(["--into", str(tmp_path / "wheel")]) == 0
    err = capsys.readouterr().err
    assert "no C compiler" in err and "install gcc" in err
    assert "compiles them on the first synthesis" in err
    assert not (tmp_path / "wheel").exists()


def test_the_checkouts_build_completes_numbas_cache_where_it_builds_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """`make kernels` runs the build alone: where the checkout's extension is built already
    or no C compiler is there, the build still leaves numba's cache complete for the
    in-process tests (here it is: the set-up compiled it), and says so; a wheel's build
    (``--into``) does not touch the cache."""
    monkeypatch.setenv(jit.MODE_VARIABLE, "jit")  # main sets it; restored after the test
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))
    monkeypatch.setattr(kernels, "PACKAGE_KERNELS", tmp_path / "checkout")
    assert kernels.main([]) == 0
    said = capsys.readouterr()
    assert "no C compiler" in said.err
    assert said.out == f"numba's kernels are compiled in {jit.CACHE}\n"
    assert kernels.main(["--into", str(tmp_path / "wheel")]) == 0
    assert "numba's kernels" not in capsys.readouterr().out
