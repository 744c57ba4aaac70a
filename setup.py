"""The wheel's build compiles the synthesis kernels ahead of time into the package's
extension module (`linkwright.kernels`), so that an installed linkwright never compiles
and never starts numba.

Everything else about the distribution is in pyproject.toml.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

KERNELS = Path("linkwright", "synthesis", "synth")


class BuildWithKernels(build_py):
    """build_py, then the kernels' extension built into the built package (not for an
    editable install, whose extension the Makefile's set-up builds in the checkout)."""

    def run(self) -> None:
        editable = getattr(self, "editable_mode", False)
        if not editable:
            # setuptools reuses a checkout's build/lib.* and a wheel takes whatever is
            # there: files of an earlier build whose sources were moved or removed since (a
            # top-level sim/ from before the one import name) would ship beside this
            # build's own. The wheel holds only what this build puts there.
            shutil.rmtree(self.build_lib, ignore_errors=True)
        super().run()
        if editable or os.environ.get("LINKWRIGHT_SKIP_KERNELS"):
            return
        lib = Path(self.build_lib).resolve()
        # An older build's numba cache, in a build folder reused since (0.1.0 before the
        # extension shipped one there): never part of this wheel.
        shutil.rmtree(lib / KERNELS / "_compiled", ignore_errors=True)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(lib), *sys.path])}
        # A checkout whose set-up built the extension from these very sources gives it.
        checkout = Path(__file__).resolve().parent / "synthesis" / "synth"
        command = [sys.executable, "-m", "linkwright.kernels", "--into", str(lib / KERNELS)]
        command += ["--from", str(checkout)]
        subprocess.run(command, check=True, env=env, cwd=lib)


class CompiledDistribution(Distribution):
    """The kernels' extension is machine code for this platform and Python: a platform
    wheel."""

    def has_ext_modules(self) -> bool:
        return True


setup(cmdclass={"build_py": BuildWithKernels}, distclass=CompiledDistribution)
