# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
# cython: language_level=3
"""fiberfill's fit kernel (numba ``_kernels.fit_fibers`` and its helpers ``_fit_range``,
``_fit_one``, ``_score``, ``_trilinear``, ``_translated``, ``_rotate_into``,
``_rotate_matrix``, ``_copy_rows``) in Cython, a prototype for the choice of compiled core.

Bit-identical to numba: the same operations in the same order, built with
``-ffp-contract=off`` and without fast-math (meson.build). The grid may be float32 or
float64 (a fused type). Inner helpers take raw pointers into the typed memoryviews (as the
C++ port does): a memoryview argument would cost an atomic reference count a call in the
inner loop, and the scratch arrays are malloc'd in ``nogil`` code anyway.

Threads: ``fit_fibers(..., threads=n)`` runs the fibers on ``n`` OpenMP threads
(``prange`` over ``n * 8`` contiguous chunks taken dynamically, the chunking of numba's
``in_threads`` and of the C++ ``parallel_for``); ``fit_range(lo, hi, ...)`` releases the
GIL, so a caller's Python threads can also share the fibers out, as numba's ``in_threads``
does. Fibers are independent, so the result does not depend on the thread count.
"""

cimport cython
from cython.parallel cimport prange
from libc.math cimport cos, fabs, sin, sqrt
from libc.stdint cimport int8_t, int32_t, int64_t
from libc.stdlib cimport free, malloc, realloc

import numpy as np

ctypedef fused real:
    float
    double

#: Fewer fibers than this are fitted on one thread (numba's SERIAL_FIBERS_BELOW).
SERIAL_FIBERS_BELOW = 256
cdef Py_ssize_t _SERIAL_FIBERS_BELOW = 256
cdef Py_ssize_t CHUNKS_PER_THREAD = 8
#: A coarse level turns by at most this many radians a move (numba's COARSE_ROT_STEP_MAX).
cdef double COARSE_ROT_STEP_MAX = 0.5


cdef struct Grid:
    Py_ssize_t nx, ny, nz
    double ox, oy, oz, inv_h, h


cdef inline double _trilinear(const real* v, const Grid* g, double x, double y,
                              double z) noexcept nogil:
    """Trilinear sample; outside the grid the boundary value plus the distance to the box."""
    cdef double gx = (x - g.ox) * g.inv_h
    cdef double gy = (y - g.oy) * g.inv_h
    cdef double gz = (z - g.oz) * g.inv_h
    cdef double ext = 0.0
    cdef double hx = <double>g.nx - 1.0
    cdef double hy = <double>g.ny - 1.0
    cdef double hz = <double>g.nz - 1.0
    cdef double cx, cy, cz, dx, dy, dz
    if gx < 0.0 or gx > hx or gy < 0.0 or gy > hy or gz < 0.0 or gz > hz:
        cx = min(max(gx, 0.0), hx)
        cy = min(max(gy, 0.0), hy)
        cz = min(max(gz, 0.0), hz)
        dx = gx - cx
        dy = gy - cy
        dz = gz - cz
        ext = g.h * sqrt(dx * dx + dy * dy + dz * dz)
        gx = cx
        gy = cy
        gz = cz
    cdef Py_ssize_t i = min(<Py_ssize_t>gx, g.nx - 2)
    cdef Py_ssize_t j = min(<Py_ssize_t>gy, g.ny - 2)
    cdef Py_ssize_t k = min(<Py_ssize_t>gz, g.nz - 2)
    cdef double fx = gx - <double>i
    cdef double fy = gy - <double>j
    cdef double fz = gz - <double>k
    cdef Py_ssize_t nz = g.nz
    cdef Py_ssize_t sx = g.ny * nz
    cdef Py_ssize_t b = (i * g.ny + j) * nz + k
    cdef double c00 = <double>v[b] * (1.0 - fx) + <double>v[b + sx] * fx
    cdef double c10 = <double>v[b + nz] * (1.0 - fx) + <double>v[b + sx + nz] * fx
    cdef double c01 = <double>v[b + 1] * (1.0 - fx) + <double>v[b + sx + 1] * fx
    cdef double c11 = <double>v[b + nz + 1] * (1.0 - fx) + <double>v[b + sx + nz + 1] * fx
    cdef double c0 = c00 * (1.0 - fy) + c10 * fy
    cdef double c1 = c01 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz + ext


cdef inline void _score(const real* v, const Grid* g, double cx, double cy, double cz,
                        const double* r, Py_ssize_t n, double margin, double* total_out,
                        double* worst_out, Py_ssize_t* inside_out) noexcept nogil:
    """``C = -sum sdf`` of one pose, its largest sdf, how many vertices are inside by
    ``margin``."""
    cdef double total = 0.0
    cdef double worst = -1e300
    cdef Py_ssize_t inside = 0
    cdef Py_ssize_t i
    cdef double d
    for i in range(n):
        d = _trilinear(v, g, cx + r[3 * i], cy + r[3 * i + 1], cz + r[3 * i + 2])
        total -= d
        if d > worst:
            worst = d
        if d <= -margin:
            inside += 1
    total_out[0] = total
    worst_out[0] = worst
    inside_out[0] = inside


cdef inline void _translated(double cx, double cy, double cz, Py_ssize_t m, double step,
                             double* tx, double* ty, double* tz) noexcept nogil:
    """The centre after translation move ``m`` (0 to 5: +x, -x, +y, -y, +z, -z)."""
    cdef double d = step if m % 2 == 0 else -step
    cdef Py_ssize_t axis = m // 2
    tx[0] = cx + d if axis == 0 else cx
    ty[0] = cy + d if axis == 1 else cy
    tz[0] = cz + d if axis == 2 else cz


cdef inline void _rotate_into(const double* r, double* out, Py_ssize_t n, Py_ssize_t axis,
                              double c, double s) noexcept nogil:
    """``out = Rot_axis(angle) @ r`` for every row, ``c, s`` the angle's cos and sin."""
    cdef Py_ssize_t i
    cdef double x, y, z
    for i in range(n):
        x = r[3 * i]
        y = r[3 * i + 1]
        z = r[3 * i + 2]
        if axis == 0:
            out[3 * i] = x
            out[3 * i + 1] = c * y - s * z
            out[3 * i + 2] = s * y + c * z
        elif axis == 1:
            out[3 * i] = c * x + s * z
            out[3 * i + 1] = y
            out[3 * i + 2] = -s * x + c * z
        else:
            out[3 * i] = c * x - s * y
            out[3 * i + 1] = s * x + c * y
            out[3 * i + 2] = z


cdef inline void _copy_rows(const double* src, double* dst, Py_ssize_t n) noexcept nogil:
    """``dst[:n] = src[:n]`` for ``(., 3)`` arrays."""
    cdef Py_ssize_t i
    for i in range(n):
        dst[3 * i] = src[3 * i]
        dst[3 * i + 1] = src[3 * i + 1]
        dst[3 * i + 2] = src[3 * i + 2]


cdef inline void _rotate_matrix(const double* R, double* out, Py_ssize_t axis, double c,
                                double s) noexcept nogil:
    """``out = Rot_axis(angle) @ R`` (3x3, row-major); ``out`` must not be ``R``."""
    cdef Py_ssize_t col
    cdef double x, y, z
    for col in range(3):
        x = R[col]
        y = R[3 + col]
        z = R[6 + col]
        if axis == 0:
            out[col] = x
            out[3 + col] = c * y - s * z
            out[6 + col] = s * y + c * z
        elif axis == 1:
            out[col] = c * x + s * z
            out[3 + col] = y
            out[6 + col] = -s * x + c * z
        else:
            out[col] = c * x - s * y
            out[3 + col] = s * x + c * y
            out[6 + col] = z


cdef int _fit_one(double* points, Py_ssize_t s, Py_ssize_t e, Py_ssize_t mid, double step,
                  double rot_step, double margin, const real* v, const Grid* g,
                  Py_ssize_t max_moves, const double* levels, Py_ssize_t nlev,
                  int32_t* hist, Py_ssize_t H, Py_ssize_t f, int64_t* moves_out,
                  int8_t* status_out) noexcept nogil:
    """Greedy 12-move search for one fiber (numba ``_fit_one``); updates ``points[s:e]``.
    Returns 0, or -1 when out of memory (the fiber is left as it was)."""
    cdef Py_ssize_t n = e - s
    cdef Py_ssize_t i, k, a, m, level, axis, best_move, n_seen, cap, last, it, reps
    cdef Py_ssize_t inside, best_inside, in_, moves
    cdef int status
    cdef double cx, cy, cz, ncx, ncy, ncz, tx, ty, tz, total, worst, t_, w_, best, best_worst
    cdef double fstep, frot, lstep, lrot, cs, sn, tol_c, tol_R, sign, back, fc, fs
    cdef double R[9]
    cdef double nR[9]
    cdef double tmpR[9]
    cdef double* q
    cdef double* r
    cdef double* rc
    cdef double* cand
    cdef double* best_r
    cdef double* swap
    cdef double* seen_c
    cdef double* seen_R
    cdef double* grown
    cdef bint repeated, same

    cx = points[3 * (s + mid)]
    cy = points[3 * (s + mid) + 1]
    cz = points[3 * (s + mid) + 2]
    cdef double* scratch = <double*>malloc(5 * 3 * (n if n > 0 else 1) * sizeof(double))
    if scratch == NULL:
        return -1
    q = scratch
    r = scratch + 3 * n
    rc = scratch + 6 * n
    cand = scratch + 9 * n
    best_r = scratch + 12 * n
    for i in range(n):
        q[3 * i] = points[3 * (s + i)] - cx
        q[3 * i + 1] = points[3 * (s + i) + 1] - cy
        q[3 * i + 2] = points[3 * (s + i) + 2] - cz
    _score(v, g, cx, cy, cz, q, n, margin, &total, &worst, &inside)
    if H > 0:
        hist[f * H] = <int32_t>inside
    if worst <= -margin:
        for k in range(1, H):
            hist[f * H + k] = <int32_t>inside
        free(scratch)
        moves_out[0] = 0
        status_out[0] = 0
        return 0
    for a in range(9):
        R[a] = 0.0
    R[0] = 1.0
    R[4] = 1.0
    R[8] = 1.0
    _copy_rows(q, r, n)
    cap = 64
    seen_c = <double*>malloc(cap * 3 * sizeof(double))
    seen_R = <double*>malloc(cap * 9 * sizeof(double))
    if seen_c == NULL or seen_R == NULL:
        free(seen_c)
        free(seen_R)
        free(scratch)
        return -1
    moves = 0
    status = 2
    last = nlev - 1
    fstep = step * levels[last]
    frot = rot_step * levels[last]
    for level in range(nlev):
        lstep = step * levels[level]
        lrot = rot_step * levels[level]
        if levels[level] > 1.0:
            lrot = max(rot_step, min(lrot, COARSE_ROT_STEP_MAX))
        cs = cos(lrot)
        sn = sin(lrot)
        tol_c = 1e-3 * lstep
        tol_R = 1e-3 * lrot
        # Poses are remembered per level: each level has its own lattice of moves.
        seen_c[0] = cx
        seen_c[1] = cy
        seen_c[2] = cz
        for a in range(9):
            seen_R[a] = R[a]
        n_seen = 1
        status = 2
        while moves < max_moves:
            # Within a finest step of fitting, a coarse level hands over to the fine one.
            if level < last and worst + margin < fstep:
                break
            best = -1e300
            best_move = -1
            best_worst = 0.0
            best_inside = 0
            # Six translations: +-step along x, y, z.
            for m in range(6):
                _translated(cx, cy, cz, m, lstep, &tx, &ty, &tz)
                _score(v, g, tx, ty, tz, r, n, margin, &t_, &w_, &in_)
                if t_ > best:
                    best = t_
                    best_move = m
                    best_worst = w_
                    best_inside = in_
            # Six rotations: +-rot_step about x, y, z through the middle vertex.
            for m in range(6, 12):
                axis = (m - 6) // 2
                sign = 1.0 if m % 2 == 0 else -1.0
                _rotate_into(r, cand, n, axis, cs, sign * sn)
                _score(v, g, cx, cy, cz, cand, n, margin, &t_, &w_, &in_)
                if t_ > best:
                    best = t_
                    best_move = m
                    best_worst = w_
                    best_inside = in_
                    _copy_rows(cand, best_r, n)
            # The pose the best move leads to.
            ncx = cx
            ncy = cy
            ncz = cz
            if best_move < 6:
                _translated(cx, cy, cz, best_move, lstep, &ncx, &ncy, &ncz)
                for a in range(9):
                    nR[a] = R[a]
            else:
                axis = (best_move - 6) // 2
                sign = 1.0 if best_move % 2 == 0 else -1.0
                _rotate_matrix(R, nR, axis, cs, sign * sn)
            # The paper's rule: a move back to a pose already had means it can never fit.
            repeated = False
            for k in range(n_seen):
                if (fabs(seen_c[3 * k] - ncx) < tol_c
                        and fabs(seen_c[3 * k + 1] - ncy) < tol_c
                        and fabs(seen_c[3 * k + 2] - ncz) < tol_c):
                    same = True
                    for a in range(9):
                        if fabs(seen_R[9 * k + a] - nR[a]) > tol_R:
                            same = False
                            break
                    if same:
                        repeated = True
                        break
            if repeated:
                status = 1
                break
            cx = ncx
            cy = ncy
            cz = ncz
            if best_move >= 6:
                for a in range(9):
                    R[a] = nR[a]
                _copy_rows(best_r, rc, n)
                swap = r
                r = rc
                rc = swap
            moves += 1
            if n_seen == cap:
                cap *= 2
                grown = <double*>realloc(seen_c, cap * 3 * sizeof(double))
                if grown == NULL:
                    break  # out of memory: stop this fiber's search where it is
                seen_c = grown
                grown = <double*>realloc(seen_R, cap * 9 * sizeof(double))
                if grown == NULL:
                    break
                seen_R = grown
            seen_c[3 * n_seen] = cx
            seen_c[3 * n_seen + 1] = cy
            seen_c[3 * n_seen + 2] = cz
            for a in range(9):
                seen_R[9 * n_seen + a] = R[a]
            n_seen += 1
            inside = best_inside
            worst = best_worst
            if best_worst <= -margin:
                status = 0
                if level < last:
                    # A coarse move brought it inside: back it out the way it came, a fine
                    # step at a time, while it stays inside.
                    if best_move < 6:
                        axis = best_move // 2
                        back = -fstep if best_move % 2 == 0 else fstep
                        reps = <Py_ssize_t>(lstep / fstep + 0.5) - 1
                        for it in range(reps):
                            tx = cx + back if axis == 0 else cx
                            ty = cy + back if axis == 1 else cy
                            tz = cz + back if axis == 2 else cz
                            _score(v, g, tx, ty, tz, r, n, margin, &t_, &w_, &in_)
                            if w_ > -margin:
                                break
                            cx = tx
                            cy = ty
                            cz = tz
                            inside = in_
                    else:
                        axis = (best_move - 6) // 2
                        sign = 1.0 if best_move % 2 == 0 else -1.0
                        fc = cos(frot)
                        fs = -sign * sin(frot)
                        reps = <Py_ssize_t>(lrot / frot + 0.5) - 1
                        for it in range(reps):
                            _rotate_into(r, cand, n, axis, fc, fs)
                            _score(v, g, cx, cy, cz, cand, n, margin, &t_, &w_, &in_)
                            if w_ > -margin:
                                break
                            _copy_rows(cand, r, n)
                            _rotate_matrix(R, tmpR, axis, fc, fs)
                            for a in range(9):
                                R[a] = tmpR[a]
                            inside = in_
            if moves < H:
                hist[f * H + moves] = <int32_t>inside
            if status == 0:
                break
        if status == 0 or moves >= max_moves:
            break
    for k in range(moves + 1, H):
        hist[f * H + k] = <int32_t>inside
    for i in range(n):
        points[3 * (s + i)] = cx + r[3 * i]
        points[3 * (s + i) + 1] = cy + r[3 * i + 1]
        points[3 * (s + i) + 2] = cz + r[3 * i + 2]
    free(seen_c)
    free(seen_R)
    free(scratch)
    moves_out[0] = moves
    status_out[0] = <int8_t>status
    return 0


cdef int _fit_span(Py_ssize_t lo, Py_ssize_t hi, double* points, const int64_t* offsets,
                   const int64_t* which, const int64_t* mids, const double* steps,
                   const double* rot_steps, const double* margins, const real* v,
                   const Grid* g, Py_ssize_t max_moves, const double* levels,
                   Py_ssize_t nlev, int32_t* hist, Py_ssize_t H, int64_t* moves,
                   int8_t* status) noexcept nogil:
    """numba ``_fit_range``: the fibers ``which[lo:hi]``. Returns -1 if out of memory."""
    cdef Py_ssize_t t, f
    cdef int err = 0
    for t in range(lo, hi):
        f = which[t]
        if _fit_one(points, offsets[f], offsets[f + 1], mids[f], steps[f], rot_steps[f],
                    margins[f], v, g, max_moves, levels, nlev, hist, H, t, &moves[t],
                    &status[t]) != 0:
            err = -1
    return err


cdef Grid _make_grid(Py_ssize_t nx, Py_ssize_t ny, Py_ssize_t nz, const double[::1] origin,
                     double h):
    cdef Grid g
    g.nx = nx
    g.ny = ny
    g.nz = nz
    g.ox = origin[0]
    g.oy = origin[1]
    g.oz = origin[2]
    g.inv_h = 1.0 / h
    g.h = h
    return g


def fit_range(Py_ssize_t lo, Py_ssize_t hi, double[:, ::1] points,
              const int64_t[::1] offsets, const int64_t[::1] which,
              const int64_t[::1] mids, const double[::1] steps,
              const double[::1] rot_steps, const double[::1] margins,
              const real[:, :, ::1] values, const double[::1] origin, double h,
              Py_ssize_t max_moves, const double[::1] levels, int32_t[:, ::1] hist,
              int64_t[::1] moves, int8_t[::1] status):
    """numba ``_fit_range`` (same arguments): fit ``which[lo:hi]`` on the calling thread,
    without the GIL, so that Python threads can share the fibers out."""
    cdef Grid g = _make_grid(values.shape[0], values.shape[1], values.shape[2], origin, h)
    cdef int err
    if hi <= lo:
        return
    with nogil:
        err = _fit_span(lo, hi, &points[0, 0], &offsets[0], &which[0], &mids[0], &steps[0],
                        &rot_steps[0], &margins[0], &values[0, 0, 0], &g, max_moves,
                        &levels[0], levels.shape[0], &hist[0, 0], hist.shape[1], &moves[0],
                        &status[0])
    if err:
        raise MemoryError("fit_range: out of memory")


def fit_fibers(double[:, ::1] points, const int64_t[::1] offsets,
               const int64_t[::1] which, const int64_t[::1] mids,
               const double[::1] steps, const double[::1] rot_steps,
               const double[::1] margins, const real[:, :, ::1] values,
               const double[::1] origin, double h, Py_ssize_t max_moves,
               const double[::1] levels, int32_t[:, ::1] hist, int threads=1,
               bint release_gil=True):
    """numba ``_kernels.fit_fibers`` (same arguments, plus ``threads``): fit the fibers
    listed in ``which``, on ``threads`` OpenMP threads (one below SERIAL_FIBERS_BELOW
    fibers). ``points`` is updated in place; returns ``moves (m,) int64, status (m,)
    int8``; ``hist (m, H)`` receives the inside count after each move. ``release_gil=False``
    (one thread only) keeps the GIL through the call: the control of the GIL measure."""
    cdef Py_ssize_t m = which.shape[0]
    moves_a = np.zeros(m, np.int64)
    status_a = np.zeros(m, np.int8)
    if m == 0:
        return moves_a, status_a
    cdef int64_t[::1] moves = moves_a
    cdef int8_t[::1] status = status_a
    cdef Grid g = _make_grid(values.shape[0], values.shape[1], values.shape[2], origin, h)
    cdef double* pp = &points[0, 0]
    cdef const int64_t* po = &offsets[0]
    cdef const int64_t* pw = &which[0]
    cdef const int64_t* pm = &mids[0]
    cdef const double* ps = &steps[0]
    cdef const double* pr = &rot_steps[0]
    cdef const double* pg = &margins[0]
    cdef const real* pv = &values[0, 0, 0]
    cdef const double* pl = &levels[0]
    cdef Py_ssize_t nlev = levels.shape[0]
    cdef int32_t* ph = &hist[0, 0]
    cdef Py_ssize_t H = hist.shape[1]
    cdef int64_t* pmv = &moves[0]
    cdef int8_t* pst = &status[0]
    cdef Py_ssize_t nt = min(<Py_ssize_t>threads, m)
    cdef Py_ssize_t chunks, c, lo, hi
    cdef int err = 0
    if not release_gil:
        err = _fit_span(0, m, pp, po, pw, pm, ps, pr, pg, pv, &g, max_moves, pl, nlev, ph,
                        H, pmv, pst)
        if err:
            raise MemoryError("fit_fibers: out of memory")
        return moves_a, status_a
    with nogil:
        if m < _SERIAL_FIBERS_BELOW or nt <= 1:
            err = _fit_span(0, m, pp, po, pw, pm, ps, pr, pg, pv, &g, max_moves, pl, nlev,
                            ph, H, pmv, pst)
        else:
            chunks = nt * CHUNKS_PER_THREAD
            for c in prange(chunks, schedule="dynamic", chunksize=1, num_threads=nt):
                lo = m * c // chunks
                hi = m * (c + 1) // chunks
                # += makes err a reduction over the threads.
                err += -_fit_span(lo, hi, pp, po, pw, pm, ps, pr, pg, pv, &g, max_moves, pl,
                                  nlev, ph, H, pmv, pst)
    if err:
        raise MemoryError("fit_fibers: out of memory")
    return moves_a, status_a
