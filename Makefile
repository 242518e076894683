# Each target creates its own virtual environment, so a fresh machine needs only Python 3.10+.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: demo test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first, pinned: a bare torch (or SB3 before torch) pulls a multi-GB CUDA build
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,render,training]"
	touch $@

## Run the main job: the baseline evaluation on the default scenario (quick seed set), into out/demo.
demo: $(VENV)/.installed
	$(PY) -m undulating_marl.cli evaluate --out out/demo --overwrite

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
