"""Fixtures shared by every test package."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from linkwright.synthesis.design import Design, parse_design
from linkwright.synthesis.kinematics import body_poses, compile_plan, solve
from linkwright.synthesis.linkage import Linkage, chain_linkage

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# car-roof-3's linkage.json is hand-made and has no depth ordering, and synth finds no
# layerable linkage for its design yet (issue 11): nothing can be stacked, simulated as
# printed, or fabricated.
UNBUILDABLE = {"car-roof-3"}


def bundled_examples(raises: type[BaseException]) -> list[Any]:
    """The bundled examples with a linkage.json, as test parameters; the unbuildable ones
    marked to fail with ``raises`` (strict: a fix shows as a pass to be recorded)."""
    return [
        pytest.param(name, marks=pytest.mark.xfail(raises=raises, strict=True, reason="issue 11"))
        if name in UNBUILDABLE
        else name
        for name in sorted(p.parent.name for p in EXAMPLES.glob("*/linkage.json"))
    ]


# The test files that take longest, longest first (their summed test times, measured:
# benchmarks/RESULTS.md, "The suite (item 5)"). `make test` hands whole files to its two
# workers (`--dist loadfile`) in the order they are collected; a long file collected last
# kept one worker busy for minutes after the other had finished. These run first, and every
# other file after them in its usual order: only the order changes. pytest-xdist (3.5 on)
# orders the files by their number of tests instead, unless told not to: pyproject's
# addopts pass --no-loadscope-reorder (3.8 on), without which this order is not kept.
LONGEST_FIRST = (
    "tests/linkwright/test_studio_browser.py",
    "tests/fabrication/test_slicer.py",
    "tests/fuzz/test_fuzz_commands.py",
    "tests/linkwright/test_pipeline.py",
    "tests/linkwright/test_studio_server.py",
    "tests/linkwright/test_batch.py",
    "tests/synthesis/test_synth.py",
    "tests/synthesis/path/test_path_synthesis.py",
    "tests/linkwright/test_wrote_lines.py",
    "tests/synthesis/test_synth_kernels.py",
    "tests/synthesis/test_kernel_cache.py",
    "tests/rig/test_rig_mechanism.py",
    "tests/linkwright/test_wheel.py",
    "tests/rig/test_rig_drive.py",
    "tests/linkwright/test_studio_linkage.py",
    "tests/sim/test_sim_verify.py",
    "tests/synthesis/path/test_path_task.py",
    "tests/synthesis/path/test_minimax.py",
    "tests/fuzz/test_fuzz_readers.py",
    "tests/synthesis/test_kernel_extension.py",
)
ROOT = EXAMPLES.parent


@pytest.hookimpl(trylast=True)  # after pytest's own grouping of parametrized fixtures
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The files of `LONGEST_FIRST` first, in its order; a stable sort keeps every file's
    own order of tests, and the order of the files it does not name."""
    gone = [name for name in LONGEST_FIRST if not (ROOT / name).is_file()]
    if gone:
        raise pytest.UsageError(f"tests/conftest.py: LONGEST_FIRST names no such file: {gone}")
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.relative_to(ROOT).as_posix(), len(rank)))


_FLOOR = [[-50, -40], [200, -40], [200, -20], [-50, -20]]
_REGION = [[-20, -10], [150, -10], [150, 120], [-20, 120]]


def plate_problem(
    xy: dict[str, list[float]],
    angles_deg: list[float],
    floor: list[list[float]] | None = None,
    region: list[list[float]] | None = None,
) -> tuple[Design, Linkage]:
    """A crank-rocker ``xy`` (q0, r0, p1, q1) carrying a 60 x 20 plate, and a design whose
    poses are read off its motion: the first pose where the joints are, then one at each
    crank angle of ``angles_deg`` (deg)."""
    probe = chain_linkage(xy, ["plate"])
    first = np.degrees(np.arctan2(xy["p1"][1] - xy["q0"][1], xy["p1"][0] - xy["q0"][0]))
    angles = np.array([first, *angles_deg])
    plan = compile_plan(probe)
    conf = solve(plan, probe.xy, np.radians(angles))
    poses = body_poses(plan, conf.joints, [[*xy["p1"], 0.3]], probe.xy)[0, :, 0]
    design = parse_design(
        {
            "format": "linkwright/design@1",
            "name": "plate",
            "fixed_bodies": [{"name": "floor", "polygon": floor or _FLOOR}],
            "moving_bodies": [
                {
                    "name": "plate",
                    "polygon": [[0, 0], [60, 0], [60, 20], [0, 20]],
                    "poses": [
                        {"x": x, "y": y, "theta_deg": float(np.degrees(t))} for x, y, t in poses
                    ],
                    "linkage_region": region or _REGION,
                }
            ],
        },
        "test",
    )
    return design, chain_linkage(xy, ["plate"], angles)


@pytest.fixture
def four_bar_problem() -> Callable[[list[float]], tuple[Design, Linkage]]:
    """A Grashof crank-rocker, and a design whose poses are read off its motion.

    Called with the crank angles (deg) of the poses after the first one.
    """
    xy = {"q0": [0.0, 0.0], "r0": [100.0, 0.0], "p1": [18.0, 24.0], "q1": [110.0, 90.0]}

    def make(angles_deg: list[float]) -> tuple[Design, Linkage]:
        return plate_problem(xy, angles_deg)

    return make


def debian_tool(path: str, package: str) -> str:
    """``path``, or a failed test saying which Debian package to install (the suite needs
    it: `.ci/system-deps` installs it for `make test`)."""
    import shutil

    if shutil.which(path) is None:
        pytest.fail(
            f"{path} not found: install Debian's {package!r} package "
            f"(apt-get install -y {package}; .ci/run does)"
        )
    return path
