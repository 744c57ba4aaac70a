"""Assemblies of the hand-made mechanisms, built once per test session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import cases

from linkwright.fabrication.assembly import Assembly
from linkwright.fabrication.pipeline import plan_assembly
from linkwright.synthesis.design import save_design
from linkwright.synthesis.linkage import save_linkage
from linkwright.synthesis.stack import FabParams

CASES = ("four_bar", "slider_crank")


@pytest.fixture(scope="session", params=CASES)
def assembly(request: pytest.FixtureRequest) -> Assembly:
    design, linkage = getattr(cases, request.param)()
    built, _ = plan_assembly(design, linkage, FabParams().snapped())
    return built


@pytest.fixture
def stage_folder(tmp_path: Path) -> Path:
    """A folder like the one ``linkwright synth`` writes, holding the four-bar."""
    design, linkage = cases.four_bar()
    save_design(design, tmp_path / "design.json")
    save_linkage(linkage, tmp_path / "linkage.json")
    return tmp_path
