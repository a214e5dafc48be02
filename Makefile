# Two commands on a fresh machine: `make reproduce` (the paper's study) and `make test`.
# Each builds the local virtual environment it needs in .venv on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: reproduce test test-fast lint bench docs docs-serve clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.run-deps: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.test-deps: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e '.[test,sb3,docs]'
	touch $@ $(VENV)/.run-deps $(VENV)/.docs-deps

$(VENV)/.docs-deps: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e '.[docs]'
	touch $@ $(VENV)/.run-deps

reproduce: $(VENV)/.run-deps
	$(BIN)/gridnav reproduce

# The tests run one file per worker process, a worker per core (at most 4): most of them compile
# XLA programs, and a compile keeps one core busy.
# After the tests: every docs table against its saved file and no measured number typed outside
# one (with the page and the line), then the site, failing on a broken link or reference.
test: $(VENV)/.test-deps
	$(BIN)/ruff check src tests benchmarks examples tools
	$(BIN)/ruff format --check src tests benchmarks examples tools
	$(BIN)/pytest -p no:cacheprovider -n auto --maxprocesses 4 --dist loadfile
	$(BIN)/python -m gridnav.analysis.doctables
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir $(VENV)/site-check

# While working: every test not marked slow (the learning runs, the studies, the heaviest
# compiles; `make test` and CI run them too), a worker per core; about a minute on 2 cores.
test-fast: $(VENV)/.test-deps
	$(BIN)/pytest -p no:cacheprovider -m "not slow" -n auto --maxprocesses 4 --dist loadfile

docs: $(VENV)/.docs-deps
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

docs-serve: $(VENV)/.docs-deps
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs serve --strict

lint: $(VENV)/.test-deps
	$(BIN)/ruff check --fix src tests benchmarks examples tools
	$(BIN)/ruff format src tests benchmarks examples tools

bench: $(VENV)/.run-deps
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/train_speed.py

clean:
	rm -rf $(VENV) runs site
