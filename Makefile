# The two commands of the README: `make run` and `make test`. Both install first.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed

.PHONY: setup run test bench lint clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch pinned explicitly: a looser pin pulls a multi-GB CUDA build
	$(BIN)/pip install --quiet "torch==2.13.0"
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

run: setup
	$(BIN)/ecoassist run

test: setup
	$(BIN)/python -m pytest -q tests --ignore=tests/benchmarks

bench: setup
	$(BIN)/python -m pytest -q -s tests/benchmarks

lint: setup
	$(BIN)/ruff check ecoassist pipelines models fmu tests

clean:
	rm -rf fmu/build runs .pytest_cache
