# Two entry points: `make demo` and `make test`. Both create .venv on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-all bench clean-venv

$(STAMP): setup.py constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade "pip>=24" wheel setuptools
	# torch first and alone: this exact version resolves to the local CPU build (see README).
	$(BIN)/pip install -q -c constraints.txt torch==2.13.0
	$(BIN)/pip install -q -c constraints.txt -e ".[dev]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/crosshand demo --out runs/demo

# Default tier: unit, parity and smoke tests on CPU (slow/gpu/hardware excluded by pytest.ini).
# Kernels compiled without Taichi's advanced optimisation: the tier compiles dozens of solver
# variants on a cold cache and steps each briefly (cold compile ~0.3x, bench/compile.py).
# Two pytest-xdist workers: run one after the other, the tests keep about one of two cores busy
# (mostly single-threaded kernel compiles); tests/conftest.py keeps the modules that build one
# solver model on one worker. Without pytest-xdist installed the tier runs in one process.
TEST_WORKERS ?= -n 2 --dist loadfile
test: $(STAMP)
	CROSSHAND_TI_FAST_COMPILE=1 $(BIN)/python -m pytest -q $$($(BIN)/python -c "import xdist" 2>/dev/null && echo "$(TEST_WORKERS)")

# Everything that can run here, slow physics validations included, kernels compiled as in production.
test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m "not hardware"

bench: $(STAMP)
	$(BIN)/python bench/mpm.py

clean-venv:
	rm -rf $(VENV)
