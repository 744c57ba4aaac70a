"""numba's cache of the kernels (`synthesis.synth.jit`, `linkwright.kernels`), for the
runs that compile at run time (LINKWRIGHT_KERNELS=jit, or a checkout whose kernels changed
since their extension was built): what the set-up compiles covers every synthesis, and a
cold command says it compiles before it does."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from linkwright.synthesis.synth import jit

ROOT = Path(__file__).resolve().parents[2]

# Counts numba's compiles while every bundled design is synthesized briefly, in a process
# of its own whose cache is the one the set-up (`make kernels`) completed.
_COUNT_COMPILES = """
import json, sys
from numba.core import event
compiled = []
class Listener(event.Listener):
    def on_start(self, ev): pass
    def on_end(self, ev): compiled.append(ev.data["dispatcher"].py_func.__qualname__)
event.register("numba:compile", Listener())
from linkwright.kernels import EXAMPLES
from linkwright.pipeline import bundled_examples
from linkwright.synthesis.design import load_design
from linkwright.synthesis.errors import NoSolutionError
from linkwright.synthesis.synth.run import synthesize
for name in bundled_examples():
    try:
        synthesize(load_design(EXAMPLES / name / "design.json"), samples=2500, jobs=2)
    except NoSolutionError:
        pass
print(json.dumps(sorted(set(compiled))))
"""


def _complete_cache(tmp_path: Path) -> Path:
    """A copy of this process's complete cache (the set-up compiled it), consistent while
    another test process writes the cache (a kernel compiled for other argument types).

    numba writes each file to a temporary name, then renames it over the old one, and an
    entry's data before the index that names it. So the copy leaves out the temporary
    files (one listed may be renamed away before it is read), and copies every index
    before any data: an entry in a copied index had its data written before the index was
    read, and so before the data is."""
    if not jit.is_complete(jit.CACHE):
        pytest.fail(f"{jit.CACHE} is not complete: run `make kernels` (make test does)")
    copy = tmp_path / "cache"
    files = [p for p in jit.CACHE.rglob("*") if p.is_file() and ".tmp." not in p.name]
    for path in sorted(files, key=lambda p: p.suffix != ".nbi"):
        target = copy / path.relative_to(jit.CACHE)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
    return copy


@pytest.mark.slow
def test_the_compiled_kernels_cover_every_bundled_design(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "LINKWRIGHT_KERNELS": "jit",
        "LINKWRIGHT_KERNEL_CACHE": str(_complete_cache(tmp_path)),
    }
    ran = subprocess.run(
        [sys.executable, "-c", _COUNT_COMPILES], env=env, capture_output=True, text=True
    )
    assert ran.returncode == 0, ran.stderr
    assert json.loads(ran.stdout.splitlines()[-1]) == []


def test_a_manifest_of_other_sources_is_not_complete(tmp_path: Path) -> None:
    jit.write_manifest(tmp_path, 1.0)
    assert jit.is_complete(tmp_path)
    manifest = json.loads((tmp_path / jit.MANIFEST).read_text())
    (tmp_path / jit.MANIFEST).write_text(json.dumps({**manifest, "sources": "0" * 16}))
    assert not jit.is_complete(tmp_path)


@pytest.mark.slow
def test_a_cold_synth_says_it_compiles_once_and_a_bad_design_is_told_first(
    tmp_path: Path,
) -> None:
    # Every kernel is in the cache but the mark of a complete one: the "compile" loads them.
    cache = _complete_cache(tmp_path)
    (cache / jit.MANIFEST).unlink()
    env = {**os.environ, "LINKWRIGHT_KERNELS": "jit", "LINKWRIGHT_KERNEL_CACHE": str(cache)}
    linkwright = [sys.executable, "-m", "linkwright"]
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "linkwright/design@1"}')
    told = subprocess.run(
        [*linkwright, "synth", str(bad), "-o", str(tmp_path / "bad")],
        env=env,
        capture_output=True,
        text=True,
    )
    assert told.returncode == 2
    assert "compiling" not in told.stderr and "name: required key is missing" in told.stderr

    design = ROOT / "examples" / "folding-table" / "design.json"
    argv = [*linkwright, "synth", str(design), "-o", str(tmp_path / "out"), "--samples", "2000"]
    cold = subprocess.run(argv, env=env, capture_output=True, text=True)
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count("compiling the synthesis kernels") == 1, cold.stderr
    assert "this happens once" in cold.stderr
    assert jit.is_complete(cache)
    warm = subprocess.run(argv, env=env, capture_output=True, text=True)
    assert warm.returncode == 0, warm.stderr
    assert "compiling" not in warm.stderr


def test_the_cache_holds_code_for_any_cpu_of_the_platform() -> None:
    """Every entry of the set-up's cache is keyed (and so compiled) for numba's generic CPU
    with no extra features, not this machine's model: a wheel built on one CPU is warm on
    another."""
    import pickle

    indexes = sorted(jit.CACHE.rglob("*.nbi"))
    assert len(indexes) > 50, indexes  # the kernels of every module
    for index in indexes:
        with index.open("rb") as f:
            pickle.load(f)  # numba's version
            _stamp, overloads = pickle.loads(f.read())
        for _signature, (_triple, cpu, features), _hashes in overloads:
            assert (cpu, features) == ("generic", ""), index
