"""The three implementations of the fit, each as run(args, threads) -> (points, moves,
status, hist), on a fresh copy of the replayed arguments' points and hist.

Run under /work/main/.venv/bin/python (numba, numpy); fiberfill's numba kernels come from
/work/base/src, the Cython prototype from site-cython/ (the unzipped wheel), the nanobind
core from nb-build/ (the port-kernels tree built by cmake).
"""

import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# numba's cache in this folder, not beside /work/base's sources.
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(HERE, "numba-cache"))
# A source tree whose fiberfill/_kernels.py still holds the numba kernels (before the port).
BASE_SRC = os.environ.get("CORE_CHOICE_NUMBA_SRC", "/work/base/src")
ARGS = os.path.join(HERE, "data", "fit_args.npz")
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


def load_args(path=ARGS):
    z = np.load(path)
    a = {k: z[k] for k in NAMES}
    a["h"] = float(a["h"])
    a["max_moves"] = int(a["max_moves"])
    return a


def fresh(a):
    """The arguments with their own copy of the arrays the fit writes."""
    b = dict(a)
    b["points"] = a["points"].copy()
    b["hist"] = np.zeros_like(a["hist"])
    return b


def numba_impl():
    if BASE_SRC not in sys.path:
        sys.path.insert(0, BASE_SRC)
    import numba

    from fiberfill import _kernels

    def run(b, threads=1):
        numba.set_num_threads(threads)
        mv, st = _kernels.fit_fibers(*[b[k] for k in NAMES])
        return b["points"], mv, st, b["hist"]

    return run


def cython_impl():
    p = os.path.join(HERE, "site-cython")
    if p not in sys.path:
        sys.path.insert(0, p)
    import fitproto

    def run(b, threads=1):
        mv, st = fitproto.fit_fibers(*[b[k] for k in NAMES], threads=threads)
        return b["points"], mv, st, b["hist"]

    return run


def cython_omp_passive_impl():
    """The Cython kernel with OpenMP's idle threads sleeping instead of spinning
    (OMP_WAIT_POLICY=PASSIVE, read by libgomp when the extension loads)."""
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return cython_impl()


def cython_pythreads_impl():
    """The Cython fit_range driven by numba's in_threads (the caller's Python threads)."""
    cython_impl()
    if BASE_SRC not in sys.path:
        sys.path.insert(0, BASE_SRC)
    import fitproto
    import numba

    from fiberfill import _kernels

    def run(b, threads=1):
        numba.set_num_threads(threads)  # in_threads reads numba's thread count
        m = b["which"].shape[0]
        mv = np.zeros(m, np.int64)
        st = np.zeros(m, np.int8)
        _kernels.in_threads(
            fitproto.fit_range, m, fitproto.SERIAL_FIBERS_BELOW, *[b[k] for k in NAMES], mv, st
        )
        return b["points"], mv, st, b["hist"]

    return run


def cython_gil_impl():
    """Control for the GIL measure: the same Cython kernel, keeping the GIL."""
    cython_impl()
    import fitproto

    def run(b, threads=1):
        mv, st = fitproto.fit_fibers(*[b[k] for k in NAMES], threads=1, release_gil=False)
        return b["points"], mv, st, b["hist"]

    return run


NB_BUILD = os.path.join(HERE, "nb-build")


def nanobind_impl():
    if NB_BUILD not in sys.path:
        sys.path.insert(0, NB_BUILD)
    import _core

    def run(b, threads=1):
        mv, st = nb_call(_core, b, threads)
        return b["points"], mv, st, b["hist"]

    return run


def nb_call(core, b, threads):
    """port-kernels' _core.fit_fibers: the numba arguments, then the outputs moves and
    status, then the thread count (its src/fiberfill/_kernels.py wrapper)."""
    m = b["which"].shape[0]
    moves = np.zeros(m, np.int64)
    status = np.zeros(m, np.int8)
    core.fit_fibers(*[b[k] for k in NAMES], moves, status, threads)
    return moves, status


IMPLS = {
    "numba": numba_impl,
    "cython": cython_impl,
    "cython-pythreads": cython_pythreads_impl,
    "cython-holds-gil": cython_gil_impl,
    "cython-omp-passive": cython_omp_passive_impl,
    "nanobind": nanobind_impl,
}


def tiny_args():
    """One fiber of three vertices on a 2x2x2 grid (fiberfill's _kernels.warm_up fit call):
    enough to load a kernel, nothing to time."""
    values = np.zeros((2, 2, 2), np.float32) - 1.0
    pts = np.zeros((3, 3))
    pts[:, 1] = (0.0, 0.5, 1.0)
    one = np.ones(1)
    return dict(
        points=pts,
        offsets=np.array([0, 3], np.int64),
        which=np.zeros(1, np.int64),
        mids=np.ones(1, np.int64),
        steps=one,
        rot_steps=one,
        margins=one * 0.0,
        values=values,
        origin=np.zeros(3),
        h=1.0,
        max_moves=1,
        levels=one,
        hist=np.zeros((1, 1), np.int32),
    )


def tiled(a, k):
    """The replayed arguments with the fibers repeated ``k`` times (``k`` copies of the
    points, each copy's fibers listed): one call of ``k`` times the work (the GIL measure
    wants one long call, not many short ones with gaps between)."""
    V = a["points"].shape[0]
    F = a["offsets"].shape[0] - 1
    b = dict(a)
    b["points"] = np.tile(a["points"], (k, 1))
    b["offsets"] = np.concatenate([a["offsets"][:-1] + i * V for i in range(k)] + [[k * V]])
    b["which"] = np.concatenate([a["which"] + i * F for i in range(k)])
    for key in ("mids", "steps", "rot_steps", "margins"):
        b[key] = np.tile(a[key], k)
    b["hist"] = np.zeros((k * a["hist"].shape[0], a["hist"].shape[1]), a["hist"].dtype)
    return b
