# Two commands do all the set-up on a fresh machine (see README):
#   make demo   creates .venv, installs the package, runs the main job on the shipped defaults
#   make test   creates .venv, installs the package with test extras, runs the test suite
VENV ?= .venv
PYTHON ?= python3

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e ".[test]"
	touch $@

.PHONY: demo test
demo: $(VENV)/.installed
	$(VENV)/bin/parafoil-rl demo

test: $(VENV)/.installed
	$(VENV)/bin/python -m pytest
