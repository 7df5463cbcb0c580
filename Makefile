# velkin's two commands, from a fresh clone:
#   make demo   set up, then run the original's Task 3 end to end (velkin demo)
#   make test   set up, then run ruff, mypy strict and the whole test suite
#   make quick  the same with only the network-free tests, while working
# Set-up is a virtual environment in .venv with velkin installed in editable mode.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
# setuptools' notices (the strict editable install's banner) are UserWarnings: not ours to act on.
QUIET  := PYTHONWARNINGS=ignore::UserWarning
# Python's bytecode cache on, where the environment turns it off (PYTHONDONTWRITEBYTECODE=1):
# without it every process the suite starts compiles velkin's modules anew, and each collection
# rewrites every test module's asserts anew (a collection 4.2-5.3 s against 2.9 s cached, here).
CACHED := PYTHONDONTWRITEBYTECODE=

.PHONY: demo test quick setup lint types pytest schemas foxglove-schemas bench clean

# The package's files, one a line: a strict editable install links those it packages into build/.
PACKAGED := find services schemas sim -type f -not -path '*/__pycache__/*' | LC_ALL=C sort

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip setuptools wheel
	$(QUIET) $(BIN)/python -m pip install --quiet -e '.[dev,foxglove,ros2]' --config-settings editable_mode=strict
	$(PACKAGED) > $(VENV)/.linked
	touch $@

# A strict editable install links each file into build/: a file added or removed since the last
# link, or build/ gone, is relinked (1-6 s); an edit is not (the links point at the files).
setup: $(VENV)/.installed
	@$(PACKAGED) > $(VENV)/.packaged
	@{ cmp -s $(VENV)/.packaged $(VENV)/.linked && ls -d build/__editable__.velkin-*/velkin >/dev/null 2>&1; } || { \
		echo "relinking the editable install (files added or removed, or build/ gone)"; \
		$(QUIET) $(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e . --config-settings editable_mode=strict \
		&& mv $(VENV)/.packaged $(VENV)/.linked; }

demo: setup
	$(BIN)/velkin demo

test: setup lint types pytest

# While working: lint, types and the network-free tests (no real processes, nothing slow).
quick: setup lint types
	$(CACHED) $(BIN)/python -m pytest -n 2 $(GROUPED) -m 'not slow and not stack' --durations=10

lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

types:
	$(BIN)/mypy -p velkin
	$(BIN)/mypy tests benchmarks

# Two at a time by default, under pytest-xdist (a module's tests, and the readers of one shared
# run, on one worker; the slow groups first), then alone what measures rates or times in wall
# time (marked serial). JOBS=1 runs everything one at a time (docs/architecture.md: how long).
JOBS ?= 2
# How xdist hands out the tests: the groups tests/conftest.py makes, in the order it sorts them.
GROUPED := --dist loadgroup --no-loadscope-reorder
pytest:
ifeq ($(JOBS),1)
	$(CACHED) $(BIN)/python -m pytest --durations=15
else
	$(CACHED) $(BIN)/python -m pytest -n $(JOBS) $(GROUPED) -m 'not serial' --durations=15
	$(CACHED) $(BIN)/python -m pytest -m serial --durations=5
endif

schemas: setup
	$(BIN)/python -m velkin.schemas.generate

# Foxglove's published JSON Schemas (schemas/foxglove/__init__.py says which), from npm.
FOXGLOVE_SCHEMAS ?= 2.1.0
foxglove-schemas:
	cd $$(mktemp -d) && npm pack --silent @foxglove/schemas@$(FOXGLOVE_SCHEMAS) >/dev/null && \
	tar xzf foxglove-schemas-$(FOXGLOVE_SCHEMAS).tgz && \
	for name in FrameTransforms SceneUpdate; do node -e \
	  "process.stdout.write(JSON.stringify(require('./package/dist/jsonschema/index.js')['$$name'], null, 2) + '\\n')" \
	  > $(CURDIR)/schemas/foxglove/$$name.json; done

bench: setup
	$(BIN)/python benchmarks/kinematics_service.py
	$(BIN)/python benchmarks/control_loop.py

clean:
	rm -rf $(VENV) build *.egg-info .mypy_cache .ruff_cache .pytest_cache .hypothesis
