# fiberfill: `make demo` fills the built-in blob, `make test` runs the suite.
# Both create .venv and install what they need on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean gallery blender-venv openpnm-venv blender-extension

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	mkdir -p demo-out
	$(BIN)/fiberfill fill builtin:blob -n 2048 --crimp t2d --length 10 --seed 1 \
		-o demo-out/blob.npz -o demo-out/blob.obj --preview demo-out/blob.png

# The paper's figures on the real meshes (docs/gallery/); several minutes on 2 cores.
gallery: $(STAMP)
	$(BIN)/python scripts/gallery.py

# Rerun benchmarks/ and rewrite BENCHMARKS.md; `make bench ONLY="fit paper"` for some.
bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py $(ONLY)

test: $(STAMP)
	$(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

# Blender as a Python module (bpy 5.0 is built for Python 3.11 and numpy < 2), in a venv of
# its own: tests/test_blender.py runs the extension in it and skips when it is absent.
BLENDER_PY ?= python3.11
BLENDER_VENV := .venv-blender
$(BLENDER_VENV)/.installed:
	$(BLENDER_PY) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/pip install -q 'bpy==5.0.*' 'numpy<2'
	touch $@
blender-venv: $(BLENDER_VENV)/.installed

# porespy's tortuosity needs openpnm, which brings mkl, tbb and Intel OpenMP (numba would
# take up tbb): a venv of its own, without fiberfill; tests/test_voxel.py runs porespy in
# it on a TIFF that fiberfill wrote, and skips when it is absent.
OPENPNM_VENV := .venv-openpnm
$(OPENPNM_VENV)/.installed:
	$(PY) -m venv $(OPENPNM_VENV)
	$(OPENPNM_VENV)/bin/pip install -q 'porespy>=2.4' openpnm 'tifffile>=2023.1'
	touch $@
openpnm-venv: $(OPENPNM_VENV)/.installed

# dist/fiberfill-blender-VERSION.zip: the extension, with the wheels Blender does not ship.
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' pyproject.toml)
BLENDER_ZIP := dist/fiberfill-blender-$(VERSION).zip
$(BLENDER_ZIP): $(STAMP) pyproject.toml scripts/build_blender_extension.py $(shell find src -name '*.py' -o -name '*.toml')
	$(BIN)/python scripts/build_blender_extension.py
blender-extension: $(BLENDER_ZIP)

clean:
	rm -rf $(VENV) demo-out
