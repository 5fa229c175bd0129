# prtusd — the two commands a newcomer types: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PRTUSD := $(VENV)/bin/prtusd
STAMP  := $(VENV)/.installed
DEMO   := build/demo

.PHONY: setup demo test baselines bench images clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

## Bake the bundled default stage and render it.
demo: setup
	$(PRTUSD) bake stages/demo.usda -o $(DEMO)/demo_baked.usda --texel-density 64 --samples 128
	$(PRTUSD) inspect $(DEMO)/demo_baked.usda
	$(PRTUSD) check $(DEMO)/demo_baked.usda
	$(PRTUSD) render $(DEMO)/demo_baked.usda -o $(DEMO)/demo.png --width 960
	$(PRTUSD) render $(DEMO)/demo_baked.usda -o $(DEMO)/demo_glossy.png --width 960 --method tpfl
	$(PRTUSD) bake stages/set.usda -o $(DEMO)/set_baked.usda --texel-density 64 --samples 64
	$(PRTUSD) render $(DEMO)/set_baked.usda -o $(DEMO)/set.png --width 960
	$(PRTUSD) bake stages/set.usda -o $(DEMO)/set_asset_baked.usda --scope asset --texel-density 64 --samples 64
	$(PRTUSD) check $(DEMO)/set_asset_baked.usda
	$(PRTUSD) render $(DEMO)/set_asset_baked.usda -o $(DEMO)/set_asset.png --width 960
	$(PRTUSD) bake stages/pbr.usda -o $(DEMO)/pbr_baked.usda --texel-density 64 --samples 64
	$(PRTUSD) check $(DEMO)/pbr_baked.usda
	$(PRTUSD) render $(DEMO)/pbr_baked.usda -o $(DEMO)/pbr.png --width 960 --method tp
	@echo "demo images: $(DEMO)/demo.png (diffuse), $(DEMO)/demo_glossy.png (glossy, TPFL), $(DEMO)/set.png (the crate set, stage scope), $(DEMO)/set_asset.png (asset scope: instancing kept), $(DEMO)/pbr.png (textured PBR, cutout, emission, MaterialX)"

PYTEST_FLAGS ?=
## The import contract of docs/architecture.md (pyproject.toml [tool.importlinter]), then the tests.
test: setup
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q $(PYTEST_FLAGS) tests

## Regenerate the golden images of tests/golden/ (review them before committing).
baselines: setup
	PRTUSD_UPDATE_BASELINES=1 $(PY) -m pytest -q tests/test_render_golden.py

## Measure the speed-accuracy trade on the bundled stage and refresh the tables of
## docs/tradeoffs.md (about 11 minutes on 2 cores; rerunning reuses what build/bench holds).
BENCH := build/bench
bench: setup
	$(PRTUSD) bench stages/demo.usda -o $(BENCH)/demo --samples 16,64,256,1024 --bands 2,3,4,5,6 \
	    --resolution 64,128,256,512 --precision half,float --methods diffuse,tp,tpfl --width 320 \
	    --ref-spp 2048 --converged-samples 8192
	$(PY) benchmarks/tradeoffs.py $(BENCH) docs/tradeoffs.md

## The README's pictures (docs/images/, small PNGs to commit): the demo frame diffuse and glossy, the
## ground's AO map, the crate set in asset scope and a small speed-accuracy plot (a few minutes on 2 cores).
IMAGES := docs/images
IMGWORK := build/images
images: setup
	mkdir -p $(IMAGES)
	$(PRTUSD) bake stages/demo.usda -o $(IMGWORK)/demo_baked.usda --texel-density 64 --samples 128 --quiet
	$(PRTUSD) render $(IMGWORK)/demo_baked.usda -o $(IMAGES)/demo.png --width 480 --quiet
	$(PRTUSD) render $(IMGWORK)/demo_baked.usda -o $(IMAGES)/demo_glossy.png --width 480 --method tpfl --quiet
	$(PRTUSD) inspect $(IMGWORK)/demo_baked.usda --thumbnails $(IMGWORK)/thumbnails --json > $(IMGWORK)/inspect.json
	$(PY) -c "import json, shutil; d = json.load(open('$(IMGWORK)/inspect.json')); \
	    m = max((m for m in d['meshes'] if m['thumbnails']), key=lambda m: m['transferBytes']); \
	    shutil.copy(m['thumbnails']['ao'], '$(IMAGES)/demo_ao.png')"
	$(PRTUSD) bake stages/set.usda -o $(IMGWORK)/set_baked.usda --scope asset --texel-density 64 --samples 64 --quiet
	$(PRTUSD) render $(IMGWORK)/set_baked.usda -o $(IMAGES)/set.png --width 480 --quiet
	$(PRTUSD) bench stages/demo.usda -o $(IMGWORK)/bench --samples 16,64,256 --bands 2,3,4 --resolution 64,128 \
	    --precision half --methods diffuse,tpfl --width 160 --ref-spp 256 --quiet
	cp $(IMGWORK)/bench/pareto.png $(IMAGES)/pareto.png

clean:
	rm -rf build tests/output
