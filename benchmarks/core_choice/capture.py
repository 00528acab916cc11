"""Capture the arguments of _kernels.fit_fibers during a real bunny fill (2048 fibers).

Run: PYTHONPATH=/work/base/src /work/main/.venv/bin/python capture.py
Writes data/fit_args.npz: the arguments of the largest call (1011 of the 2048 fibers to
fit; the other two calls are the warm-up's one fiber and a one-fiber re-placement round),
copied before the call (the points are updated in place).
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(HERE, "numba-cache"))

import numpy as np  # noqa: E402

import fiberfill as ff  # noqa: E402
import fiberfill.fit as fitmod  # noqa: E402
from fiberfill import _kernels  # noqa: E402

NAMES = [
    "points",
    "offsets",
    "which",
    "mids",
    "steps",
    "rot_steps",
    "margins",
    "values",
    "origin",
    "h",
    "max_moves",
    "levels",
    "hist",
]
calls = []
orig = _kernels.fit_fibers


def spy(*args):
    calls.append([np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args])
    return orig(*args)


_kernels.fit_fibers = spy
fitmod._kernels.fit_fibers = spy

mesh = ff.load_mesh("/work/shared/meshes/stanford-bunny.ply", scale_to=50)
ff.fill(mesh, 2048, rng=7, measures="none")
_kernels.fit_fibers = orig
print("calls:", [(c[2].shape[0]) for c in calls], file=sys.stderr)
big = max(calls, key=lambda c: c[2].shape[0])
d = dict(zip(NAMES, big, strict=True))
for k, v in d.items():
    print(k, getattr(v, "shape", v), getattr(v, "dtype", type(v)), file=sys.stderr)
os.makedirs(os.path.join(HERE, "data"), exist_ok=True)
np.savez(os.path.join(HERE, "data", "fit_args.npz"), **{k: np.asarray(v) for k, v in d.items()})
