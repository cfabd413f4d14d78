# The README's two commands. Both work on a fresh Debian machine with Python 3.11 and nothing else.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test lint venv

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

venv: $(BIN)/python

## make run: install the package, migrate the database, start the dashboard on the defaults
run: venv
	$(BIN)/pip install --quiet -e .
	$(BIN)/fesdash db upgrade
	$(BIN)/fesdash serve

## make test: install the dev extra and run the whole test suite
test: venv
	$(BIN)/pip install --quiet -e '.[dev]'
	@bash .ci/ensure-chromium
	@bash .ci/ensure-postgres
	$(BIN)/python -m pytest

lint: venv
	$(BIN)/ruff check .
