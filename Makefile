# Everything a fresh machine needs: python3 (with venv) and make.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/pip install -q
# the package and what a mission needs (demo); the package with what the tests add (pytest,
# ruff, import-linter, Ray, rerun, the model clients), in one pass
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-dev

.PHONY: setup demo test lint warmup dist clean

$(VENV)/bin/python:
	$(PY) -m venv $(VENV)
	$(PIP) --upgrade pip

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PIP) -e .
	touch $(STAMP)

$(TEST_STAMP): pyproject.toml | $(VENV)/bin/python
	$(PIP) -e '.[dev]'
	touch $(STAMP) $(TEST_STAMP)

setup: $(STAMP)

# compile the numba kernels into the user cache folder (two processes; a few seconds when cached)
warmup: $(STAMP)
	$(BIN)/opal warmup

demo: warmup
	$(BIN)/opal explore --scene office-small --method opal-nfp@10 --start 0 --seed 0 --out runs/demo

# the floors of docs/architecture.md first (import-linter, pyproject.toml [tool.importlinter]):
# an import that points up fails before any test runs
test: $(TEST_STAMP)
	$(BIN)/lint-imports
	$(BIN)/opal warmup
	$(BIN)/python -m pytest

lint: $(TEST_STAMP)
	$(BIN)/ruff check src tests benchmarks

# the sdist and the wheel in dist/ (python -m build; the wheel carries the package data: the
# experiments' YAML files)
dist: $(TEST_STAMP)
	rm -rf dist
	$(BIN)/python -m build --outdir dist .

clean:
	rm -rf $(VENV) runs build dist *.egg-info src/*.egg-info
