# smartweldd: `make run` does the main job on the simulated cell, `make test` runs the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint sim clean venv hmi hmi-screens browser

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@# the bytecode now, as pip does for a regular install: an editable install leaves it to the first import,
	@# which never writes it where PYTHONDONTWRITEBYTECODE is set or the tree is read-only to the service
	$(BIN)/python -m compileall -q smartweldd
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

## hmi: the browser HMI for a running daemon of config/sim.toml (open the address it prints)
hmi: $(STAMP)
	$(BIN)/python -m smartweldd hmi --config config/sim.toml

## hmi-screens: regenerate the screenshots and the latency figure in docs/hmi.md (needs Chromium)
hmi-screens: $(STAMP) browser
	$(BIN)/python -m smartweldd.hmi.screens --out docs/hmi

## browser: the system Chromium and chromedriver the HMI tests drive (Debian packages; as root)
browser:
	@if [ ! -x /usr/bin/chromium ] || [ ! -x /usr/bin/chromedriver ]; then \
	  apt-get update && apt-get install -y chromium chromium-driver; fi

## lint: ruff, then mypy (with the pydantic plugin; zero errors is the bar)
lint: $(STAMP)
	$(BIN)/ruff check smartweldd tests
	$(BIN)/mypy smartweldd

clean:
	rm -rf $(VENV) build *.egg-info
