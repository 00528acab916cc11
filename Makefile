# fiberfill: `make demo` fills the built-in blob, `make test` runs the suite.
# Both create .venv and install what they need on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean gallery blender-venv openpnm-venv blender-extension blender13-venv toolchain inplace

# The compiled core's sources: a change to any of them (or to a Python file) reinstalls the
# package, and scikit-build-core recompiles only what changed (build/<wheel tag>).
NATIVE := CMakeLists.txt $(wildcard src/native/*.cpp src/native/*.hpp)
SOURCES := $(shell find src/fiberfill -name '*.py' -o -name '*.toml' -o -name '*.js' -o -name '*.html' -o -name '*.css' -o -name '*.obj' -o -name '*.md')

# A C++17 compiler, CMake and Ninja build the core; on Debian they come from apt-get where
# they are missing (as root), else the build says what is missing.
toolchain:
	@if ! command -v g++ >/dev/null || ! command -v cmake >/dev/null || ! command -v ninja >/dev/null; then \
		if command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
			apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq g++ cmake ninja-build; \
		else echo "fiberfill needs g++, cmake and ninja to build its compiled core" >&2; fi; \
	fi
	@# libLLVM 19 lets Mitsuba render on its vectorised llvm_ad_rgb (about 1.4x faster than
	@# scalar_rgb): installed where apt-get has it and we are root; else render says so.
	@if ! ldconfig -p 2>/dev/null | grep -q 'libLLVM.so.19\|libLLVM-19' \
		&& command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19) \
			>/dev/null 2>&1 || echo "note: libllvm19 not installed; Mitsuba renders use scalar_rgb" >&2; \
	fi

$(VENV)/.created:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	touch $@

$(STAMP): $(VENV)/.created pyproject.toml $(NATIVE) $(SOURCES) | toolchain
	$(BIN)/pip install -q 'scikit-build-core>=0.10' 'nanobind>=2.4'
	$(BIN)/pip install -q --no-build-isolation '.[dev]'
	touch $(STAMP)

# The compiled core built beside the sources (src/fiberfill/_core*.so), for quick runs with
# PYTHONPATH=src while working on it; the installed package never uses it.
inplace: $(VENV)/.created | toolchain
	$(BIN)/pip install -q 'scikit-build-core>=0.10' 'nanobind>=2.4'
	cmake -S . -B build/inplace -G Ninja -DPython_EXECUTABLE=$(abspath $(BIN))/python >/dev/null
	cmake --build build/inplace
	cp build/inplace/_core.*.so src/fiberfill/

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
	$(BIN)/ruff check src tests benchmarks scripts
	$(BIN)/ruff format --check src tests benchmarks scripts

# Blender as a Python module (bpy 5.0 is built for Python 3.11 and numpy < 2), in a venv of
# its own: tests/test_blender.py runs the extension in it and skips when it is absent.
BLENDER_PY ?= python3.11
BLENDER_VENV := .venv-blender
$(BLENDER_VENV)/.installed:
	$(BLENDER_PY) -m venv $(BLENDER_VENV)
	$(BLENDER_VENV)/bin/pip install -q 'bpy==5.0.*' 'numpy<2'
	touch $@
blender-venv: $(BLENDER_VENV)/.installed

# Blender 5.1+ runs Python 3.13: bpy 5.2 in a venv of its own, for the -py313 zip's test.
BLENDER13_PY ?= $(shell for p in python3.13 $$HOME/.pyenv/versions/3.13*/bin/python3.13; do \
	$$p -c 'import sys; print(sys.executable)' 2>/dev/null && break; done)
BLENDER13_VENV := .venv-blender13
$(BLENDER13_VENV)/.installed:
	@test -n "$(BLENDER13_PY)" || { echo "no Python 3.13 for bpy 5.2" >&2; exit 1; }
	$(BLENDER13_PY) -m venv $(BLENDER13_VENV)
	$(BLENDER13_VENV)/bin/pip install -q 'bpy==5.2.*'
	touch $@
blender13-venv: $(BLENDER13_VENV)/.installed

# porespy's tortuosity needs openpnm, which brings mkl, tbb and Intel OpenMP (numba would
# take up tbb): a venv of its own, without fiberfill; tests/test_voxel.py runs porespy in
# it on a TIFF that fiberfill wrote, and skips when it is absent.
OPENPNM_VENV := .venv-openpnm
$(OPENPNM_VENV)/.installed:
	$(PY) -m venv $(OPENPNM_VENV)
	$(OPENPNM_VENV)/bin/pip install -q 'porespy>=2.4' openpnm 'tifffile>=2023.1'
	touch $@
openpnm-venv: $(OPENPNM_VENV)/.installed

# dist/fiberfill-blender-VERSION-linux-x64-py311.zip (Blender 4.2 to 5.0) and -py313.zip
# (Blender 5.1+, where a Python 3.13 is here): the extension, with fiberfill's compiled wheel
# and the wheels Blender does not ship.
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' pyproject.toml)
BLENDER_STAMP := dist/.blender-extension-$(VERSION)
$(BLENDER_STAMP): $(STAMP) scripts/build_blender_extension.py
	$(BIN)/python scripts/build_blender_extension.py
	touch $@
blender-extension: $(BLENDER_STAMP)

clean:
	rm -rf $(VENV) demo-out build src/fiberfill/_core.*.so
