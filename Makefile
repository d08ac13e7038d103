# nullimpact: every target sets up what it needs (virtual environment, packages, library).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all install codegen test fuzz run bench study clean distclean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,cluster,data,mujoco]'
	touch $(STAMP)

install: $(STAMP)

codegen: $(STAMP)
	$(VENV)/bin/nullimpact codegen

test: codegen
	$(PY) -m pytest -q

fuzz: codegen
	HYPOTHESIS_PROFILE=fuzz $(PY) -m pytest -q tests/test_properties.py

run: codegen
	$(VENV)/bin/nullimpact reproduce --out results/ --force

bench: codegen
	$(VENV)/bin/nullimpact bench --json bench.json

study: codegen
	rm -rf results/study
	$(VENV)/bin/nullimpact study unknown-wall --out results/study

clean:
	rm -rf generated/ni_* generated/.tmp-* generated/.*.lock results bench.json .pytest_cache

distclean: clean
	rm -rf $(VENV) *.egg-info
