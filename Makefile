# fiberfill: `make demo` fills the built-in blob, `make test` runs the suite.
# Both create .venv and install what they need on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench clean gallery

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

clean:
	rm -rf $(VENV) demo-out
