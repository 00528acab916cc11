"""Every kernel of the fit, placement, crimp and coverage: arrays and scalars in, arrays out.

The kernels are compiled C++ (``fiberfill._core``, ``src/native/kernels.cpp``); the
functions here check what they are given (dtypes, C-contiguity, shapes, index bounds: an
index out of range raises ValueError here and never reaches the compiled code), allocate
the outputs and call in with ``threads()`` threads. The compiled calls release the GIL.
The public functions in ``sdf.py``, ``place.py``, ``fit.py``, ``crimp.py`` and
``measure.py`` call these. ``tests/reference.py`` holds a plain numpy version of each for
the tests.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core, _threads

#: Below this many points a kernel runs on one thread: starting threads costs more than
#: it saves, and on a busy machine a parallel run waits for its slowest thread.
SERIAL_BELOW = 1 << 18

#: Fewer fibers than this are fitted on one thread (the re-placement rounds).
SERIAL_FIBERS_BELOW = 256

#: A coarse level of the schedule multiplies the rotation step as it does the translation
#: step, but turns by at most this many radians a move (never less than the fine step):
#: beyond it a coarse turn swings a fiber's ends by more than its half length.
COARSE_ROT_STEP_MAX = 0.5


def threads() -> int:
    """The threads a kernel uses (``_threads.threads``: ``fill(threads=)``, ``--threads``,
    ``FIBERFILL_THREADS``)."""
    return _threads.threads()


# --- checks ---------------------------------------------------------------------------------


def _grid_args(values, origin, h):
    """The grid as the compiled kernels read it: ``values`` C-contiguous float32 or float64,
    ``origin (3,)`` finite float64, ``h`` a finite float > 0."""
    values = np.asarray(values)
    if values.dtype not in (np.float32, np.float64):
        values = values.astype(np.float64)
    values = np.ascontiguousarray(values)
    origin = np.ascontiguousarray(origin, np.float64).reshape(3)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ValueError(
            f"grid values have shape {values.shape}; (nx, ny, nz), each >= 2, is required"
        )
    h = float(h)
    if not (math.isfinite(h) and h > 0.0) or not np.isfinite(origin).all():
        raise ValueError(
            f"grid spacing {h!r} and origin {origin.tolist()} must be finite, the spacing > 0"
        )
    return values, origin, h


def _rows3(points, what="points"):
    """``points`` as C-contiguous float64 ``(N, 3)``."""
    points = np.ascontiguousarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what} have shape {points.shape}; (N, 3) is required")
    return points


def _floats(a, shape, what):
    """``a`` as C-contiguous float64 of exactly ``shape``."""
    a = np.ascontiguousarray(a, np.float64)
    if a.shape != shape:
        raise ValueError(f"{what} has shape {a.shape}; {shape} is required")
    return a


def _indices(a, what, ndim=1):
    """``a`` (whole numbers) as C-contiguous int64."""
    a = np.asarray(a)
    if a.dtype.kind not in "iu" and not (a.size == 0 and a.dtype.kind in "fb"):
        raise ValueError(f"{what} is {a.dtype}; whole numbers are required")
    if a.dtype.kind == "u" and a.size and a.max() > np.iinfo(np.int64).max:
        raise ValueError(f"{what} has values beyond int64")
    a = np.ascontiguousarray(a, np.int64)
    if a.ndim != ndim:
        raise ValueError(f"{what} has shape {a.shape}; {ndim} dimension(s) required")
    return a


def _offsets(offsets, n_points):
    """Fiber offsets ``(F + 1,)`` int64 into ``n_points`` vertices: non-decreasing, from
    ``>= 0`` to ``<= n_points``."""
    offsets = _indices(offsets, "offsets")
    if offsets.shape[0] < 1:
        raise ValueError("offsets is empty; (F + 1,) with F >= 0 is required")
    if (
        offsets[0] < 0
        or offsets[-1] > n_points
        or (offsets.shape[0] > 1 and (np.diff(offsets) < 0).any())
    ):
        raise ValueError(f"offsets must rise from >= 0 to <= the {n_points} vertices")
    return offsets


def _mids(mids, offsets, fibers, what="mids"):
    """Middle vertex of each fiber ``(F,)`` int64; for the fibers ``fibers`` (None: every
    non-empty fiber) ``0 <= mids[f] < count[f]``."""
    nf = offsets.shape[0] - 1
    mids = _indices(mids, what)
    if mids.shape != (nf,):
        raise ValueError(f"{what} has shape {mids.shape}; ({nf},) is required")
    counts = np.diff(offsets)
    if fibers is None:
        m, c = mids[counts > 0], counts[counts > 0]
    else:
        m, c = mids[fibers], counts[fibers]
    if m.size and ((m < 0).any() or (m >= c).any()):
        raise ValueError(f"{what} must lie within each fiber's vertices (0 <= mid < count)")
    return mids


def spin_axes(spin, nf):
    """The fibers' own axes ``(F, 3)`` float64 for the turns of a search (each row a unit
    vector, or zero: that fiber turns freely), or ``(0, 3)`` for None (every fiber free)."""
    if spin is None:
        return np.zeros((0, 3))
    spin = _floats(spin, (nf, 3), "spin")
    norm = np.linalg.norm(spin, axis=1)
    if not (np.isfinite(norm).all() and ((norm == 0) | (np.abs(norm - 1) < 1e-6)).all()):
        raise ValueError("spin rows must be unit vectors (or zero: free)")
    return spin


def _out_rows(out, shape, what):
    """An output array written in place: float64, C-contiguous, writeable, ``shape``."""
    if (not isinstance(out, np.ndarray) or out.dtype != np.float64 or out.shape != shape
            or not out.flags.c_contiguous or not out.flags.writeable):  # fmt: skip
        got = f"{out.dtype} {out.shape}" if isinstance(out, np.ndarray) else type(out).__name__
        raise ValueError(f"{what} is {got}; a writeable C-contiguous float64 {shape} is required")
    return out


# --- kernels --------------------------------------------------------------------------------


def sample_grid(values, origin, h, points):
    """Trilinear samples ``(N,)`` of ``values (nx, ny, nz)`` at ``points (N, 3)``."""
    values, origin, h = _grid_args(values, origin, h)
    points = _rows3(points)
    out = np.empty(points.shape[0])
    _core.sample_grid(values, origin, h, points, out, threads())
    return out


def fiber_worst(values, origin, h, points, offsets, margins, near=-1.0, pick=None):
    """Each fiber's largest ``sdf + margins[f]`` over its vertices ``(F,)`` and how many of
    its vertices have ``sdf <= 0`` ``(F,) int64``, from one read of the grid a vertex and no
    ``(V,)`` temporaries; with ``near >= 0`` also which vertices have ``|sdf| <= near``
    ``(V,) bool`` (else an empty array), and the ``sdf`` of the vertices ``pick (K,)``
    (sorted indices; ``"all"``: every vertex, ``(V,)``; else an empty array)."""
    values, origin, h = _grid_args(values, origin, h)
    points = _rows3(points)
    offsets = _offsets(offsets, points.shape[0])
    nf = offsets.shape[0] - 1
    margins = _floats(margins, (nf,), "margins")
    near = float(near)
    worst = np.empty(nf)
    inside = np.empty(nf, np.int64)
    mask = np.empty(points.shape[0] if near >= 0 else 0, np.bool_)
    every = isinstance(pick, str) and pick == "all"
    pick = np.zeros(0, np.int64) if pick is None or every else _indices(pick, "pick")
    picked = np.empty(points.shape[0] if every else pick.shape[0])
    serial_below = SERIAL_BELOW * nf // max(points.shape[0], 1)  # fibers of that many points
    _core.fiber_worst(values, origin, h, points, offsets, margins, near, pick, every, worst,
                      inside, mask, picked, serial_below, threads())  # fmt: skip
    return worst, inside, mask, picked


def fit_fibers(points, offsets, which, mids, steps, rot_steps, margins, values, origin, h,
               max_moves, levels, hist, spin=None):  # fmt: skip
    """Fit the fibers listed in ``which``, each one independently, on ``threads()``
    threads: the greedy 12-move search of paper §3.2.2, once per entry of ``levels``
    (step multipliers, coarse to fine; ``[1.0]`` is the paper's search).

    Each level stops when the fiber fits, or its best move would return it to a pose
    already had at that level (the paper's rule); a coarse level also stops once the fiber
    is within a finest step of fitting. When a coarse level's move makes the fiber fit,
    the fiber backs out the way it came, a finest step at a time, while it still fits.

    ``points (V, 3)`` float64 (C-contiguous) is updated in place; fiber ``f`` is the
    vertices ``offsets[f]:offsets[f + 1]``, turned about its vertex ``mids[f]``, moved by
    ``steps[f]`` and turned by ``rot_steps[f]`` (coarse levels by at most
    ``COARSE_ROT_STEP_MAX``); it fits when every vertex has ``sdf <= -margins[f]``. At most
    ``max_moves`` moves a fiber. Returns ``moves (len(which),) int64`` and
    ``status (len(which),) int8`` (0 fits, 1 stopped on a repeated pose, 2 hit the cap);
    ``hist (len(which), H) int32`` receives the inside count after each move (H may be 0).
    ``spin (F, 3)``, where given: a fiber whose row is a unit vector keeps its orientation,
    turning only about that axis, its own (two turns instead of six); a zero row turns
    freely.
    """
    rows = (points.shape[0], 3) if isinstance(points, np.ndarray) and points.ndim == 2 else ("V", 3)
    _out_rows(points, rows, "points")  # updated in place: no conversion
    offsets = _offsets(offsets, points.shape[0])
    nf = offsets.shape[0] - 1
    which = _indices(which, "which")
    if which.size and (which.min() < 0 or which.max() >= nf):
        raise ValueError(f"which must index the {nf} fibers")
    mids = _mids(mids, offsets, which)
    steps = _floats(steps, (nf,), "steps")
    rot_steps = _floats(rot_steps, (nf,), "rot_steps")
    margins = _floats(margins, (nf,), "margins")
    values, origin, h = _grid_args(values, origin, h)
    levels = np.ascontiguousarray(levels, np.float64)
    if levels.ndim != 1 or levels.shape[0] < 1:
        raise ValueError(f"levels has shape {levels.shape}; (L,) with L >= 1 is required")
    m = which.shape[0]
    if (not isinstance(hist, np.ndarray) or hist.dtype != np.int32 or hist.ndim != 2
            or hist.shape[0] != m or not hist.flags.c_contiguous
            or not hist.flags.writeable):  # fmt: skip
        got = f"{hist.dtype} {hist.shape}" if isinstance(hist, np.ndarray) else type(hist).__name__
        raise ValueError(f"hist is {got}; a writeable C-contiguous int32 ({m}, H) is required")
    spin = spin_axes(spin, nf)
    moves = np.zeros(m, np.int64)
    status = np.zeros(m, np.int8)
    _core.fit_fibers(points, offsets, which, mids, steps, rot_steps, margins, values, origin, h,
                     int(max_moves), levels, hist, spin, moves, status, threads())  # fmt: skip
    return moves, status


def pose_fibers(local, offsets, mids, centers, rotations, out=None):
    """``points (V, 3)``: each fiber's local vertices rotated about its middle vertex by
    ``rotations[f]`` and moved so that the middle vertex lands on ``centers[f]``; into
    ``out`` where given, which may be ``local``."""
    local = _rows3(local, "local vertices")
    offsets = _offsets(offsets, local.shape[0])
    count = offsets.shape[0] - 1
    mids = _mids(mids, offsets, None)
    centers = _floats(centers, (count, 3), "centers")
    rotations = _floats(rotations, (count, 3, 3), "rotations")
    out = np.empty_like(local) if out is None else _out_rows(out, local.shape, "pose out")
    serial_below = SERIAL_BELOW * count // max(local.shape[0], 1)  # fibers of that many points
    _core.pose_fibers(local, offsets, mids, centers, rotations, out, serial_below, threads())
    return out


def crimp_polylines(theta, phi, seg, n, out=None):
    """Fibers in their local frames, ``(F * n, 3)``: vertex 0 at the origin, first segment
    on +y, then at joint j the frame turns by ``R_y(phi[f, j]) R_z(theta[f, j])`` (radians)
    and the next vertex is one segment ``seg[f]`` along the frame's y axis. Written into
    ``out`` where given (every entry: it need not be zeroed)."""
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise ValueError(f"vertices per fiber is {n!r}; a whole number >= 2 is required")
    n = int(n)
    theta = np.ascontiguousarray(theta, np.float64)
    if theta.ndim != 2 or theta.shape[1] < n - 2:
        raise ValueError(f"theta has shape {theta.shape}; (F, >= {n - 2}) is required")
    phi = _floats(phi, theta.shape, "phi")
    seg = _floats(seg, (theta.shape[0],), "seg")
    shape = (theta.shape[0] * n, 3)
    if out is None:
        out = np.empty(shape)
    elif not (isinstance(out, np.ndarray) and out.shape == shape and out.dtype == np.float64
              and out.flags.c_contiguous and out.flags.writeable):  # fmt: skip
        raise ValueError(f"out must be a writable C-contiguous float64 array of shape {shape}")
    # On one thread below SERIAL_BELOW vertices: 2048 fibers of 31 vertices take 1.4 ms
    # alone and up to 16 ms on two threads of a busy 2-core machine (waiting for the
    # descheduled one).
    _core.crimp_polylines(theta, phi, seg, n, out, SERIAL_BELOW // n, threads())
    return out


def covered(points, queries, distance):
    """``(Q,) bool``: whether some row of ``points (N, 3)`` lies within ``distance`` of each
    row of ``queries (Q, 3)``, through a uniform hash of the points in cells of that size
    (a query reads its 27 neighbouring cells)."""
    points = _rows3(points)
    queries = _rows3(queries, "queries")
    distance = float(distance)
    if not (math.isfinite(distance) and distance > 0.0):
        raise ValueError(f"coverage distance is {distance!r}; a finite number > 0 is required")
    q = queries.shape[0]
    out = np.zeros(q, np.bool_)
    if points.shape[0] == 0 or q == 0:
        return out
    _core.covered(points, queries, distance, out, threads())
    return out
