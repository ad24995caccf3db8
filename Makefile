# gpgrasp: `make demo` and `make test` create .venv on first use, from the committed lock.
#
#   make test          ruff + the whole suite (what CI runs)
#   make test-fast     the suite without the tests marked slow (development, under a minute)
#   make test-latest   the whole suite in a throwaway .venv-latest with the newest versions that
#                      pyproject.toml's ranges allow, after a report of what differs from the lock
#   make lock          refresh requirements/lock.txt after a change of pyproject.toml's dependencies
#   make lock-upgrade  move every pin of the lock to the newest version the ranges allow
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
LOCK := requirements/lock.txt
LATEST := .venv-latest
TOOLS := .venv-tools
UV_VERSION := 0.13.15
UV_COMPILE = $(TOOLS)/bin/uv pip compile pyproject.toml requirements/build.in --extra test \
	--universal --python-version 3.11 -o $(LOCK)

.PHONY: demo test test-fast test-latest lint bench lock lock-upgrade clean

# The exact versions of the lock (transitive included), then gpgrasp itself with the lock's
# setuptools (no build isolation: nothing unpinned is downloaded).
$(BIN)/gpgrasp: pyproject.toml $(LOCK)
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q -r $(LOCK)
	$(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	touch $(BIN)/gpgrasp

demo: $(BIN)/gpgrasp
	$(BIN)/gpgrasp demo --out demo-output

test: $(BIN)/gpgrasp
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/python -m pytest

test-fast: $(BIN)/gpgrasp
	$(BIN)/python -m pytest -q -m "not slow"

test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip install -q --upgrade pip
	$(LATEST)/bin/python -m pip install -q --upgrade --upgrade-strategy eager -e ".[test]" -r requirements/build.in
	$(LATEST)/bin/python tools/lock_diff.py $(LOCK) | tee $(LATEST)/lock-diff.txt
	$(LATEST)/bin/python -m pytest -q
	@echo "test-latest passed with:"; cat $(LATEST)/lock-diff.txt

lint: $(BIN)/gpgrasp
	$(BIN)/ruff check src tests benchmarks examples tools

bench: $(BIN)/gpgrasp
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

$(TOOLS)/bin/uv:
	test -d $(TOOLS) || $(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/python -m pip install -q uv==$(UV_VERSION)

lock: $(TOOLS)/bin/uv
	$(UV_COMPILE)

lock-upgrade: $(TOOLS)/bin/uv
	$(UV_COMPILE) --upgrade

clean:
	rm -rf demo-output build dist src/*.egg-info .pytest_cache $(LATEST)
