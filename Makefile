# Two commands on a fresh machine: `make reproduce` (the paper's study) and `make test`.
# Each builds the local virtual environment it needs in .venv on first use.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: reproduce test lint bench clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.run-deps: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.test-deps: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e '.[test,sb3]'
	touch $@ $(VENV)/.run-deps

reproduce: $(VENV)/.run-deps
	$(BIN)/gridnav reproduce

# The tests run one file per worker process, a worker per core (at most 4): most of them compile
# XLA programs, and a compile keeps one core busy.
test: $(VENV)/.test-deps
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/pytest -p no:cacheprovider -n auto --maxprocesses 4 --dist loadfile

lint: $(VENV)/.test-deps
	$(BIN)/ruff check --fix src tests benchmarks examples
	$(BIN)/ruff format src tests benchmarks examples

bench: $(VENV)/.run-deps
	$(BIN)/python benchmarks/env_throughput.py
	$(BIN)/python benchmarks/train_speed.py

clean:
	rm -rf $(VENV) runs
