"""Kernels of the non-penetration pass (``contact.py``), compiled in ``fiberfill._core``
(``src/native/contact_kernels.cpp``).

Segments are named by the index of their first vertex ``v`` (the segment ``v -> v + 1``).
A uniform hash of segment midpoints (``segment_hash``) stores each segment's midpoint,
fiber and pad (how far from its midpoint the segment, its tube and any slack reach),
cell after cell; a query scans the cells that span its own pad plus the largest pad.

Parallel loops run over fibers, or, in a round of moves (``sweep``), over spatial blocks
of one colour: blocks so far apart that no fiber of one can reach a fiber of another
during the round. Within a block fibers move one after another. So no two threads ever
read or write the same fiber's vertices, and results do not depend on the number of
threads (``fiberfill._threads``).

Each function checks what the compiled code relies on (dtypes, shapes, and every index it
reads through: offsets, fibers, the hash's rows) and raises ValueError before it calls
in; arrays it writes in place must already be C-contiguous, writable and of the exact
dtype. The GIL is released while a kernel runs.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._threads import threads
from .fit import spin_axes

#: Below this many points the cheap passes (``midpoints``, ``bounds``, ``segment_hash``) run
#: on one thread: a few nanoseconds a point, against 0.03 to 0.1 ms to start the threads.
SERIAL_POINTS = 1 << 16
#: Below this many vertices of the fibers they look at, the searches (``overlap_state``,
#: ``pose_overlap``, ``conflict_graph``, ``relax_step``, each colour of ``sweep``) run on one
#: thread: 0.2 to 0.5 microseconds a vertex.
SERIAL_VERTICES = 1024
#: ... and ``protrusion``, one grid sample a vertex.
SERIAL_SAMPLES = 1 << 13

# --- argument checks (a few numpy calls each: they run on every call of a kernel) ------------

_F64 = np.dtype(np.float64)
_I64 = np.dtype(np.int64)
_BOOL = np.dtype(np.bool_)
_U64 = np.dtype(np.uint64)


def _rows(x, name, n=None):
    """``x`` as C-contiguous float64 ``(N, 3)`` (``N == n`` where given)."""
    a = np.ascontiguousarray(x, _F64)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(N, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"{name} has shape {a.shape}; {want} is required")
    return a


def _vec(x, name, n=None, dtype=_F64):
    """``x`` as a C-contiguous 1-D array of ``dtype`` (``n`` long where given)."""
    a = np.ascontiguousarray(x, dtype)
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = "(N,)" if n is None else f"({n},)"
        raise ValueError(f"{name} has shape {a.shape}; {want} is required")
    return a


def _index(x, name, n=None):
    """``x`` as C-contiguous 1-D int64, from an integer array."""
    if not (type(x) is np.ndarray and x.dtype == _I64):
        x = np.asarray(x)
        if x.dtype.kind not in "iu" and not (x.size == 0 and x.dtype.kind in "fb"):
            raise ValueError(f"{name} has dtype {x.dtype}; integers are required")
    return _vec(x, name, n, _I64)


def _below(a, n, name, what):
    """Every entry of the int64 array ``a`` in ``[0, n)``."""
    if a.shape[0] and a.view(_U64).max() >= n:  # a negative entry is a huge uint64
        bad = a[(a < 0) | (a >= n)][0]
        raise ValueError(f"{name} holds {int(bad)}; {what} in [0, {n}) are required")


def _inplace(x, name, dtype, shape):
    """``x``, an array the kernel writes: exactly ``dtype`` and ``shape``, C-contiguous and
    writable (a converted copy would take the results instead)."""
    if not isinstance(x, np.ndarray) or x.dtype != dtype or x.shape != shape:
        got = f"{x.dtype} {x.shape}" if isinstance(x, np.ndarray) else type(x).__name__
        raise ValueError(f"{name} is {got}; a {np.dtype(dtype)} array {shape} is required")
    flags = x.flags
    if not (flags.c_contiguous and flags.writeable):
        raise ValueError(f"{name} must be C-contiguous and writable (the kernel writes it)")
    return x


def _offsets(offsets, n_rows, name="offsets"):
    """Fiber offsets ``(F + 1,)`` int64: from 0, each fiber at least one vertex, the last at
    most ``n_rows``. Returns ``(offsets, F, counts)``."""
    off = _index(offsets, name)
    if off.shape[0] < 1 or off[0] != 0:
        raise ValueError(f"{name} must start at 0 (fiber f has vertices offsets[f]:offsets[f + 1])")
    counts = off[1:] - off[:-1]
    if off.shape[0] > 1 and (counts.min() < 1 or off[-1] > n_rows):
        raise ValueError(
            f"{name} must increase (every fiber at least one vertex) up to at most the "
            f"{n_rows} vertices"
        )
    return off, off.shape[0] - 1, counts


def _scalar(x, name, positive=False):
    v = float(x)
    if positive and not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} is {x!r}; a finite number > 0 is required")
    return v


def _mid_index(mid_index, counts):
    """Each fiber's middle vertex, ``[0, counts[f])``."""
    mid = _index(mid_index, "mid_index", counts.shape[0])
    if counts.shape[0] and (mid.view(_U64) >= counts.view(_U64)).any():
        raise ValueError("mid_index holds a vertex outside its fiber")
    return mid


def _dims(dims):
    dims = _index(dims, "dims", 3)
    nx, ny, nz = dims.tolist()
    if min(nx, ny, nz) < 1:
        raise ValueError(f"dims is {[nx, ny, nz]}; each must be >= 1")
    return dims, nx * ny * nz


def _hash(start, seg, fib, dat, lo, cell, dims, pad, n_rows, nf):
    """The hash ``start, seg, fib, dat, lo, cell, dims, pad`` checked against ``n_rows``
    hashed vertices and ``nf`` fibers (``pad (nf,)``)."""
    dims, ncell = _dims(dims)
    start = _index(start, "start", ncell + 1)
    seg = _index(seg, "seg")
    n_seg = seg.shape[0]
    fib = _index(fib, "fib", n_seg)
    dat = np.ascontiguousarray(dat, _F64)
    if dat.shape != (n_seg, 4):
        raise ValueError(f"dat has shape {dat.shape}; ({n_seg}, 4) is required")
    _below(start, n_seg + 1, "start", "rows")
    _below(seg, max(n_rows - 1, 0), "seg", "segments (first vertices)")
    _below(fib, nf, "fib", "fibers")
    lo = _vec(lo, "lo", 3)
    cell = _scalar(cell, "cell", positive=True)
    pad = _vec(pad, "pad", nf)
    if nf == 0:
        raise ValueError("pad is empty: there must be at least one fiber")
    return start, seg, fib, dat, lo, cell, dims, pad


def _grid_args(values, origin, h):
    """The grid as the kernels read it: ``values (nx, ny, nz)`` C-contiguous float32 or
    float64 (each side >= 2), ``origin (3,)`` float64 and ``h`` finite (so that only a NaN
    point, which the kernels sample as NaN, gives a NaN grid coordinate)."""
    if not (type(values) is np.ndarray and values.dtype in (np.float32, np.float64)):
        values = np.asarray(values)
        if values.dtype not in (np.float32, np.float64):
            values = values.astype(np.float64)
    values = np.ascontiguousarray(values)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ValueError(
            f"grid values have shape {values.shape}; (nx, ny, nz), each >= 2, is required"
        )
    origin = _vec(np.asarray(origin, _F64).reshape(-1), "grid origin", 3)
    h = float(h)
    o = origin.tolist()
    if not (math.isfinite(o[0] + o[1] + o[2]) and math.isfinite(h) and h > 0
            and math.isfinite(1.0 / h)):  # fmt: skip
        raise ValueError(f"grid origin {o} and spacing {h!r} must be finite, h > 0")
    return values, origin, h


def _threads_for(work, serial_below):
    """The kernel's thread count: 1 where its work is below ``serial_below`` anyway."""
    return threads() if work >= serial_below else 1


# --- the segment helpers ---------------------------------------------------------------------


def _seg_dist_many(p0, p1, q0, q1):
    """``(N,)`` distances between the segments ``p0 p1`` and ``q0 q1`` (rows of ``(N, 3)``;
    Ericson, Real-Time Collision Detection, 5.1.9, with the degenerate cases)."""
    p0 = _rows(p0, "p0")
    n = p0.shape[0]
    p1, q0, q1 = _rows(p1, "p1", n), _rows(q0, "q0", n), _rows(q1, "q1", n)
    out = np.empty(n)
    _core.contact_seg_dist(p0, p1, q0, q1, out)
    return out


def _seg_closest_many(p0, p1, q0, q1):
    """``(s, t)``, each ``(N,)``: parameters of the closest points ``p0 + s (p1 - p0)`` and
    ``q0 + t (q1 - q0)`` of the segments (rows of ``(N, 3)``)."""
    p0 = _rows(p0, "p0")
    n = p0.shape[0]
    p1, q0, q1 = _rows(p1, "p1", n), _rows(q0, "q0", n), _rows(q1, "q1", n)
    s, t = np.empty(n), np.empty(n)
    _core.contact_seg_closest(p0, p1, q0, q1, s, t)
    return s, t


def _seg_dist(p0x, p0y, p0z, p1x, p1y, p1z, q0x, q0y, q0z, q1x, q1y, q1z):
    """Distance between segments ``p0 p1`` and ``q0 q1``, one pair of scalars."""
    a = np.array([[p0x, p0y, p0z], [p1x, p1y, p1z], [q0x, q0y, q0z], [q1x, q1y, q1z]], float)
    return float(_seg_dist_many(a[0:1], a[1:2], a[2:3], a[3:4])[0])


def _seg_closest(p0x, p0y, p0z, p1x, p1y, p1z, q0x, q0y, q0z, q1x, q1y, q1z):
    """``(s, t)`` of the closest points of segments ``p0 p1`` and ``q0 q1`` (scalars)."""
    a = np.array([[p0x, p0y, p0z], [p1x, p1y, p1z], [q0x, q0y, q0z], [q1x, q1y, q1z]], float)
    s, t = _seg_closest_many(a[0:1], a[1:2], a[2:3], a[3:4])
    return float(s[0]), float(t[0])


# --- the kernels -----------------------------------------------------------------------------


def midpoints(points, offsets):
    """``(V, 3)``: row ``v`` is the midpoint of segment ``v -> v + 1`` (a fiber's last row
    is unused, 0)."""
    points = _rows(points, "points")
    offsets, _, _ = _offsets(offsets, points.shape[0])
    out = np.zeros_like(points)
    _core.contact_midpoints(points, offsets, out, SERIAL_POINTS,
                            _threads_for(points.shape[0], SERIAL_POINTS))  # fmt: skip
    return out


def bounds(points):
    """``(lo, hi)``: the smallest and largest coordinate of ``points (V, 3)`` on each
    axis (``inf`` and ``-inf`` where there are none)."""
    points = _rows(points, "points")
    lo, hi = np.empty(3), np.empty(3)
    _core.contact_bounds(
        points, lo, hi, SERIAL_POINTS, _threads_for(points.shape[0], SERIAL_POINTS)
    )
    return lo, hi


def segment_hash(mids, offsets, pad, lo, cell, dims):
    """Counting sort of every segment by the cell of its midpoint ``mids (V, 3)``.

    Returns ``start (nx * ny * nz + 1,)`` and, cell after cell, each segment's first
    vertex ``seg (S,)``, fiber ``fib (S,)`` and ``dat (S, 4)``: its midpoint and the pad
    ``pad[fiber]`` (how far from its midpoint the segment, with its tube and slack,
    reaches). The segments of cell ``c`` are rows ``start[c]:start[c + 1]``; cells run
    with z fastest, so a run of cells along z is one run of rows. Within a cell, segments
    keep their order (the rows are counted serially), so the hash is the same on any
    number of threads.
    """
    mids = _rows(mids, "mids")
    offsets, nf, _ = _offsets(offsets, mids.shape[0])
    pad = _vec(pad, "pad", nf)
    lo = _vec(lo, "lo", 3)
    cell = _scalar(cell, "cell", positive=True)
    dims, ncell = _dims(dims)
    n_seg = int(offsets[-1]) - nf
    start = np.zeros(ncell + 1, np.int64)
    seg = np.empty(n_seg, np.int64)
    fib = np.empty(n_seg, np.int64)
    dat = np.empty((n_seg, 4))
    _core.contact_segment_hash(mids, offsets, pad, lo, cell, dims, start, seg, fib, dat,
                               SERIAL_POINTS, _threads_for(n_seg, SERIAL_POINTS))  # fmt: skip
    return start, seg, fib, dat


def overlap_state(points, mids, offsets, start, seg, fib, dat, lo, cell, dims, pad, radii, gap,
                  which):  # fmt: skip
    """Overlap of each fiber in ``which`` with every other fiber.

    Returns ``overlap (len(which),)``: the sum over pairs of one of its segments and a
    segment of another fiber of ``max(0, r_f + r_g + gap - distance)``, and
    ``clearance (len(which),)``: the smallest ``distance - (r_f + r_g + gap)`` over the
    pairs whose midpoints are close enough for the segments to touch (``inf`` where there
    are none). ``mids`` and the hash ``start, seg, fib, dat`` (``segment_hash``) may be a
    snapshot from which every fiber ``f`` has moved at most ``slack_f``; ``pad[f]`` is
    ``r_f + s_f / 2 + slack_f``, ``s_f`` its longest segment.
    """
    points = _rows(points, "points")
    n = points.shape[0]
    mids = _rows(mids, "mids", n)
    offsets, nf, _ = _offsets(offsets, n)
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, n, nf)
    radii = _vec(radii, "radii", nf)
    which = _index(which, "which")
    _below(which, nf, "which", "fibers")
    overlap = np.empty(which.shape[0])  # the kernel writes every entry
    clearance = np.empty(which.shape[0])
    _core.contact_overlap_state(points, mids, offsets, *hsh, radii, float(gap), which, overlap,
                                clearance, SERIAL_VERTICES,
                                _threads_for(n, SERIAL_VERTICES))  # fmt: skip
    return overlap, clearance


def pose_overlap(qpoints, qoffsets, qfiber, points, start, seg, fib, dat, lo, cell, dims, pad,
                 radii, gap, ignore):  # fmt: skip
    """Overlap of candidate poses ``qpoints`` (fibers ``qoffsets``, each a pose of fiber
    ``qfiber[t]``) with the fibers hashed from ``points``, leaving out those flagged in
    ``ignore``: ``(len(qoffsets) - 1,)``, the sum over pairs of segments of
    ``max(0, r + r_g + gap - distance)``. The hash is of ``points`` (``pad = r + s / 2``).
    """
    qpoints = _rows(qpoints, "qpoints")
    qoffsets, m, _ = _offsets(qoffsets, qpoints.shape[0], "qoffsets")
    points = _rows(points, "points")
    radii = _vec(radii, "radii")
    nf = radii.shape[0]
    qfiber = _index(qfiber, "qfiber", m)
    _below(qfiber, nf, "qfiber", "fibers")
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, points.shape[0], nf)
    ignore = _vec(ignore, "ignore", nf, _BOOL)
    out = np.empty(m)  # the kernel writes every entry
    _core.contact_pose_overlap(qpoints, qoffsets, qfiber, points, *hsh, radii, float(gap), ignore,
                               out, SERIAL_VERTICES,
                               _threads_for(qpoints.shape[0], SERIAL_VERTICES))  # fmt: skip
    return out


def conflict_graph(which, points, mids, offsets, start, seg, fib, dat, lo, cell, dims, pad, radii,
                   gap, active):  # fmt: skip
    """The graph of overlapping active fibers, as CSR: ``nb[head[t]:head[t + 1]]`` are the
    active fibers that overlap ``which[t]``, each once, in the order found. Returns
    ``(head, nb)``."""
    points = _rows(points, "points")
    n = points.shape[0]
    mids = _rows(mids, "mids", n)
    offsets, nf, _ = _offsets(offsets, n)
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, n, nf)
    radii = _vec(radii, "radii", nf)
    active = _vec(active, "active", nf, _BOOL)
    which = _index(which, "which")
    _below(which, nf, "which", "fibers")
    return _core.contact_conflict_graph(which, points, mids, offsets, *hsh, radii, float(gap),
                                        active, SERIAL_VERTICES,
                                        _threads_for(n, SERIAL_VERTICES))  # fmt: skip


def independent_set(which, head, nb, rank, nf):
    """Greedy maximal independent set of the conflict graph, visiting fibers in the order
    ``rank`` (indices into ``which``). Serial, so it is fixed. Returns ``(F,)`` bool."""
    nf = int(nf)
    if nf < 0:
        raise ValueError(f"nf is {nf}; it must be >= 0")
    which = _index(which, "which")
    m = which.shape[0]
    _below(which, nf, "which", "fibers")
    head = _index(head, "head", m + 1)
    nb = _index(nb, "nb")
    _below(head, nb.shape[0] + 1, "head", "rows of nb")
    _below(nb, nf, "nb", "fibers")
    rank = _index(rank, "rank")
    _below(rank, m, "rank", "indices into which")
    chosen = np.zeros(nf, _BOOL)
    _core.contact_independent_set(which, head, nb, rank, chosen)
    return chosen


def sweep(points, mids, offsets, fibers, block_start, colour_start, mid_index, steps,
          rot_steps, margins, must_fit, reach, start, seg, fib, dat, lo, cell, dims, pad, radii,
          gap, values, origin, h, k_moves, dirty, spin=None):  # fmt: skip
    """One round of moves, Gauss–Seidel: each fiber in ``fibers`` moves in turn against
    the others where they are at that moment.

    ``fibers`` lists the fibers to move block after block, ``block_start`` delimits the
    blocks and ``colour_start`` groups the blocks by colour. Colours run one after the
    other; the blocks of one colour run in parallel, each on one thread, its fibers in
    the listed order. Blocks of one colour lie so far apart that no fiber of one can reach
    a fiber of another, so the result does not depend on the number of threads (the
    caller builds them so: ``contact._Pass.blocks``). ``mids`` and the hash are the
    snapshot at the start of the round, with ``pad = r + s / 2 + reach``. Returns
    ``moves (len(fibers),)``; ``dirty`` flags the fibers whose overlap may have changed.
    ``points`` and ``dirty`` change in place (C-contiguous float64 and bool).

    Each fiber moves by the 12-move search (translate by ``±step`` along x, y, z; rotate
    by ``±rot_step`` about x, y, z through its middle vertex), up to ``k_moves`` moves,
    with the objective ``(P, C)`` compared in order: least penalty P (overlap with the
    pairs within reach plus, where the fiber must fit, protrusion), then the paper's
    largest ``C = -sum sdf``. As in the paper the best move is taken even when it is worse
    than staying. A fiber that moved is flagged in ``dirty``, and so is every fiber it
    could have touched on the way. ``spin (F, 3)``, where given: a fiber with a unit row
    turns only about that axis, its own (``kernels.fit.spin_axes``).
    """
    n = points.shape[0] if isinstance(points, np.ndarray) and points.ndim == 2 else -1
    _inplace(points, "points", _F64, (n, 3))
    mids = _rows(mids, "mids", n)
    offsets, nf, counts = _offsets(offsets, n)
    fibers = _index(fibers, "fibers")
    _below(fibers, nf, "fibers", "fibers")
    block_start = _index(block_start, "block_start")
    _below(block_start, fibers.shape[0] + 1, "block_start", "rows of fibers")
    colour_start = _index(colour_start, "colour_start")
    _below(colour_start, max(block_start.shape[0], 1), "colour_start", "blocks")
    if (block_start.shape[0] > 1 and np.diff(block_start).min() < 0) or (
        colour_start.shape[0] > 1 and np.diff(colour_start).min() < 0
    ):
        raise ValueError("block_start and colour_start must not decrease")
    mid_index = _mid_index(mid_index, counts)
    steps = _vec(steps, "steps", nf)
    rot_steps = _vec(rot_steps, "rot_steps", nf)
    margins = _vec(margins, "margins", nf)
    must_fit = _vec(must_fit, "must_fit", nf, _BOOL)
    reach = _vec(reach, "reach", nf)
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, n, nf)
    radii = _vec(radii, "radii", nf)
    values, origin, h = _grid_args(values, origin, h)
    _inplace(dirty, "dirty", _BOOL, (nf,))
    moves = np.zeros(fibers.shape[0], np.int64)
    _core.contact_sweep(points, mids, offsets, fibers, block_start, colour_start, mid_index,
                        steps, rot_steps, margins, must_fit, reach, *hsh, radii, float(gap),
                        values, origin, h, int(k_moves), spin_axes(spin, nf), dirty, moves,
                        SERIAL_VERTICES,
                        _threads_for(n, SERIAL_VERTICES))  # fmt: skip
    return moves


def protrusion(points, offsets, which, margins, values, origin, h):
    """``(len(which),)``: sum over each fiber's vertices of ``max(0, sdf + margin)``."""
    points = _rows(points, "points")
    offsets, nf, _ = _offsets(offsets, points.shape[0])
    which = _index(which, "which")
    _below(which, nf, "which", "fibers")
    margins = _vec(margins, "margins", nf)
    values, origin, h = _grid_args(values, origin, h)
    out = np.empty(which.shape[0])  # the kernel writes every entry
    _core.contact_protrusion(
        points,
        offsets,
        which,
        margins,
        values,
        origin,
        h,
        out,
        SERIAL_SAMPLES,
        _threads_for(points.shape[0], SERIAL_SAMPLES),
    )
    return out


def relax_step(points, out, offsets, mid_index, which, mids, start, seg, fib, dat, lo, cell,
               dims, pad, radii, scale, gap, extra, margins, must_fit, values, origin, h, cap,
               damping, depth, touched, hit, spin=None):  # fmt: skip
    """One collective rigid step of the fibers ``which`` (Jacobi: all against the same
    positions ``points``; each writes only its own vertices of ``out``).

    Every pair of segments closer than the clearance ``scale (r_f + r_g) + gap + extra``
    is a contact that should open by half its depth (the other fiber moves the other
    half); every vertex of a fiber that must fit whose ``sdf + margin + extra`` is above
    0 should move in by that much along the grid's gradient. The fiber takes the rigid
    step (a translation and a small rotation about its middle vertex) that does this in
    the least-squares sense (the 6 x 6 normal equations, damped), times ``damping``, and
    at most ``cap[f]`` at any vertex. ``depth[t]`` gets the sum of the squared depths
    of ``which[t]`` before the step, ``touched[t]`` whether a contact or protrusion
    counted without ``extra``, i.e. whether it really overlaps or sticks out. ``hit``
    flags every fiber in a contact (both of its fibers; only ever set to True, so that
    threads that set one flag agree): the fibers the next step needs to look at.
    ``out``, ``depth``, ``touched`` and ``hit`` are written in place. A fiber with a unit
    row of ``spin (F, 3)`` turns only about that axis (its own): the step's rotation is
    projected on it.
    """
    points = _rows(points, "points")
    n = points.shape[0]
    _inplace(out, "out", _F64, (n, 3))
    if np.may_share_memory(out, points):
        raise ValueError("out must not share memory with points (every fiber reads points)")
    offsets, nf, counts = _offsets(offsets, n)
    mid_index = _mid_index(mid_index, counts)
    which = _index(which, "which")
    m = which.shape[0]
    _below(which, nf, "which", "fibers")
    mids = _rows(mids, "mids", n)
    hsh = _hash(start, seg, fib, dat, lo, cell, dims, pad, n, nf)
    radii = _vec(radii, "radii", nf)
    margins = _vec(margins, "margins", nf)
    must_fit = _vec(must_fit, "must_fit", nf, _BOOL)
    values, origin, h = _grid_args(values, origin, h)
    cap = _vec(cap, "cap", nf)
    _inplace(depth, "depth", _F64, (m,))
    _inplace(touched, "touched", _BOOL, (m,))
    _inplace(hit, "hit", _BOOL, (nf,))
    _core.contact_relax_step(points, out, offsets, mid_index, which, mids, *hsh, radii,
                             float(scale), float(gap), float(extra), margins, must_fit, values,
                             origin, h, cap, float(damping), spin_axes(spin, nf), depth,
                             touched, hit,
                             SERIAL_VERTICES, _threads_for(n, SERIAL_VERTICES))  # fmt: skip
