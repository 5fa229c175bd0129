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
	$(PRTUSD) render $(DEMO)/demo_baked.usda -o $(DEMO)/demo.png --width 960
	@echo "demo image: $(DEMO)/demo.png"

test: setup
	$(PY) -m pytest -q tests

## Regenerate the golden images of tests/golden/ (review them before committing).
baselines: setup
	PRTUSD_UPDATE_BASELINES=1 $(PY) -m pytest -q tests/test_render_golden.py

clean:
	rm -rf build tests/output
