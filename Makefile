# Each target creates its own virtual environment, so a fresh machine needs only Python 3.10+.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python

.PHONY: demo test test-slow lint docs bench benchmark benchmark-quick fidelity reproduce train clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first, pinned: a bare torch (or SB3 before torch) pulls a multi-GB CUDA build
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,render,training,docs]"
	touch $@

## Run the main job: the baseline evaluation on the default scenario (quick seed set), into out/demo.
demo: $(VENV)/.installed
	$(PY) -m undulating_marl.tools.cli evaluate --out out/demo --overwrite

# A second environment with Ray RLlib 2.60, which pins gymnasium 1.2.2, and BenchMARL 1.5.2, which pins
# torchrl<0.12: the suite runs there too, with the RLlib and BenchMARL tests that the first one skips; all
# but tests/core, whose modules use numpy and numba only (the same versions in both environments), and of
# the docs pages only those that need the extras (the others ran in the first environment).
RLLIB_VENV ?= .venv-rllib
$(RLLIB_VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(RLLIB_VENV)
	$(RLLIB_VENV)/bin/python -m pip install -q --upgrade pip
	$(RLLIB_VENV)/bin/python -m pip install -q torch==2.13.0
	$(RLLIB_VENV)/bin/python -m pip install -q -e ".[test,render,training,rllib,benchmarl]"
	touch $@

## Lint, build the docs (warnings fail) and run the test suite (latest dependencies, then the RLlib / BenchMARL environment).
test: $(VENV)/.installed $(RLLIB_VENV)/.installed
	$(PY) -m ruff check undulating_marl tests benchmarks baselines docs
	$(MAKE) docs
	$(PY) -m pytest -q
	UNDULATING_MARL_REQUIRING_PAGES_ONLY=1 $(RLLIB_VENV)/bin/python -m pytest -q -p no:cacheprovider --ignore=tests/core

## The README's and the docs' expensive blocks too (make demo, full-size training, the paper's experiment): minutes.
test-slow: $(VENV)/.installed
	UNDULATING_MARL_SLOW_TESTS=1 $(PY) -m pytest -q tests/test_readme.py tests/docs/test_pages.py

lint: $(VENV)/.installed
	$(PY) -m ruff check undulating_marl tests benchmarks baselines docs

## The docs site into docs/_build/html (open index.html; works offline). A warning or a broken reference fails it.
docs: $(VENV)/.installed
	MPLBACKEND=Agg $(PY) -m sphinx -W --keep-going -n -q -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

## Speed benchmarks against peers (see benchmarks/README.md); writes benchmarks/RESULTS.md.
bench: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[benchmarks]"
	$(PY) benchmarks/bench_core.py
	$(PY) benchmarks/bench_suite.py
	$(PY) benchmarks/bench_torchrl.py

## The task suite's baselines under the full protocol (baselines/benchmark.py: IPPO and MAPPO with train_fast.py, 30 M robot-steps x 5 seeds per task, 20 evaluations of 40 episodes, the absolute metric) into benchmarks/BASELINES.md: about 9 h on 2 cores. BENCHMARK_ARGS=--reuse goes on where a stopped one left off.
BENCHMARK_ARGS ?=
benchmark: $(VENV)/.installed
	$(PY) baselines/benchmark.py --fields 40 --learned all --overwrite $(BENCHMARK_ARGS)

## The same pipeline at the quick protocol (3 M robot-steps x 3 seeds, 10 evaluations of 20 episodes) into out/benchmark_quick/, to check it: about an hour.
benchmark-quick: $(VENV)/.installed
	$(PY) baselines/benchmark.py --quick --fields 40 --learned all --overwrite $(BENCHMARK_ARGS)

## The kinematic robot against the same robot in MuJoCo (benchmarks/fidelity_mujoco.py) into benchmarks/results/fidelity.md.
fidelity: $(VENV)/.installed
	$(PY) -m pip install -q -e ".[fidelity]"
	MPLBACKEND=Agg $(PY) benchmarks/fidelity_mujoco.py

## The paper's Section 4 experiment (baselines/reproduce_paper.py) into out/paper.
reproduce: $(VENV)/.installed
	$(PY) baselines/reproduce_paper.py --out out/paper --overwrite

## Train the PPO baseline with its defaults into runs/ppo.
train: $(VENV)/.installed
	$(PY) baselines/train_ppo.py --out runs/ppo

clean:
	rm -rf $(VENV) $(RLLIB_VENV) out docs/_build docs/_generated
