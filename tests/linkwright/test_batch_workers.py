"""A batch's workers import what its jobs will before the first job (linkwright.batch_workers)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from linkwright.batch_workers import JOB_MODULES, WarmWorkers

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# In a fresh interpreter: the warm-up, then a path job on a drawn SVG curve and a synth job,
# each with the modules it imported itself.
JOBS_AFTER_WARM_UP = """
import json, sys
from pathlib import Path
from linkwright import batch
from linkwright.batch_workers import import_for

examples, out = Path(sys.argv[1]), sys.argv[2]
import_for(["path", "synth"])
report = {}
for kind, jobs in (
    ("path", batch.path_jobs(examples / "curves", {"coupler": "collinear", "method": "auto",
        "time_limit_s": 1.0, "threshold_q": 5.0, "jobs": 1, "seed": 0})),
    ("synth", batch.synth_jobs(examples / "folding-table", None, [], {"samples": 300, "jobs": 1})),
):
    job = next(j for j in jobs if kind == "synth" or j.source.endswith(".svg"))
    before = set(sys.modules)
    row = batch.run_job(job, out)
    report[kind] = {"status": row["status"], "reason": row["reason"],
                    "imported": sorted(set(sys.modules) - before)}
print(json.dumps(report))
"""


def test_a_job_imports_nothing_its_warmed_worker_has_not(tmp_path: Path) -> None:
    """After the warm-up, a path job (an SVG curve, matplotlib's PNG) and a synth job import
    no module of their own but a text codec: none of their time limit goes to imports."""
    done = subprocess.run(
        [sys.executable, "-c", JOBS_AFTER_WARM_UP, str(EXAMPLES), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    assert set(report) == {"path", "synth"}
    for kind, job in report.items():
        assert job["status"] == "ok", (kind, job["reason"])
        assert [m for m in job["imported"] if not m.startswith("encodings.")] == [], kind


def test_the_warm_up_covers_each_kind_of_job_and_refuses_others() -> None:
    assert set(JOB_MODULES) == {"path", "synth"}
    assert WarmWorkers(["synth", "path", "path"]).kinds == ("path", "synth")
    with pytest.raises(ValueError, match="no such kind of job: design"):
        WarmWorkers(["design"])
