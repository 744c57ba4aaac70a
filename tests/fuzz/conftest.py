"""The fuzzing suite's two profiles, and the files it starts from.

``LINKWRIGHT_FUZZ=ci`` (the default, what `make test` runs): a fixed set of examples per
test (derandomized: CI sees the same cases every run), about a minute in all.
``LINKWRIGHT_FUZZ=long`` (`make fuzz`): fifty times as many, random, with Hypothesis's
example database in ``.hypothesis/`` so that a failure found once is tried first next time.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

PROFILE = os.environ.get("LINKWRIGHT_FUZZ", "ci")
if PROFILE not in ("ci", "long"):
    raise pytest.UsageError(f"LINKWRIGHT_FUZZ must be 'ci' or 'long', got {PROFILE!r}")
_SCALE = 50 if PROFILE == "long" else 1
_SLOW = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example]
settings.register_profile(
    "linkwright-ci", deadline=None, derandomize=True, database=None, suppress_health_check=_SLOW
)
settings.register_profile("linkwright-long", deadline=None, suppress_health_check=_SLOW)
settings.load_profile(f"linkwright-{PROFILE}")

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def budget(examples: int) -> int:
    """How many examples a test runs in this profile (``examples`` in CI)."""
    return examples * _SCALE


@pytest.fixture(scope="session")
def truck(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bundled garbage truck's folder with a real verify.json and fourbar.json beside
    it: the good files the commands' fuzzing starts from. Running synth here also
    compiles the kernels (on a new machine), outside any test's time bound."""
    from linkwright import cli

    folder = tmp_path_factory.mktemp("truck")
    for name in ("design.json", "linkage.json", "stack.json"):
        shutil.copy(EXAMPLES / "garbage-truck" / name, folder / name)
    assert cli.main(["verify", str(folder), "--no-render"]) == 0
    kidney = EXAMPLES / "curves" / "kidney.json"
    path_out = folder / "path"
    argv = ["path", str(kidney), "-o", str(path_out), "--time-limit", "1", "--method", "local"]
    assert cli.main([*argv, "--jobs", "1", "--threshold", "100"]) == 0
    shutil.copy(path_out / "fourbar.json", folder / "fourbar.json")
    shutil.rmtree(path_out)
    synth_out = tmp_path_factory.mktemp("warm")
    argv = ["synth", str(folder / "design.json"), "-o", str(synth_out / "o")]
    assert cli.main([*argv, "--samples", "200", "--jobs", "1"]) in (0, 1)
    return folder
