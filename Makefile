PY ?= python
PIP_INSTALL = $(PY) -m pip install -q -c constraints.txt

.PHONY: install demo test lint format bench

install:
	$(PIP_INSTALL) -e ".[rl,plot,fast]"

# Main job: install and run the demo (later: the benchmark).
demo:
	$(PIP_INSTALL) -e ".[rl,plot,fast]"
	$(PY) -m owmr_gym.cli demo

# Whole test suite on a fresh machine: install everything the tests need, then run them.
test:
	$(PIP_INSTALL) -e ".[dev,rl,plot,fast,zoo]"
	$(PY) -m pytest -q

lint:
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format:
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

bench:
	$(PY) benchmarks/bench_plant.py
