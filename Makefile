# Each target creates its own virtual environment, so a fresh machine needs only Python 3.10+.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: demo test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[test,render]"
	touch $@

## Run the main job: a scripted rollout on the default scenario, writing its outputs to out/demo.
demo: $(VENV)/.installed
	$(PY) -m undulating_marl.cli demo --out out/demo

## Lint and run the test suite.
test: $(VENV)/.installed
	$(PY) -m ruff check undulating_marl tests benchmarks baselines
	$(PY) -m pytest -q

lint: $(VENV)/.installed
	$(PY) -m ruff check undulating_marl tests benchmarks baselines

## Speed benchmarks (see benchmarks/README.md).
bench: $(VENV)/.installed
	$(PY) benchmarks/bench_core.py
	$(PY) benchmarks/bench_env.py

clean:
	rm -rf $(VENV) out
