# springfem: two commands for a fresh Debian machine.
#   make demo   set up what is missing, then shape a puckered sheet into a cylinder
#   make test   set up what is missing, then run ruff and the test suite
#   make test-fast  the same without the tests marked slow (the long protocol runs)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.springfem-installed

.PHONY: setup demo test test-fast bench lint docs clean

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

# everything but the tests marked slow (the long protocol runs): kernels, assembly,
# solvers, scene checks and doctests
test-fast: setup lint
	$(PY) -m pytest -q -m "not slow" --doctest-modules springfem tests

# the [solver] table of docs/scenes.md, from the table of methods
docs: setup
	$(PY) -m springfem.scene.reference docs/scenes.md

bench: setup
	$(PY) -m springfem bench assembly
	$(PY) -m springfem bench relax

clean:
	rm -rf $(VENV) demo-output .pytest_cache
