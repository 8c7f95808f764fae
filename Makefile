# hsv_rom_sim: `make setup` (virtual environment), `make test` (ruff, mypy, then the suite), `make demo`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: setup test test-all demo bench lint clean

# the package's bytecode, as a regular (non-editable) install writes it: an environment with
# PYTHONDONTWRITEBYTECODE set would otherwise compile every module from source in every process
# (sim_node's start-up: ~0.25 s on a 2-core host); stale files are told by the sources' times.
# Then the stepping process's kernels built ahead of time (sim/aot_build.py, once per version and
# CPU, ~30 s; needs a C compiler): sim_node's stepper then starts without loading numba (~1.5 s)
setup: $(STAMP)
	$(PY) -m compileall -q hsv_rom_sim
	$(PY) -m hsv_rom_sim.sim.aot_build --if-missing || echo "(sim_node's stepper will start on numba's JIT)"

$(STAMP): setup.py setup.cfg package.xml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade "pip>=23" "setuptools>=64" wheel
	$(PY) -m pip install -q -e '.[ros,test,fast]'
	touch $(STAMP)

# ruff over the whole tree and mypy over the package (pyproject.toml configures both): any finding fails
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the suite in two phases (test/conftest.py's `serial` marker): the tests that start no node and time
# nothing on TEST_WORKERS pytest-xdist workers, then the `serial` ones (nodes, bags, real time) alone;
# a phase that fails (or collects no test: pytest's exit 5) stops make with an error
TEST_WORKERS ?= 2
test: setup lint
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m "not slow and not serial" test
	$(PY) -m pytest -q -m "serial and not slow" test

test-all: setup lint
	$(PY) -m pytest -q -n $(TEST_WORKERS) -m "not serial" test
	$(PY) -m pytest -q -m "serial" test

demo: setup
	$(PY) -m hsv_rom_sim.demo

# every benchmark's figures, JSON in out_<name>.json (long: the node and soak runs take minutes)
bench: setup
	for b in sampling plant rom monte_carlo node; do $(PY) benchmarks/$$b.py --json out_$$b.json || exit 1; done
	$(PY) benchmarks/paper.py --quick --out out_paper --json out_paper.json

clean:
	rm -rf build install log .pytest_cache .mypy_cache .ruff_cache
