# The two commands of the README: `make demo` and `make test`. Each creates
# .venv and installs the project into it on first use, and installs the Debian
# packages it needs when missing (.ci/system-deps: EGL for MuJoCo's offscreen
# rendering, Chromium for the report test, PrusaSlicer for the slicing test).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test check lint types unit fuzz bench clean kernels

# MuJoCo renders on the CPU through EGL; no display is needed.
export MUJOCO_GL := egl

$(STAMP): pyproject.toml setup.py
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

# The set-up builds the synthesis kernels ahead of time, as a wheel's build does
# (linkwright.kernels), into the checkout (synthesis/synth/_kernels*); then numba's cache
# (~/.cache/linkwright/), which the in-process tests run. Once per version of their
# sources: a no-op when they are built.
# Then the checkout's bytecode, as an install compiles it: where PYTHONDONTWRITEBYTECODE is
# set, a command would otherwise compile linkwright's modules from source every time (0.3 s
# of a synth). compileall skips linked folders, so each package's own folder is named.
kernels: $(STAMP)
	.ci/system-deps cc
	$(BIN)/python -m linkwright.kernels
	$(BIN)/python -m linkwright.kernels --jit-only
	$(BIN)/python -m compileall -q linkwright synthesis sim fabrication rig

demo: kernels
	.ci/system-deps egl
	$(BIN)/linkwright demo

# Lint and types on one core while the kernels compile (single-threaded) on the other.
test: $(STAMP)
	$(MAKE) --no-print-directory -j2 check kernels
	$(MAKE) --no-print-directory unit

check: lint types

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types: $(STAMP)
	$(BIN)/mypy

# Both cores: the suite in two worker processes (pytest-xdist; a test file's tests stay in
# one worker, so its module fixtures are made once), then the tests marked `alone`, which
# need the machine to themselves, one at a time. Each names its slowest tests, for the
# suite's time budget.
unit: kernels
	.ci/system-deps egl chromium slicer
	$(BIN)/pytest -q -n 2 --dist loadfile -m "not alone" --durations 15
	$(BIN)/pytest -q -m alone --durations 5 || [ $$? -eq 5 ]  # 5: no test is marked alone

# The fuzzing suite's long profile (tests/fuzz/conftest.py); `unit` runs its short one.
fuzz: kernels
	.ci/system-deps egl
	LINKWRIGHT_FUZZ=long $(BIN)/pytest -q tests/fuzz

bench: $(STAMP)
	$(BIN)/python benchmarks/kinematics.py

clean:
	rm -rf $(VENV) linkwright-demo
