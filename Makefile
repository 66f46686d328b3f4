# Quick start: `make run` (default job) and `make test` (what CI runs).
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# e.g. https://download.pytorch.org/whl/cpu; empty: pip's own configuration
TORCH_INDEX ?=

.PHONY: run test venv bench notebooks clean-venv

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# torch first, pinned, so nothing pulls a CUDA build: where pip would fetch the CUDA
	# wheel for the pin, set TORCH_INDEX to the CPU index (README, Quick start)
	$(BIN)/python -m pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	# the versions CI was green with (constraints.txt), not whatever is newest today
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[lasa,test,launchers]"
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/python experiments/optimize.py

# one single-threaded worker per core (pytest-xdist), a test file per worker at a time so
# that a file's module fixtures run once; TEST_WORKERS=0 runs in this process
TEST_WORKERS ?= 2
test: $(STAMP)
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# the speed benchmark, then docs/results.md and the README's summary from every benchmark's
# outputs (benchmarks/README.md lists the longer benchmarks and what they write)
bench: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/run.py
	$(BIN)/python benchmarks/results.py

# executed copies of notebooks/ with their pictures, in docs/notebooks/ (full settings)
notebooks: $(STAMP)
	$(BIN)/python tools/execute_notebooks.py

clean-venv:
	rm -rf $(VENV)
