"""A pytest plugin, loaded before any conftest (pyproject's ``-p tests.kernel_mode``): the
test processes run the synthesis kernels through numba.

The in-process tests call inner kernels directly (cross-checks against the reference
kinematics, finite differences against the fit's Jacobian), which only numba's decorators
expose; the extension compiled ahead of time exports the entry points alone. So this
process, and each pytest-xdist worker, reads ``LINKWRIGHT_KERNELS=jit`` once, when
`linkwright.synthesis.synth.jit` is first imported, from the numba cache the set-up
completed (`make kernels`). The variable is then taken back: the commands the tests run as
processes use the extension, as an installed linkwright does, and
tests/synthesis/test_kernel_extension.py holds the two to the same candidates.
"""

from __future__ import annotations

import importlib
import os

os.environ["LINKWRIGHT_KERNELS"] = "jit"
try:
    importlib.import_module("linkwright.synthesis.synth.jit")
finally:
    del os.environ["LINKWRIGHT_KERNELS"]
