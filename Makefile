# The two commands a new user needs: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-fast install lint clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet -e ".[dev,rl]"
	touch $(STAMP)

install: $(STAMP)

# The main job end to end on embedded defaults (a rerun replaces the quickstart's earlier outputs:
# --overwrite removes only the files dreach wrote in results/quickstart).
run: $(STAMP)
	$(BIN)/dreach run experiments/quickstart.yaml --overwrite

# The linter, then the whole test suite (pytest's exit 5, "no tests collected", counts as a failure)
# on every core (pytest-xdist; TEST_WORKERS=1 for one process). A file's tests stay in one worker,
# so a module's fixtures are built once; the 25 slowest tests are listed at the end.
TEST_WORKERS ?= auto
test: $(STAMP)
	$(BIN)/ruff check dreach tests
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=25

# The lane to run while editing: the linter, then every test but the slow ones (resume by killed
# subprocesses, the Dask cluster, NEST, the renderer, the property tests; tests/conftest.py names
# them). `make test` above is the whole suite, what CI runs.
test-fast: $(STAMP)
	$(BIN)/ruff check dreach tests
	$(BIN)/python -m pytest -q -m "not slow" -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(BIN)/ruff check dreach tests

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
