# The two commands of the README: `make demo` and `make test`. Both set up first.
VENV := .venv
PY := $(VENV)/bin/python
SRC := ssts_engine server clients

.PHONY: setup demo test lint typecheck contracts pytest bench

setup:
	bash scripts/setup.sh

demo: setup
	$(VENV)/bin/ssts demo --out out/demo

lint: setup
	$(VENV)/bin/ruff check $(SRC) tests bench

typecheck: setup
	$(VENV)/bin/mypy

contracts: setup
	$(VENV)/bin/lint-imports

pytest: setup
	$(VENV)/bin/pytest -q

test: lint typecheck contracts pytest

bench: setup
	$(PY) bench/calibration.py
