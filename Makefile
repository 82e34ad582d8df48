# Everything a fresh machine needs: python3 (with venv) and make.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# the package and what a mission needs; then what the tests add (pytest, ruff, ray)
STAMP := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-dev

.PHONY: setup demo test lint warmup clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	touch $(STAMP)

$(TEST_STAMP): $(STAMP)
	$(BIN)/pip install -q -e '.[dev]'
	touch $(TEST_STAMP)

setup: $(STAMP)

# compile the numba kernels into the user cache folder (two processes; a few seconds when cached)
warmup: $(STAMP)
	$(BIN)/opal warmup

demo: warmup
	$(BIN)/opal explore --scene office-small --method opal-nfp@10 --start 0 --seed 0 --out runs/demo

test: $(TEST_STAMP) warmup
	$(BIN)/python -m pytest

lint: $(TEST_STAMP)
	$(BIN)/ruff check src tests benchmarks

clean:
	rm -rf $(VENV) runs build *.egg-info src/*.egg-info
