"""Bounds of a synthesis search, and the defaults the command line shows.

Plain numbers and nothing imported, so that building the command line's parser (and
``--help``) costs no numpy, shapely or numba; `design` and `design_xml` re-export them.
"""

from __future__ import annotations

# Upper bounds, so that one number cannot ask for unbounded work or memory: each far beyond
# any design (the paper's settings are 100,000 samples, 100 particles, 20 iterations, 1 deg
# steps) and within what this machine kind can run (docs/limits.md).
MAX_SAMPLES = 10_000_000
MAX_PARTICLES = 100_000
MAX_ITERATIONS = 10_000
MIN_STEP_DEG = 0.01
MAX_STEP_DEG = 45.0
MAX_SEED = 2**63 - 1
MAX_WEIGHT = 1e6
MAX_SIGMA = 10.0

# The original tool's scene units are unitless; at 10 mm a unit its objects are
# desk-prototype size (`design_xml`, ``linkwright import --mm-per-unit``).
DEFAULT_MM_PER_UNIT = 10.0
