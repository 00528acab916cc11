"""The examples in the docstrings run, and give what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import fiberfill


def _modules() -> list[str]:
    names = ["fiberfill"]
    for m in pkgutil.walk_packages(fiberfill.__path__, "fiberfill."):
        # The Blender add-on's modules import bpy; their examples are marked +SKIP.
        if m.name.startswith("fiberfill.blender.") and m.name != "fiberfill.blender.objects":
            continue
        if m.name.endswith(".__main__"):  # importing it runs the command
            continue
        names.append(m.name)
    return names


def _with_examples(names):
    out = []
    for name in names:
        try:
            mod = importlib.import_module(name)
        except ImportError:  # an optional dependency (the studio's server without its extra)
            continue
        if doctest.DocTestFinder().find(mod) and any(
            t.examples for t in doctest.DocTestFinder().find(mod)
        ):
            out.append(name)
    return out


MODULES = _with_examples(_modules())


def test_examples_are_found():
    assert {"fiberfill.pipeline", "fiberfill.settings", "fiberfill.workflow"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an example that writes a file writes it here
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(importlib.import_module(name), optionflags=flags, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed"
