"""The compiled rigidity fit against the same code run by Python (issue 11).

The fit's kernels take every scratch array from one buffer sized by
`synthesis.synth.fit.candidate_work_size`, and a compiled kernel does not check bounds:
a buffer too small would be written past silently. Run with ``NUMBA_DISABLE_JIT=1``, the
same code slices numpy arrays instead, and a slice past the end makes a reshape fail. So
a child process fits a few sampled candidates of every mechanism type (K = 1 to 3, three
and four poses, chain, series and slider-crank) uncompiled, and its joints and costs must
match the compiled fit's here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from linkwright.synthesis.design import load_design
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.run import families_for
from linkwright.synthesis.synth.sampling import sample_candidates

EXAMPLES = Path(__file__).parents[2] / "examples"
# One K = 1 chain with four poses and a slider-crank (sofa-bed: both types), K = 2 and K = 3
# chains and series (wall-bed, power-shovel).
DESIGNS = ("garbage-truck", "sofa-bed", "wall-bed", "power-shovel")
N = 6

_CHILD = """
import json, sys
import numpy as np
from linkwright.synthesis.design import load_design
from linkwright.synthesis.synth.problem import make_problem
from linkwright.synthesis.synth.run import families_for
from linkwright.synthesis.synth.sampling import sample_candidates

out = {}
n = int(sys.argv[1])
for path in sys.argv[2:]:
    design = load_design(path)
    problem = make_problem(design)
    checks = problem.checks(design.search, design.weights)
    for family in families_for(design):
        rng = np.random.default_rng(7)
        cand, cost, _ = sample_candidates(problem, family, rng, n, 0.25, 1, checks)
        out[path + ":" + family.topology] = {
            "xy": cand.xy.tolist(), "cost": cost.tolist(), "targets": cand.targets.tolist()
        }
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def uncompiled() -> dict[str, dict[str, list[float]]]:
    paths = [str(EXAMPLES / name / "design.json") for name in DESIGNS]
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(N), *paths],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        cwd=Path(__file__).parents[2],
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict[str, dict[str, list[float]]] = json.loads(done.stdout.splitlines()[-1])
    return result


@pytest.mark.parametrize("name", DESIGNS)
def test_compiled_fit_matches_the_uncompiled_one(
    name: str, uncompiled: dict[str, dict[str, list[float]]]
) -> None:
    path = str(EXAMPLES / name / "design.json")
    design = load_design(path)
    problem = make_problem(design)
    checks = problem.checks(design.search, design.weights)
    families = families_for(design)
    assert families
    for family in families:
        rng = np.random.default_rng(7)
        cand, cost, _ = sample_candidates(problem, family, rng, N, 0.25, 1, checks)
        want = uncompiled[f"{path}:{family.topology}"]
        # The same operations in the same order; only libm's last bits may differ, and the
        # fit's few iterations carry them little further.
        np.testing.assert_allclose(cand.xy, np.array(want["xy"]), atol=1e-6, equal_nan=True)
        np.testing.assert_allclose(
            cand.targets, np.array(want["targets"]), atol=1e-6, equal_nan=True
        )
        np.testing.assert_allclose(cost, np.array(want["cost"]), rtol=1e-5, atol=1e-12)
