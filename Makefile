# nullimpact: every target sets up what it needs (virtual environment, packages, library).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all install codegen test test-fast lint fuzz run bench study study-robustness study-safety clean distclean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev,cluster,data,mujoco,zoo]'
	touch $(STAMP)

install: $(STAMP)

codegen: $(STAMP)
	$(VENV)/bin/nullimpact codegen

test: codegen
	$(PY) -m pytest -q

# the unit tests only: no compiler, no library (docs/testing.md)
test-fast: $(STAMP)
	$(PY) -m pytest -q tests/unit

# ruff (rules in pyproject.toml) and mypy over the package as it is imported: runtime/ is
# `nullimpact` and symbolic/ is `nullimpact.symbolic`, so the type checker reads them through a
# tree of links under build/typecheck (docs/design.md, "Package layout and import names")
lint: $(STAMP)
	$(VENV)/bin/ruff check runtime symbolic tests
	rm -rf build/typecheck && mkdir -p build/typecheck/nullimpact
	for e in runtime/*; do ln -s ../../../$$e build/typecheck/nullimpact/; done
	ln -s ../../../symbolic build/typecheck/nullimpact/symbolic
	$(VENV)/bin/mypy -p nullimpact
	MYPYPATH=build/typecheck:tests:tests/integration $(VENV)/bin/mypy tests/unit tests/integration tests/*.py

fuzz: codegen
	HYPOTHESIS_PROFILE=fuzz $(PY) -m pytest -q tests/integration/test_properties.py

run: codegen
	$(VENV)/bin/nullimpact reproduce --out results/ --force

bench: codegen
	$(VENV)/bin/nullimpact bench --json bench.json

study: codegen
	rm -rf results/study
	$(VENV)/bin/nullimpact study unknown-wall --out results/study

# the planar robustness study (docs/sweeps-and-studies.md): 100 walls x 28 cases x 3 strategies x 2 flows
study-robustness: codegen
	rm -rf results/robustness
	$(VENV)/bin/nullimpact study robustness --out results/robustness

# the safety study (docs/safety.md, "The safety study"): the unknown walls as ISO/TS 15066 body
# regions, on DDArm-II (30 walls) and the Panda (20 walls), a few minutes each on 2 cores
study-safety: codegen
	rm -rf results/study-safety
	$(VENV)/bin/nullimpact study safety --out results/study-safety/planar
	$(VENV)/bin/nullimpact study safety --robot panda --out results/study-safety/panda

clean:
	rm -rf generated/ni_* generated/sources-v* generated/.tmp-* generated/.*.lock results bench.json .pytest_cache build/typecheck

distclean: clean
	rm -rf $(VENV) *.egg-info
