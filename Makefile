# prtusd — the two commands a newcomer types: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PRTUSD := $(VENV)/bin/prtusd
STAMP  := $(VENV)/.installed
DEMO   := build/demo

.PHONY: setup demo test baselines bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

## Bake the bundled default stage and render it.
demo: setup
	$(PRTUSD) bake stages/demo.usda -o $(DEMO)/demo_baked.usda --resolution 256 --samples 128
	$(PRTUSD) inspect $(DEMO)/demo_baked.usda
	$(PRTUSD) check $(DEMO)/demo_baked.usda

test: setup
	$(PY) -m pytest -q tests

clean:
	rm -rf build tests/output
