"""verify's stage folder: what it writes into OUT (`write_verification`), whole or not at
all, beside what is there."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from linkwright.sim.model import save_model
from linkwright.sim.verify import Verification
from linkwright.synthesis.fileio import write_json_atomic, write_stage

# The files verify owns in its folder (`write_verification`).
VERIFY_FILES = (
    "model.xml",
    "meshes",
    "torque.png",
    "clearance.png",
    "animation.gif",
    "verify.json",
)


def write_verification(
    result: Verification,
    out: Path,
    render: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Write OUT/model.xml (+ meshes), torque.png, clearance.png, animation.gif (``render``)
    and verify.json for ``result``, all or none (`synthesis.fileio.write_stage`: the
    folder's other files stay, and an earlier run's animation goes when this one has
    none); returns the record written to verify.json."""
    record = result.to_json()

    def write(folder: Path) -> None:
        save_model(result.built, folder)
        # Plots and the animation import matplotlib and OpenGL: only when they are wanted.
        from linkwright.sim.plots import plot_clearance, plot_torque

        plot_torque(result, folder / "torque.png")
        plot_clearance(result, folder / "clearance.png")
        record["files"] = {
            "model": "model.xml",
            "torque_plot": "torque.png",
            "clearance_plot": "clearance.png",
            "animation": None,
        }
        if render:
            from linkwright.sim.render import RenderError, render_animation

            if progress is not None:
                progress("verify: rendering")
            try:
                render_animation(result, folder / "animation.gif")
                record["files"]["animation"] = "animation.gif"
            except RenderError as exc:
                print(f"linkwright verify: no animation: {exc}", file=sys.stderr)
        write_json_atomic(record, folder / "verify.json")

    write_stage(out, VERIFY_FILES, write)
    return record
