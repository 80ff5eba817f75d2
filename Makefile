# springfem: two commands for a fresh Debian machine.
#   make demo   set up what is missing, then shape a puckered sheet into a cylinder
#   make test   set up what is missing, then run ruff and the test suite
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.springfem-installed

.PHONY: setup demo test bench lint clean

setup: $(STAMP)

$(STAMP): pyproject.toml .ci/setup.sh
	bash .ci/setup.sh "$(PYTHON)" "$(VENV)"
	touch $(STAMP)

demo: setup
	$(VENV)/bin/springfem demo --out demo-output

lint: setup
	$(VENV)/bin/ruff check springfem tests benchmarks examples

test: setup lint
	$(PY) -m pytest -q --doctest-modules springfem tests

bench: setup
	$(PY) -m springfem bench assembly
	$(PY) -m springfem bench relax

clean:
	rm -rf $(VENV) demo-output .pytest_cache
