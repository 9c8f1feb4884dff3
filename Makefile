# Two commands do everything (README): `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# What `make run` installs: the service, the live view and `cmpdb reproduce`'s figures; no
# test tools (pyproject's extras). `make test` installs `dev`: all of those and the tools.
RUN_EXTRAS := server,viewer,reports
# One stamp per install: `make run` after `make test` installs nothing more (dev has the run
# extras, so its rule touches both), `make test` after `make run` adds the dev tools.
RUN_STAMP := $(VENV)/.installed-run
STAMP := $(VENV)/.installed-dev
# Pinned versions of every dependency (`make lock` regenerates it); docker/Dockerfile uses it too.
LOCK := constraints.txt
MENAGERIE_ROOT ?= $(abspath ../shared/menagerie)
export MENAGERIE_ROOT

# pytest-xdist workers: one per core ("auto"); TEST_WORKERS=0 runs the tests in one process.
TEST_WORKERS ?= auto
# Tests marked so (pyproject's markers) stay out of `make test-fast`.
FAST := not slow and not e2e and not browser and not failover
PYTEST := $(PY) -m pytest -n $(TEST_WORKERS) --dist loadscope

.PHONY: run test test-fast lint typecheck pytest bench lock clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

# `python -m server.learning.native` builds the exact engine's compiled loop ahead,
# `python -m server.learning.gpr.native` the GPR fit's likelihood and `python -m
# cmpdb.runtime.native` the robot-side runtime's compiled step (all also build on first use;
# without a C++ compiler each runs numpy, says so, and exits 0).
$(RUN_STAMP): $(PY) pyproject.toml $(LOCK)
	$(PY) -m pip install --quiet --no-warn-script-location -c $(LOCK) -e '.[$(RUN_EXTRAS)]'
	$(PY) -m server.learning.native
	$(PY) -m server.learning.gpr.native
	$(PY) -m cmpdb.runtime.native
	touch $(RUN_STAMP)

$(STAMP): $(PY) pyproject.toml $(LOCK)
	$(PY) -m pip install --quiet --no-warn-script-location -c $(LOCK) -e '.[dev]'
	$(PY) -m server.learning.native
	$(PY) -m server.learning.gpr.native
	$(PY) -m cmpdb.runtime.native
	touch $(STAMP) $(RUN_STAMP)

run: $(RUN_STAMP)
	mkdir -p var
	$(VENV)/bin/cmpdb serve

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: $(STAMP)
	$(PYTEST)

test: lint typecheck pytest

# The quick lane: unit tests on every core, no browser, failover or long simulation.
test-fast: lint $(STAMP)
	$(PYTEST) -m '$(FAST)'

bench: $(STAMP)
	$(PY) -m bench

# After changing pyproject's dependencies or upgrading the venv: pin what the venv now holds.
lock: $(PY)
	$(PY) -m pip install --quiet --no-warn-script-location -e '.[dev]'
	$(PY) -m tests.deploy.lockfile
	touch $(STAMP) $(RUN_STAMP)

clean:
	rm -rf $(VENV) var .pytest_cache .mypy_cache .ruff_cache
