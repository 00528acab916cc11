"""Every compiled kernel: arrays and scalars in, arrays out, no checks.

The public functions in ``sdf.py``, ``place.py`` and ``fit.py`` validate their input and
call these. ``tests/reference.py`` holds a plain numpy version of each for the tests.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from . import _core, _threads


@njit(cache=True, inline="always")
def _grid(values, origin, h):
    """The grid as ``_trilinear`` reads it: ``values (nx, ny, nz)`` C-ordered, flattened,
    with its shape, origin, ``1 / h`` and ``h``. Made once a kernel (or a pose), not once a
    sample."""
    nx, ny, nz = values.shape
    return (values.reshape(values.size), nx, ny, nz, origin[0], origin[1], origin[2],
            1.0 / h, h)  # fmt: skip


@njit(cache=True)
def _trilinear(sdf, x, y, z):
    """Trilinear sample of a node grid ``sdf = _grid(...)``; outside it, the boundary value
    plus the distance to the grid box, so the value keeps growing away from the shape
    (SPEC §3)."""
    v, nx, ny, nz, ox, oy, oz, inv_h, h = sdf
    gx = (x - ox) * inv_h
    gy = (y - oy) * inv_h
    gz = (z - oz) * inv_h
    ext = 0.0
    hx = nx - 1.0
    hy = ny - 1.0
    hz = nz - 1.0
    if gx < 0.0 or gx > hx or gy < 0.0 or gy > hy or gz < 0.0 or gz > hz:
        cx = min(max(gx, 0.0), hx)
        cy = min(max(gy, 0.0), hy)
        cz = min(max(gz, 0.0), hz)
        ext = h * math.sqrt((gx - cx) ** 2 + (gy - cy) ** 2 + (gz - cz) ** 2)
        gx, gy, gz = cx, cy, cz
    i = min(int(gx), nx - 2)
    j = min(int(gy), ny - 2)
    k = min(int(gz), nz - 2)
    fx = gx - i
    fy = gy - j
    fz = gz - k
    # The eight corners by their offsets from one flat index (the fit's inner loop).
    sx = ny * nz
    b = (i * ny + j) * nz + k
    c00 = v[b] * (1.0 - fx) + v[b + sx] * fx
    c10 = v[b + nz] * (1.0 - fx) + v[b + sx + nz] * fx
    c01 = v[b + 1] * (1.0 - fx) + v[b + sx + 1] * fx
    c11 = v[b + nz + 1] * (1.0 - fx) + v[b + sx + nz + 1] * fx
    c0 = c00 * (1.0 - fy) + c10 * fy
    c1 = c01 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz + ext


#: Below this many points a kernel runs on one thread: waking the pool costs more than it
#: saves, and on a busy machine a parallel run waits for its slowest thread.
SERIAL_BELOW = 1 << 18


def _grid_args(values, origin, h):
    """The grid as the compiled kernels read it: ``values`` C-contiguous float32 or float64,
    ``origin (3,)`` float64, ``h`` a float."""
    if values.dtype not in (np.float32, np.float64):
        values = values.astype(np.float64)
    values = np.ascontiguousarray(values)
    origin = np.ascontiguousarray(origin, np.float64).reshape(3)
    if values.ndim != 3 or min(values.shape) < 2:
        raise ValueError(
            f"grid values have shape {values.shape}; (nx, ny, nz), each >= 2, is required"
        )
    return values, origin, float(h)


def _rows3(points):
    """``points`` as C-contiguous float64 ``(N, 3)``."""
    points = np.ascontiguousarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points have shape {points.shape}; (N, 3) is required")
    return points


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
    (sorted indices; else an empty array)."""
    nf = offsets.shape[0] - 1
    worst = np.empty(nf)
    inside = np.empty(nf, np.int64)
    mask = np.empty(points.shape[0] if near >= 0 else 0, np.bool_)
    pick = np.zeros(0, np.int64) if pick is None else pick
    picked = np.empty(pick.shape[0])
    serial_below = SERIAL_BELOW * nf // max(points.shape[0], 1)  # fibers of that many points
    in_threads(_worst_range, nf, serial_below, values, origin, h, points, offsets, margins,
               float(near), pick, worst, inside, mask, picked)  # fmt: skip
    return worst, inside, mask, picked


@njit(cache=True, nogil=True)
def _worst_range(lo, hi, values, origin, h, points, offsets, margins, near, pick, worst, inside,
                 mask, picked):  # fmt: skip
    sdf = _grid(values, origin, h)
    keep = mask.shape[0] > 0
    j = np.searchsorted(pick, offsets[lo])  # the first picked vertex of these fibers
    for f in range(lo, hi):
        w = -np.inf
        c = 0
        for p in range(offsets[f], offsets[f + 1]):
            d = _trilinear(sdf, points[p, 0], points[p, 1], points[p, 2])
            if d <= 0.0:
                c += 1
            if d + margins[f] > w:
                w = d + margins[f]
            if keep:
                mask[p] = abs(d) <= near
            if j < pick.shape[0] and pick[j] == p:
                picked[j] = d
                j += 1
        worst[f] = w
        inside[f] = c


@njit(cache=True)
def _score(sdf, cx, cy, cz, r, n, margin):
    """Objective of one pose: ``C = -sum sdf``, the largest sdf, and how many vertices
    are inside by ``margin``."""
    total = 0.0
    worst = -1e300
    inside = 0
    for i in range(n):
        d = _trilinear(sdf, cx + r[i, 0], cy + r[i, 1], cz + r[i, 2])
        total -= d
        if d > worst:
            worst = d
        if d <= -margin:
            inside += 1
    return total, worst, inside


@njit(cache=True, inline="always")
def _translated(cx, cy, cz, m, step):
    """The centre after translation move ``m`` (0 to 5: +x, -x, +y, -y, +z, -z) by
    ``step``."""
    d = step if m % 2 == 0 else -step
    axis = m // 2
    return (cx + d if axis == 0 else cx, cy + d if axis == 1 else cy,
            cz + d if axis == 2 else cz)  # fmt: skip


@njit(cache=True)
def _rotate_into(r, out, n, axis, c, s):
    """``out = Rot_axis(angle) @ r`` for every row, with ``c, s`` the angle's cos and sin."""
    for i in range(n):
        x, y, z = r[i, 0], r[i, 1], r[i, 2]
        if axis == 0:
            out[i, 0] = x
            out[i, 1] = c * y - s * z
            out[i, 2] = s * y + c * z
        elif axis == 1:
            out[i, 0] = c * x + s * z
            out[i, 1] = y
            out[i, 2] = -s * x + c * z
        else:
            out[i, 0] = c * x - s * y
            out[i, 1] = s * x + c * y
            out[i, 2] = z


@njit(cache=True)
def _copy_rows(src, dst, n):
    """``dst[:n] = src[:n]`` for ``(., 3)`` arrays, written out: numba's slice assignment
    compiles a formatted shape-mismatch error, seconds of a first run's compilation."""
    for i in range(n):
        dst[i, 0] = src[i, 0]
        dst[i, 1] = src[i, 1]
        dst[i, 2] = src[i, 2]


@njit(cache=True)
def _rotate_matrix(R, axis, c, s):
    """``Rot_axis(angle) @ R`` as a new 3x3 matrix."""
    out = np.empty((3, 3))
    for col in range(3):
        x, y, z = R[0, col], R[1, col], R[2, col]
        if axis == 0:
            out[0, col] = x
            out[1, col] = c * y - s * z
            out[2, col] = s * y + c * z
        elif axis == 1:
            out[0, col] = c * x + s * z
            out[1, col] = y
            out[2, col] = -s * x + c * z
        else:
            out[0, col] = c * x - s * y
            out[1, col] = s * x + c * y
            out[2, col] = z
    return out


#: A coarse level of the schedule multiplies the rotation step as it does the translation
#: step, but turns by at most this many radians a move (never less than the fine step):
#: beyond it a coarse turn swings a fiber's ends by more than its half length.
COARSE_ROT_STEP_MAX = 0.5


@njit(cache=True)
def _fit_one(
    points, s, e, mid, step, rot_step, margin, values, origin, h, max_moves, levels, hist, f
):
    """Greedy 12-move search for one fiber (paper §3.2.2); updates ``points[s:e]``.

    The search runs once per entry of ``levels``, with the steps multiplied by it (a
    coarse-to-fine schedule; ``levels = [1.0]`` is the paper's search). Each level stops
    when the fiber fits, or its best move would return it to a pose already had at that
    level (the paper's rule); a coarse level also stops once the fiber is within a finest
    step of fitting. When a coarse level's move makes the fiber fit, the fiber backs out
    the way it came, a finest step at a time, while it still fits. Returns
    ``(moves, status)``: status 0 fits, 1 stopped on a repeated pose, 2 hit the cap.
    """
    n = e - s
    sdf = _grid(values, origin, h)
    cx, cy, cz = points[s + mid, 0], points[s + mid, 1], points[s + mid, 2]
    q = np.empty((n, 3))
    for i in range(n):
        q[i, 0] = points[s + i, 0] - cx
        q[i, 1] = points[s + i, 1] - cy
        q[i, 2] = points[s + i, 2] - cz
    total, worst, inside = _score(sdf, cx, cy, cz, q, n, margin)
    H = hist.shape[1]
    if H > 0:
        hist[f, 0] = inside
    if worst <= -margin:
        for k in range(1, H):
            hist[f, k] = inside
        return 0, 0
    R = np.zeros((3, 3))
    R[0, 0] = R[1, 1] = R[2, 2] = 1.0
    r = np.empty((n, 3))
    _copy_rows(q, r, n)
    rc = np.empty((n, 3))
    cand = np.empty((n, 3))
    best_r = np.empty((n, 3))
    cap = 64
    seen_c = np.empty((cap, 3))
    seen_R = np.empty((cap, 9))
    moves = 0
    status = 2
    last = levels.shape[0] - 1
    fstep = step * levels[last]
    frot = rot_step * levels[last]
    for level in range(levels.shape[0]):
        lstep = step * levels[level]
        lrot = rot_step * levels[level]
        if levels[level] > 1.0:
            lrot = max(rot_step, min(lrot, COARSE_ROT_STEP_MAX))
        cs, sn = math.cos(lrot), math.sin(lrot)
        tol_c = 1e-3 * lstep
        tol_R = 1e-3 * lrot
        # Poses are remembered per level: each level has its own lattice of moves.
        seen_c[0, 0], seen_c[0, 1], seen_c[0, 2] = cx, cy, cz
        flat = R.ravel()
        for a in range(9):
            seen_R[0, a] = flat[a]
        n_seen = 1
        status = 2
        while moves < max_moves:
            # Within a finest step of fitting, a coarse level hands over: the last approach
            # to the surface is the paper's fine search, so fibers reach into thin parts
            # that a coarse move would jump past (the outline of the dragon's claws).
            if level < last and worst + margin < fstep:
                break
            best = -1e300
            best_move = -1
            best_worst = 0.0
            best_inside = 0
            # Six translations: +-step along x, y, z.
            for m in range(6):
                tx, ty, tz = _translated(cx, cy, cz, m, lstep)
                t_, w_, in_ = _score(sdf, tx, ty, tz, r, n, margin)
                if t_ > best:
                    best, best_move, best_worst, best_inside = t_, m, w_, in_
            # Six rotations: +-rot_step about x, y, z through the middle vertex.
            for m in range(6, 12):
                axis = (m - 6) // 2
                sign = 1.0 if m % 2 == 0 else -1.0
                _rotate_into(r, cand, n, axis, cs, sign * sn)
                t_, w_, in_ = _score(sdf, cx, cy, cz, cand, n, margin)
                if t_ > best:
                    best, best_move, best_worst, best_inside = t_, m, w_, in_
                    _copy_rows(cand, best_r, n)
            # The pose the best move leads to.
            ncx, ncy, ncz = cx, cy, cz
            if best_move < 6:
                ncx, ncy, ncz = _translated(cx, cy, cz, best_move, lstep)
                nR = R
            else:
                axis = (best_move - 6) // 2
                sign = 1.0 if best_move % 2 == 0 else -1.0
                nR = _rotate_matrix(R, axis, cs, sign * sn)
            # The paper's rule: a move back to a pose already had means it can never fit.
            repeated = False
            nflat = nR.ravel()
            for k in range(n_seen):
                if (
                    abs(seen_c[k, 0] - ncx) < tol_c
                    and abs(seen_c[k, 1] - ncy) < tol_c
                    and abs(seen_c[k, 2] - ncz) < tol_c
                ):
                    same = True
                    for a in range(9):
                        if abs(seen_R[k, a] - nflat[a]) > tol_R:
                            same = False
                            break
                    if same:
                        repeated = True
                        break
            if repeated:
                status = 1
                break
            cx, cy, cz = ncx, ncy, ncz
            if best_move >= 6:
                R = nR
                _copy_rows(best_r, rc, n)
                r, rc = rc, r
            moves += 1
            if n_seen == cap:
                cap *= 2
                grown_c = np.empty((cap, 3))
                grown_R = np.empty((cap, 9))
                for k in range(n_seen):
                    for a in range(3):
                        grown_c[k, a] = seen_c[k, a]
                    for a in range(9):
                        grown_R[k, a] = seen_R[k, a]
                seen_c, seen_R = grown_c, grown_R
            seen_c[n_seen, 0], seen_c[n_seen, 1], seen_c[n_seen, 2] = cx, cy, cz
            flat = R.ravel()
            for a in range(9):
                seen_R[n_seen, a] = flat[a]
            n_seen += 1
            inside = best_inside
            worst = best_worst
            if best_worst <= -margin:
                status = 0
                if level < last:
                    # A coarse move brought it inside, up to a coarse step deep: back it
                    # out the way it came, a fine step at a time, while it stays inside,
                    # so it stops within a fine step of the surface as the paper's search
                    # does (the aggregate keeps the shape's outline). One pose is read a
                    # step, not twelve.
                    if best_move < 6:
                        axis = best_move // 2
                        back = -fstep if best_move % 2 == 0 else fstep
                        for _ in range(int(lstep / fstep + 0.5) - 1):
                            tx = cx + back if axis == 0 else cx
                            ty = cy + back if axis == 1 else cy
                            tz = cz + back if axis == 2 else cz
                            t_, w_, in_ = _score(sdf, tx, ty, tz, r,
                                                 n, margin)  # fmt: skip
                            if w_ > -margin:
                                break
                            cx, cy, cz, inside = tx, ty, tz, in_
                    else:
                        axis = (best_move - 6) // 2
                        sign = 1.0 if best_move % 2 == 0 else -1.0
                        fc, fs = math.cos(frot), -sign * math.sin(frot)
                        for _ in range(int(lrot / frot + 0.5) - 1):
                            _rotate_into(r, cand, n, axis, fc, fs)
                            t_, w_, in_ = _score(sdf, cx, cy, cz,
                                                 cand, n, margin)  # fmt: skip
                            if w_ > -margin:
                                break
                            _copy_rows(cand, r, n)
                            R = _rotate_matrix(R, axis, fc, fs)
                            inside = in_
            if moves < H:
                hist[f, moves] = inside
            if status == 0:
                break
        if status == 0 or moves >= max_moves:
            break
    for k in range(moves + 1, H):
        hist[f, k] = inside
    for i in range(n):
        points[s + i, 0] = cx + r[i, 0]
        points[s + i, 1] = cy + r[i, 1]
        points[s + i, 2] = cz + r[i, 2]
    return moves, status


#: Fewer fibers than this are fitted on one thread (the re-placement rounds).
SERIAL_FIBERS_BELOW = 256


def fit_fibers(points, offsets, which, *rest):
    """Fit the fibers listed in ``which``, each one independently, on ``threads()``
    threads.

    ``rest`` is ``mids, steps, rot_steps, margins, values, origin, h, max_moves, levels,
    hist`` (see ``_fit_one``). ``points (V, 3)`` is updated in place. Returns
    ``moves (len(which),)`` and ``status (len(which),)``; ``hist (len(which), H)`` receives
    the inside count after each move (H may be 0).
    """
    m = which.shape[0]
    moves = np.zeros(m, np.int64)
    status = np.zeros(m, np.int8)
    in_threads(_fit_range, m, SERIAL_FIBERS_BELOW, points, offsets, which, *rest, moves, status)
    return moves, status


@njit(cache=True, nogil=True)
def _fit_range(
    lo,
    hi,
    points,
    offsets,
    which,
    mids,
    steps,
    rot_steps,
    margins,
    values,
    origin,
    h,
    max_moves,
    levels,
    hist,
    moves,
    status,
):
    for t in range(lo, hi):
        f = which[t]
        mv, st = _fit_one(
            points,
            offsets[f],
            offsets[f + 1],
            mids[f],
            steps[f],
            rot_steps[f],
            margins[f],
            values,
            origin,
            h,
            max_moves,
            levels,
            hist,
            t,
        )
        moves[t] = mv
        status[t] = st


_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()
#: ``in_threads`` cuts the items into this many chunks a thread, so that a thread that
#: drew easy fibers takes more of them.
CHUNKS_PER_THREAD = 8


def _forget_pool() -> None:
    """A forked child has none of its parent's pool threads (nor their lock's holder): it
    starts its own."""
    global _pool, _pool_size, _pool_lock
    _pool, _pool_size, _pool_lock = None, 0, threading.Lock()


os.register_at_fork(after_in_child=_forget_pool)


def threads() -> int:
    """The threads a kernel uses (``_threads.threads``: ``fill(threads=)``, ``--threads``,
    ``FIBERFILL_THREADS``)."""
    return _threads.threads()


def in_threads(kernel, count, serial_below, *args):
    """Run ``kernel(lo, hi, *args)`` over the items ``0 .. count`` in contiguous chunks on
    ``threads()`` threads, the calling one among them (``CHUNKS_PER_THREAD`` chunks each,
    taken as threads come free); on the calling thread alone when ``count < serial_below``.

    The kernels are serial and release the GIL (``nogil``): one compilation each, not the
    two a ``parallel=True`` kernel costs a first run, and callers' threads (a UI, a batch
    worker) keep running while they work. Items are independent, so the result does not
    depend on the thread count. Contiguous chunks keep each thread on its own memory
    pages (interleaved items made two threads fault on the same fresh pages)."""
    global _pool, _pool_size
    n = min(threads(), count)
    if count < serial_below or n <= 1:
        kernel(0, count, *args)
        return
    with _pool_lock:  # fills may start on several threads at once (the studio, a batch)
        if _pool_size < n - 1:
            _pool = ThreadPoolExecutor(max_workers=n - 1, thread_name_prefix="fiberfill")
            _pool_size = n - 1
        pool = _pool
    edges = np.linspace(0, count, n * CHUNKS_PER_THREAD + 1).astype(np.int64).tolist()
    chunks = iter(zip(edges[:-1], edges[1:], strict=True))
    lock = threading.Lock()

    def work():
        while True:
            with lock:
                span = next(chunks, None)
            if span is None:
                return
            kernel(span[0], span[1], *args)

    helpers = [pool.submit(work) for _ in range(n - 1)]
    try:
        work()
    finally:
        for job in helpers:
            job.result()


def pose_fibers(local, offsets, mids, centers, rotations, out=None):
    """``points (V, 3)``: each fiber's local vertices rotated about its middle vertex by
    ``rotations[f]`` and moved so that the middle vertex lands on ``centers[f]``; into
    ``out`` where given, which may be ``local``."""
    out = np.empty_like(local) if out is None else out
    count = offsets.shape[0] - 1
    serial_below = SERIAL_BELOW * count // max(local.shape[0], 1)  # fibers of that many points
    in_threads(_pose_range, count, serial_below, local, offsets, mids, centers, rotations, out)
    return out


@njit(cache=True, nogil=True)
def _pose_range(lo, hi, local, offsets, mids, centers, rotations, out):
    for f in range(lo, hi):
        _pose_one(local, offsets, mids, centers, rotations, out, f)


@njit(cache=True)
def _pose_one(local, offsets, mids, centers, rotations, out, f):
    s = offsets[f]
    m = s + mids[f]
    mx, my, mz = local[m, 0], local[m, 1], local[m, 2]
    R = rotations[f]
    for v in range(s, offsets[f + 1]):
        x, y, z = local[v, 0] - mx, local[v, 1] - my, local[v, 2] - mz
        out[v, 0] = centers[f, 0] + R[0, 0] * x + R[0, 1] * y + R[0, 2] * z
        out[v, 1] = centers[f, 1] + R[1, 0] * x + R[1, 1] * y + R[1, 2] * z
        out[v, 2] = centers[f, 2] + R[2, 0] * x + R[2, 1] * y + R[2, 2] * z


def crimp_polylines(theta, phi, seg, n):
    """Fibers in their local frames, ``(F * n, 3)``: vertex 0 at the origin, first segment
    on +y, then at joint j the frame turns by ``R_y(phi[f, j]) R_z(theta[f, j])`` (radians)
    and the next vertex is one segment ``seg[f]`` along the frame's y axis."""
    out = np.zeros((theta.shape[0] * n, 3))
    # On one thread below SERIAL_BELOW vertices: 2048 fibers of 31 vertices take 1.4 ms
    # alone and up to 16 ms on two threads of a busy 2-core machine (waiting for the
    # descheduled one).
    in_threads(_crimp_range, theta.shape[0], SERIAL_BELOW // max(n, 1), theta, phi, seg, n, out)
    return out


@njit(cache=True, nogil=True)
def _crimp_range(lo, hi, theta, phi, seg, n, out):
    for f in range(lo, hi):
        # The frame's columns: x, y (the segment direction), z.
        a0, a1, a2 = 1.0, 0.0, 0.0
        b0, b1, b2 = 0.0, 1.0, 0.0
        c0, c1, c2 = 0.0, 0.0, 1.0
        base = f * n
        s = seg[f]
        out[base + 1, 1] = s
        for j in range(n - 2):
            ct, st = math.cos(theta[f, j]), math.sin(theta[f, j])
            cp, sp = math.cos(phi[f, j]), math.sin(phi[f, j])
            # M = R_y(phi) R_z(theta); new columns = F @ M[:, k].
            m00, m01, m02 = cp * ct, -cp * st, sp
            m10, m11, m12 = st, ct, 0.0
            m20, m21, m22 = -sp * ct, sp * st, cp
            na0 = a0 * m00 + b0 * m10 + c0 * m20
            na1 = a1 * m00 + b1 * m10 + c1 * m20
            na2 = a2 * m00 + b2 * m10 + c2 * m20
            nb0 = a0 * m01 + b0 * m11 + c0 * m21
            nb1 = a1 * m01 + b1 * m11 + c1 * m21
            nb2 = a2 * m01 + b2 * m11 + c2 * m21
            nc0 = a0 * m02 + b0 * m12 + c0 * m22
            nc1 = a1 * m02 + b1 * m12 + c1 * m22
            nc2 = a2 * m02 + b2 * m12 + c2 * m22
            a0, a1, a2, b0, b1, b2, c0, c1, c2 = na0, na1, na2, nb0, nb1, nb2, nc0, nc1, nc2
            v = base + j + 2
            out[v, 0] = out[v - 1, 0] + s * b0
            out[v, 1] = out[v - 1, 1] + s * b1
            out[v, 2] = out[v - 1, 2] + s * b2


@njit(cache=True)
def _cell_sort(points, lo, inv_cell, dims):
    """Counting sort of ``points (N, 3)`` into cells: ``(start (C + 1,), order (N,))``."""
    n = points.shape[0]
    ncell = dims[0] * dims[1] * dims[2]
    key = np.empty(n, np.int64)
    start = np.zeros(ncell + 1, np.int64)
    for p in range(n):
        i = min(max(int((points[p, 0] - lo[0]) * inv_cell), 0), dims[0] - 1)
        j = min(max(int((points[p, 1] - lo[1]) * inv_cell), 0), dims[1] - 1)
        k = min(max(int((points[p, 2] - lo[2]) * inv_cell), 0), dims[2] - 1)
        key[p] = (i * dims[1] + j) * dims[2] + k
        start[key[p] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for p in range(n):
        order[fill[key[p]]] = p
        fill[key[p]] += 1
    return start, order


def covered(points, queries, distance):
    """``(Q,) bool``: whether some row of ``points (N, 3)`` lies within ``distance`` of each
    row of ``queries (Q, 3)``, through a uniform hash of the points in cells of that size
    (a query reads its 27 neighbouring cells)."""
    q = queries.shape[0]
    out = np.zeros(q, np.bool_)
    if points.shape[0] == 0 or q == 0:
        return out
    lo, dims, start, order = _hash_points(points, queries, distance)
    in_threads(_covered_range, q, 1 << 14, points, queries, distance, lo, dims, start, order,
               out)  # fmt: skip
    return out


@njit(cache=True)
def _hash_points(points, queries, distance):
    """The cell hash ``covered`` reads: ``lo, dims`` of cells of side ``distance`` over
    both point sets' box, and ``_cell_sort``'s ``start, order`` of ``points``."""
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = hi[a] = points[0, a]
    for rows in (points, queries):
        for p in range(rows.shape[0]):
            for a in range(3):
                lo[a] = min(lo[a], rows[p, a])
                hi[a] = max(hi[a], rows[p, a])
    for a in range(3):
        lo[a] -= distance
        hi[a] += distance
    inv = 1.0 / distance
    dims = np.empty(3, np.int64)
    for a in range(3):
        dims[a] = max(1, int((hi[a] - lo[a]) * inv) + 1)
    start, order = _cell_sort(points, lo, inv, dims)
    return lo, dims, start, order


@njit(cache=True, nogil=True)
def _covered_range(a, b, points, queries, distance, lo, dims, start, order, out):
    inv = 1.0 / distance
    d2 = distance * distance
    for t in range(a, b):
        ci = int((queries[t, 0] - lo[0]) * inv)
        cj = int((queries[t, 1] - lo[1]) * inv)
        ck = int((queries[t, 2] - lo[2]) * inv)
        hit = False
        for i in range(max(ci - 1, 0), min(ci + 2, dims[0])):
            for j in range(max(cj - 1, 0), min(cj + 2, dims[1])):
                for k in range(max(ck - 1, 0), min(ck + 2, dims[2])):
                    c = (i * dims[1] + j) * dims[2] + k
                    for u in range(start[c], start[c + 1]):
                        p = order[u]
                        dx = points[p, 0] - queries[t, 0]
                        dy = points[p, 1] - queries[t, 1]
                        dz = points[p, 2] - queries[t, 2]
                        if dx * dx + dy * dy + dz * dz <= d2:
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    break
        out[t] = hit


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels a fill uses, on tiny inputs, once
    per process, so that the timings of a fill measure the method, not the first call's
    compilation."""
    global _warm
    if _warm:
        return
    values = np.zeros((2, 2, 2), np.float32) - 1.0
    origin = np.zeros(3)
    pts = np.zeros((3, 3))
    pts[:, 1] = (0.0, 0.5, 1.0)
    offsets = np.array([0, 3], np.int64)
    one = np.ones(1)
    sample_grid(values, origin, 1.0, pts)
    fiber_worst(values, origin, 1.0, pts, offsets, one, 0.0)
    pose_fibers(pts, offsets, np.ones(1, np.int64), np.zeros((1, 3)), np.eye(3)[None])
    fit_fibers(
        pts.copy(),
        offsets,
        np.zeros(1, np.int64),
        np.ones(1, np.int64),
        one,
        one,
        one * 0.0,
        values,
        origin,
        1.0,
        1,
        one,
        np.zeros((1, 1), np.int32),
    )
    crimp_polylines(np.zeros((1, 1)), np.zeros((1, 1)), one, 3)
    covered(pts, pts, 1.0)  # the measures' surface coverage
    _warm = True
