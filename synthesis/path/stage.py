"""The folder ``linkwright path`` writes: fourbar.json, its plot and, where the four-bar
makes one, a linkage.json with a design.json whose coupler body rides E."""

from __future__ import annotations

import io
import time
from pathlib import Path

from linkwright.synthesis.errors import LinkwrightError
from linkwright.synthesis.fileio import write_bytes_atomic, write_json_atomic, write_stage
from linkwright.synthesis.linkage import save_linkage
from linkwright.synthesis.path.curve import Curve
from linkwright.synthesis.path.fourbar import save_fourbar
from linkwright.synthesis.path.plot import fourbar_png, pyplot
from linkwright.synthesis.path.portfolio import PathResult

# The files path owns in its folder.
PATH_FILES = ("fourbar.json", "fourbar.png", "linkage.json", "design.json")
# The time kept after the search for writing the folder and ending the process [s]: at least
# WRITE_MIN_S, and WRITE_PROBES times what a small plot took just before the search (on a
# loaded machine both slow alike; the folder's plot took 1.7 times the small one at load 5
# on 2 cores, 0.32 s against 0.18 s).
WRITE_MIN_S = 0.3
WRITE_PROBES = 2.5


def synthesis_deadline(started: float, time_limit_s: float) -> float:
    """When (time.monotonic) synthesis must end for a run begun at ``started`` (a command's
    start, a batch job's) to have written its folder within ``time_limit_s`` [s] of it.

    Loads matplotlib first (half a second, counted before the search rather than after it)
    and times a small plot, to keep the time writing will take on this machine now."""
    plt = pyplot()
    t0 = time.monotonic()
    fig, ax = plt.subplots(figsize=(6, 6), dpi=110)
    ax.plot([0.0, 1.0], [0.0, 1.0], label="probe")
    ax.legend()
    fig.savefig(io.BytesIO(), format="png", bbox_inches="tight")
    plt.close(fig)
    probe_s = time.monotonic() - t0
    return started + time_limit_s - max(WRITE_MIN_S, WRITE_PROBES * probe_s)


def write_path(curve: Curve, result: PathResult, out: Path) -> tuple[list[str], str]:
    """Write ``result`` into ``out``, all or none; the folder's other files stay.

    Returns the paths written and a note ("" or why there is no linkage.json).
    """
    fb = result.fourbar
    samples = result.samples[min(result.samples)]
    written = [str(out / "fourbar.json"), str(out / "fourbar.png")]
    note = ""

    def write(folder: Path) -> None:
        nonlocal note
        save_fourbar(fb, folder / "fourbar.json")
        write_bytes_atomic(
            fourbar_png(curve.points, fb, samples, curve.task), folder / "fourbar.png"
        )
        try:
            linkage = fb.to_linkage()
        except LinkwrightError as exc:
            # A curve drawn a few mm wide gives links under the linkage model's 1 mm pin
            # spacing; an earlier run's linkage.json and design.json then go too.
            note = f"no linkage.json: {exc}"
            return
        save_linkage(linkage, folder / "linkage.json")
        write_json_atomic(fb.design_json(curve.name), folder / "design.json")
        written.extend([str(out / "linkage.json"), str(out / "design.json")])

    write_stage(out, PATH_FILES, write)
    return written, note
