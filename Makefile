PY ?= python
PIP_INSTALL = $(PY) -m pip install -q -c constraints.txt

.PHONY: install run demo reproduce test lint format bench

install:
	$(PIP_INSTALL) -e ".[rl,plot,fast]"

# Main job: install, then benchmark the reference controllers, the null-space sweep and
# the pretrained agents on both tasks (3 evaluation episodes each; tables and plots
# written to ./benchmark). About a minute on two cores.
run: install
	$(PY) -m agents.cli compare --task both --seeds 3 --out benchmark

# The plant alone: the paper's regulation start under PD+, with the energy check.
demo: install
	$(PY) -m agents.cli demo

# The paper's Section V simulations (figures, table) into ./reproduction.
reproduce: install
	$(PY) -m agents.cli reproduce --out reproduction

# Whole test suite on a fresh machine: install everything the tests need, then run them.
# The plant tests run a second time on the numpy reference path (the default is numba).
# Two pytest-xdist workers, each taking whole test files (the kernels cache on disk, so a
# kernel one worker compiled the other loads).
test:
	$(PIP_INSTALL) -e ".[dev,rl,plot,fast,zoo,distributed]"
	lint-imports
	$(PY) -m pytest -q -n 2 --dist loadfile
	OWMR_BACKEND=numpy $(PY) -m pytest -q -n 2 --dist loadfile tests/test_dynamics.py tests/test_integrate.py \
		tests/test_simulate.py tests/test_env_physics.py tests/test_row_params.py

lint:
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	lint-imports

format:
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

bench: install
	$(PY) benchmarks/bench_plant.py
