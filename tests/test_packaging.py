"""The package as built and installed: the compiled core, no numba, the sdist's contents."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tarfile

import pytest
from conftest import ROOT

import fiberfill as ff

WORK = r"""
import json, sys
import numpy as np
import fiberfill as ff
shape = ff.builtin("sphere")
agg = ff.fill(shape, 64, rng=1)
ff.fill(ff.Box(half=(5.0, 5.0, 5.0)), 40, radius=0.2, no_overlap=True, rng=1)
ff.stats(agg)
ff.voxelize(agg, 1.0)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("numba", "llvmlite"))))
"""


def test_the_kernels_are_compiled_and_numba_is_never_imported():
    from fiberfill import _core

    assert _core.__file__.endswith((".so", ".pyd"))
    run = subprocess.run([sys.executable, "-c", WORK], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout.strip().splitlines()[-1]) == []
    assert "numba" not in " ".join(ff.__dict__.get("__all__", []))


def test_sdist_holds_the_native_sources_and_no_build_output(tmp_path):
    if importlib.util.find_spec("build") is None:
        pytest.skip("the build package is not installed (pip install build)")
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "build",
            "--sdist",
            "--no-isolation",
            "-o",
            str(tmp_path),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    (sdist,) = tmp_path.glob("fiberfill-*.tar.gz")
    with tarfile.open(sdist) as tf:
        names = [n.split("/", 1)[1] for n in tf.getnames() if "/" in n]
    for need in ("CMakeLists.txt", "pyproject.toml", "src/native/common.hpp",
                 "src/native/kernels.cpp", "src/fiberfill/data/spot.obj"):  # fmt: skip
        assert need in names, need
    assert not [
        n for n in names if n.endswith((".so", ".pyd")) or n.startswith(("build/", ".venv"))
    ]
