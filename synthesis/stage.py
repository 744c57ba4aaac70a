"""A stage folder: the one reader of what a folder holds, and the writers of the stages of
this package (`synth`, `simulate`). The command lines parse arguments and print; reading
and writing is here, so that the pipeline and the studio do the same as the commands.

A stage folder holds ``design.json``, ``linkage.json`` and ``stack.json`` (what ``synth``
writes), and the files of later stages beside them (``verify.json``, ``parts/``...). Every
write goes through `synthesis.fileio.write_stage`: whole or not at all, and only the names
the stage owns.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from linkwright.synthesis.design import Design, load_design, save_design
from linkwright.synthesis.errors import InputError
from linkwright.synthesis.fileio import write_json_atomic, write_stage, write_text_atomic
from linkwright.synthesis.linkage import Linkage, load_linkage, save_linkage
from linkwright.synthesis.motion import Motion, simulate_motion
from linkwright.synthesis.render import motion_svg
from linkwright.synthesis.stack import Stack, save_stack

if TYPE_CHECKING:  # the synthesis itself (numba kernels) only when it is run
    from linkwright.synthesis.synth.run import SynthesisResult

# The files synth owns in its output folder (`write_synth`).
SYNTH_FILES = (
    "design.json",
    "linkage.json",
    "stack.json",
    "synthesis.json",
    "preview.svg",
    "motion.json",
    "animation.svg",
)
# The files simulate owns in its output folder (`write_motion`).
MOTION_FILES = ("motion.json", "animation.svg")
# motion.json holds one entry per crank step of every joint and body: a program's input,
# written on one line (indented, each number took a line of its own, and the writing 4x
# as long: 6.5 ms of a synth's 30 kB at load 5).
MOTION_INDENT = None


def read_stage(folder: str | os.PathLike[str]) -> tuple[Design, Linkage]:
    """The design and linkage of a stage folder, the linkage checked against the design
    (it carries every moving body of the design, and only those); `InputError` naming the
    file otherwise."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(str(folder), None, "not a folder holding design.json and linkage.json")
    design = load_design(folder / "design.json")
    linkage = load_linkage(folder / "linkage.json")
    linkage.check_against_design(
        [b.name for b in design.moving_bodies], str(folder / "linkage.json")
    )
    return design, linkage


def write_synth(design: Design, result: SynthesisResult, out: Path, step_deg: float) -> list[str]:
    """Write synth's files into ``out``, all or none: the design as used, the linkage, the
    record, the motion and the pictures. The folder's other files (the user's, a later
    stage's, the bench's logs) stay."""
    return _write_synth_files(design, result.linkage, result.stack, result.record, out, step_deg)


def write_edited(
    design: Design, linkage: Linkage, stack: Stack | None, out: Path, step_deg: float
) -> list[str]:
    """Write synth's files for a linkage whose joints a person moved (the studio's edited
    candidate) into ``out``, all or none: no run made it, so there is no
    ``synthesis.json`` (an earlier one goes); ``stack`` None for one without a depth
    ordering. Verify and fabricate take the folder as they take synth's."""
    return _write_synth_files(design, linkage, stack, None, out, step_deg)


def _write_synth_files(
    design: Design,
    linkage: Linkage,
    stack: Stack | None,
    record: dict[str, Any] | None,
    out: Path,
    step_deg: float,
) -> list[str]:
    from linkwright.synthesis.synth.preview import preview_svg

    motion = simulate_motion(design, linkage, step_deg)
    writers: dict[str, Callable[[Path], None]] = {
        "design.json": lambda p: save_design(design, p),
        "linkage.json": lambda p: save_linkage(linkage, p),
        # The depth stack that verify simulates and fabricate prints; none for a linkage
        # without a depth ordering (an earlier run's goes).
        "stack.json": lambda p: None if stack is None else save_stack(stack, p),
        "synthesis.json": lambda p: None if record is None else write_json_atomic(record, p),
        "preview.svg": lambda p: write_text_atomic(preview_svg(design, linkage, motion), p),
        "motion.json": lambda p: write_json_atomic(motion.to_json(), p, MOTION_INDENT),
        "animation.svg": lambda p: write_text_atomic(motion_svg(design, linkage, motion), p),
    }
    assert tuple(writers) == SYNTH_FILES
    return write_stage(Path(out), writers)


def write_motion(design: Design, linkage: Linkage, motion: Motion, out: Path) -> list[str]:
    """Write simulate's ``motion.json`` and ``animation.svg`` into ``out``, both or none."""
    record = motion.to_json()
    svg = motion_svg(design, linkage, motion)
    writers: dict[str, Callable[[Path], None]] = {
        "motion.json": lambda p: write_json_atomic(record, p, MOTION_INDENT),
        "animation.svg": lambda p: write_text_atomic(svg, p),
    }
    assert tuple(writers) == MOTION_FILES
    return write_stage(Path(out), writers)
