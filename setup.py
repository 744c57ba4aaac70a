"""The wheel's build compiles the synthesis kernels into the package, as a compiled
extension's build would, so that an install starts warm (`linkwright.kernels`).

Everything else about the distribution is in pyproject.toml.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

COMPILED = Path("linkwright", "synthesis", "synth", "_compiled")


class BuildWithKernels(build_py):
    """build_py, then the kernels compiled into the built package (not for an editable
    install, whose kernels compile into the user's cache: the Makefile's set-up)."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False) or os.environ.get("LINKWRIGHT_SKIP_KERNELS"):
            return
        lib = Path(self.build_lib).resolve()
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(lib), *sys.path])}
        command = [sys.executable, "-m", "linkwright.kernels", "--into", str(lib / COMPILED)]
        subprocess.run(command, check=True, env=env, cwd=lib)


class CompiledDistribution(Distribution):
    """The kernels are machine code for this platform and Python: a platform wheel."""

    def has_ext_modules(self) -> bool:
        return True


setup(cmdclass={"build_py": BuildWithKernels}, distclass=CompiledDistribution)
