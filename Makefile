# Everything runs in a local virtual environment made from pyproject.toml.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test bench lab notebooks clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[all,test]'
	touch $(STAMP)

run: $(STAMP)        ## the main job: the optimum of the default vehicle on the NEDC, and the default report
	$(BIN)/workbench optimize
	$(BIN)/workbench report

# the suite's worker processes (pytest-xdist, whole files to a worker): one a core, at most 4 (a
# few tests take 2 GB each)
TEST_WORKERS ?= $(shell $(PYTHON) -c "import os; print(max(1, min(4, len(os.sched_getaffinity(0)))))")

test: $(STAMP)       ## the test suite
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

bench: $(STAMP)      ## accuracy per second and speed figures of the DP (prints, does not assert)
	$(BIN)/python benchmarks/bench_accuracy.py
	$(BIN)/python benchmarks/bench_dp.py

notebooks:           ## strip outputs from the notebooks (they are the source; run before committing)
	$(PYTHON) tools/clean_notebooks.py

LAB_ARGS ?=
lab: $(STAMP)        ## JupyterLab on the project's environment (LAB_ARGS="--port 8890 --no-browser" for options)
	$(BIN)/jupyter lab notebooks $(LAB_ARGS) $(if $(filter 0,$(shell id -u)),--allow-root,)

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
