"""What a batch's Dask workers do once, as each joins: import what its jobs will.

A job's time limit counts from the job's start in its worker (`linkwright.batch.run_job`).
A worker that imported nothing yet would pay, inside the first job of each kind it runs,
for the modules that job's command imports: numpy's and scipy's optimizers, matplotlib for
the path's plot, the synthesis stages. At load 7 on 2 cores, with two workers importing at
once, that took 3-4 s of a 5 s limit, and the job ended 4-9 s past it. A worker plugin
imports them as the worker joins the batch (on the worker's thread pool, so that its event
loop keeps answering the scheduler), before any job is given to it: a worker of the user's
own cluster (`--scheduler`) that joins later is warmed too.

This module imports `distributed`; `linkwright.batch`, which the command line imports for
its ``--help``, does not.
"""

from __future__ import annotations

import asyncio
import importlib
import io
from collections.abc import Iterable
from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

# The modules each kind of job imports (its runner's, and those they import on first use:
# svgpathtools reads a curve drawn as SVG, the preview writes synth's SVG).
JOB_MODULES: dict[str, tuple[str, ...]] = {
    "path": (
        "linkwright.synthesis.path.cli",
        "linkwright.synthesis.path.curve",
        "linkwright.synthesis.path.portfolio",
        "linkwright.synthesis.path.stage",
        "svgpathtools",
    ),
    "synth": (
        "linkwright.synthesis.design",
        "linkwright.synthesis.stage",
        "linkwright.synthesis.synth.preview",
        "linkwright.synthesis.synth.run",
    ),
}


def import_for(kinds: Iterable[str]) -> None:
    """Import what jobs of ``kinds`` import."""
    for kind in sorted(set(kinds)):
        for name in JOB_MODULES[kind]:
            importlib.import_module(name)
        if kind == "path":
            # matplotlib, and what its first PNG loads (the Agg canvas, Pillow's plugins).
            from linkwright.synthesis.path.plot import pyplot

            plt = pyplot()
            figure = plt.figure(figsize=(1, 1))
            figure.savefig(io.BytesIO(), format="png")
            plt.close(figure)


class WarmWorkers(WorkerPlugin):
    """Imports what the batch's jobs will, on every worker of the cluster, as it joins."""

    name = "linkwright-warm-workers"

    def __init__(self, kinds: Iterable[str]) -> None:
        unknown = set(kinds) - set(JOB_MODULES)
        if unknown:
            raise ValueError(f"no such kind of job: {', '.join(sorted(unknown))}")
        self.kinds = tuple(sorted(set(kinds)))

    async def setup(self, worker: Any) -> None:
        await asyncio.get_running_loop().run_in_executor(None, import_for, self.kinds)
