# smartweldd: `make run` does the main job on the simulated cell, `make test` runs the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint sim clean venv

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

venv: $(STAMP)

## run: one full weld cycle against the built-in simulated controller
run: $(STAMP)
	$(BIN)/python -m smartweldd.commands.demo_cycle --config config/sim.toml

## test: the whole test suite
test: $(STAMP)
	$(BIN)/python -m pytest

## bench: the accuracy benchmark (docs/accuracy.md) and the timing benchmarks (docs/performance.md)
bench: $(STAMP)
	$(BIN)/python -m smartweldd.cli bench

lint: $(STAMP)
	$(BIN)/ruff check smartweldd tests

clean:
	rm -rf $(VENV) build *.egg-info
