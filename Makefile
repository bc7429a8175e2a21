# probseg: `make test` and `make compare` bootstrap .venv from nothing, then run.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.probseg-installed
# One BLAS/OpenMP thread per process unless the caller says otherwise: two
# shared cores are slower with oversubscribed thread pools.
export OMP_NUM_THREADS ?= 1
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: test compare compare-full lint venv clean

venv: $(STAMP)

# The stamp is written only after every step succeeded, so an interrupted
# install is redone from scratch on the next call.
$(STAMP): pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e ".[dev,bench]"
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

compare: $(STAMP)
	$(PY) -m benchmarks.compare

compare-full: $(STAMP)
	$(PY) -m benchmarks.compare --full

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

clean:
	rm -rf $(VENV) results .pytest_cache
