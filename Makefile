# The two commands of the README: `make demo` and `make test`. Both set up first.
VENV := .venv
PY := $(VENV)/bin/python
SRC := ssts_engine server clients

.PHONY: setup setup-test demo engine-demo test lint typecheck contracts pytest coverage bench

setup:
	bash scripts/setup.sh

# What only the tests use as well: a real Label Studio (its own venv) and Debian's chromium.
setup-test:
	bash scripts/setup.sh --test

# The service end to end: embedded server, token, upload through the client, pipeline, exports, overlays.
demo: setup
	$(PY) scripts/service_demo.py --out out/demo

# The engine alone (no server): calibrate, train and segment a generated surgery, with a report.
engine-demo: setup
	$(VENV)/bin/ssts demo --out out/engine-demo

lint: setup
	$(VENV)/bin/ruff check $(SRC) tests bench scripts

typecheck: setup
	$(VENV)/bin/mypy

contracts: setup
	$(VENV)/bin/lint-imports

pytest: setup-test
	$(VENV)/bin/pytest -q -n 2 --dist loadfile

test: lint typecheck contracts pytest

# The fast part of the suite under coverage, the processes it starts included: a line per module.
coverage: setup-test
	rm -f .coverage .coverage.*
	$(VENV)/bin/coverage run -m pytest -q -n 2 --dist loadfile -m "not slow"
	$(VENV)/bin/coverage combine -q
	$(VENV)/bin/coverage report --sort=cover

bench: setup
	$(PY) bench/calibration.py
