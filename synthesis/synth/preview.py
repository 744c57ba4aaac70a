"""``preview.svg``: the synthesized mechanism drawn at every input pose, in one still picture."""

from __future__ import annotations

from linkwright.synthesis.design import Design
from linkwright.synthesis.linkage import Linkage
from linkwright.synthesis.motion import Motion
from linkwright.synthesis.render import poses_svg


def preview_svg(design: Design, linkage: Linkage, motion: Motion) -> str:
    """Over the fixed bodies, regions, dashed input poses and joint traces, the mechanism
    at each pose angle (later poses darker)."""
    return poses_svg(design, linkage, motion)
