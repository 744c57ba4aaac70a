# The two commands of the README: `make demo` and `make test`. Each creates
# .venv and installs the project into it on first use, and installs the Debian
# packages it needs when missing (.ci/system-deps: EGL for MuJoCo's offscreen
# rendering, Chromium for the report test, PrusaSlicer for the slicing test).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
BUILT := $(VENV)/.build-requires

.PHONY: demo test check lint types unit early fuzz bench clean kernels system-deps

# MuJoCo renders on the CPU through EGL; no display is needed.
export MUJOCO_GL := egl

# The set-up in two steps, so that the kernels' build (one core, the longest step) starts
# early. First the venv with what the build imports (pyproject's build-system requires:
# numba and what linkwright.synthesis.synth imports), and a setuptools that builds the
# editable install without an isolated build environment of its own (which would install
# numba, scipy and the rest a second time). The venv's own pip (the one Python bundles)
# installs them: upgrading it first asked the package index once more, on the set-up's
# critical path. Then everything else, beside the build on the other core. pip compiles
# no bytecode as it installs (one core, about 40 s of CPU); compileall does it afterwards,
# on the core the kernels leave free: where
# PYTHONDONTWRITEBYTECODE is set, every test process would otherwise compile numpy, scipy
# and the rest from source.
BUILD_REQUIRES = $(shell $(PYTHON) -c "import shlex, tomllib; print(' '.join(map(shlex.quote, \
	tomllib.load(open('pyproject.toml', 'rb'))['build-system']['requires'])))")

$(BUILT): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --no-compile $(BUILD_REQUIRES)
	touch $(BUILT)

$(STAMP): pyproject.toml setup.py | $(BUILT)
	$(BIN)/pip install --quiet --no-compile --no-build-isolation -e '.[dev]'
	$(BIN)/python -m compileall -q $(VENV)/lib
	touch $(STAMP)

# The Debian packages of every group at once, beside the venv's set-up (apt-get takes one
# lock: two at a time would fail).
system-deps:
	.ci/system-deps cc egl chromium slicer

# The set-up builds the synthesis kernels ahead of time, as a wheel's build does
# (linkwright.kernels), into the checkout (synthesis/synth/_kernels*), and with them numba's
# cache (~/.cache/linkwright/), which the in-process tests run (the same command completes
# the cache where the extension is built already or no C compiler is there). Once per
# version of their sources: a no-op when they are built. It needs only the build's
# requirements, and runs from the checkout (python -m puts it first on the path), before
# the editable install.
# Then the checkout's bytecode, as an install compiles it: where PYTHONDONTWRITEBYTECODE is
# set, a command would otherwise compile linkwright's modules from source every time (0.3 s
# of a synth). compileall skips linked folders, so each package's own folder is named.
kernels: $(BUILT)
	.ci/system-deps cc
	$(BIN)/python -m linkwright.kernels
	$(BIN)/python -m compileall -q linkwright synthesis sim fabrication rig

demo: kernels $(STAMP)
	.ci/system-deps egl
	$(BIN)/linkwright demo

# The set-up's critical path is the kernels' build, on one core: the Debian packages
# install beside the venv (both wait on the network), then the rest of the install, lint,
# types and the tests that need no kernels (`early`) run on the other core while the
# kernels compile; the rest of the suite after them.
test:
	$(MAKE) --no-print-directory -j2 system-deps $(BUILT)
	$(MAKE) --no-print-directory -j2 check kernels early
	$(call SUITE,$(addprefix --ignore=,$(EARLY)))

check: lint types

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types: $(STAMP)
	$(BIN)/mypy

# Both cores: the suite in two worker processes (pytest-xdist; a test file's tests stay in
# one worker, so its module fixtures are made once), then the tests marked `alone`, which
# need the machine to themselves, one at a time. Each names its slowest tests, for the
# suite's time budget. $(1): more pytest arguments for the parallel part.
define SUITE
	$(BIN)/pytest -q -n 2 --dist loadfile -m "not alone" --durations 15 $(1)
	$(BIN)/pytest -q -m alone --durations 5 $(ALONE) || [ $$? -eq 5 ]  # 5: none is alone
endef

# The test files that mark tests `alone` (`pytest.mark.alone`, as a decorator or in their
# pytestmark), found by the marker's name in their text: the `alone` part collects these
# files only. Collecting the whole suite to select its dozen took about 9 s of one core.
ALONE = $(shell grep -rl --include='test_*.py' 'mark\.alone' tests)

# The tests that call no synthesis kernel, in-process or in a command they run: `make test`
# runs them on the core the kernels' build leaves free, and the parallel part without them.
# Run with an empty numba cache and no extension (2026-12-24: the eleven files after tests/sim
# one by one, tests/sim with each test's new kernels noted, then all of them together), they
# wrote no kernel but in one test: tests/sim/test_sim_verify.py's
# test_fourbar_trajectory_matches_the_kinematics uses two small geom kernels, which it loads
# from the cache the build is filling, or compiles if the build has not yet (0.8 s of the
# test in a fresh clone's CI at load 12). test_signals_at_start.py calls no kernel
# either, but it interrupts a command's start-up, which must be the extension's, as
# installed: it stays with the rest.
EARLY := tests/rig tests/sim tests/fabrication/test_features.py \
	tests/linkwright/test_docs.py tests/linkwright/test_flags.py \
	tests/linkwright/test_studio_jobs.py tests/synthesis/test_design.py \
	tests/synthesis/test_grashof.py tests/synthesis/test_kinematics.py \
	tests/synthesis/test_linkage.py tests/synthesis/test_motion.py \
	tests/synthesis/path/test_drawn_curves.py tests/synthesis/path/test_path_curve.py

early: $(STAMP)
	$(BIN)/pytest -q -m "not alone" --durations 5 $(EARLY)

unit: kernels $(STAMP)
	.ci/system-deps egl chromium slicer
	$(call SUITE)

# The fuzzing suite's long profile (tests/fuzz/conftest.py); `unit` runs its short one.
fuzz: kernels $(STAMP)
	.ci/system-deps egl
	LINKWRIGHT_FUZZ=long $(BIN)/pytest -q tests/fuzz

bench: $(STAMP)
	$(BIN)/python benchmarks/kinematics.py

clean:
	rm -rf $(VENV) linkwright-demo
