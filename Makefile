# Every target creates .venv itself; nothing needs installing by hand.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
# torch is pinned here (the CPU build); pyproject keeps the range torch>=2.3.
TORCH_PIN := torch==2.13.0
# The suite runs on this many pytest workers (pytest-xdist), each test on one thread: on a
# 2-core machine 2 workers take the suite from ~15 to ~9.5 minutes.
TEST_WORKERS ?= 2

.PHONY: demo test test-fast lint docs bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.core: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q $(TORCH_PIN)
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.dev: pyproject.toml $(VENV)/.core
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

$(VENV)/.docs: pyproject.toml $(VENV)/.core
	$(BIN)/pip install -q -e '.[docs]'
	touch $@

$(VENV)/.bench: pyproject.toml $(VENV)/.core
	$(BIN)/pip install -q -e '.[bench]'
	touch $@

demo: $(VENV)/.core
	$(BIN)/asrl sweep --preset quick --out runs/quick
	$(BIN)/asrl report runs/quick

test: $(VENV)/.dev
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -n $(TEST_WORKERS)

# the edit-test loop: everything but the tests marked slow (golden records, learning runs,
# subprocesses and signals), in about a minute here
test-fast: $(VENV)/.dev
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -n $(TEST_WORKERS) -m "not slow"

lint: $(VENV)/.dev
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/lint-imports

# the documentation site (mkdocs-material, the API pages from the docstrings) into site/;
# --strict: a broken link, a missing page or an unresolved reference fails the build
docs: $(VENV)/.docs
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

bench: $(VENV)/.bench
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/throughput.py
	OMP_NUM_THREADS=1 $(BIN)/python benchmarks/vs_sb3.py --quick

clean:
	rm -rf $(VENV) runs site .pytest_cache
	find src \( -name '*.nbi' -o -name '*.nbc' \) -delete
