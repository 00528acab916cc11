"""Compiled kernels of the materials tools (``stats.py``, ``voxel.py``): no checks.

A segment hash (cells at least as large as the longest segment plus twice the largest
radius plus the contact gap, keyed by segment midpoints) serves the contact count and
the solid test of points; the voxeliser fills each capsule column by column.
``tests/reference.py`` holds a plain numpy version of each kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _clamp01(x):
    return min(max(x, 0.0), 1.0)


@njit(cache=True)
def segment_distance(p0, p1, q0, q1):
    """Shortest distance between segments ``p0 p1`` and ``q0 q1`` (each ``(3,)``),
    by clamping the closest parameters (Ericson, Real-Time Collision Detection §5.1.9)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-300
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = _clamp01(-c / a)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = _clamp01((b * f - c * e) / denom) if denom > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, inline="always")
def _point_segment_sq(x, y, z, a, b):
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    wx, wy, wz = x - a[0], y - a[1], z - a[2]
    dd = dx * dx + dy * dy + dz * dz
    t = 0.0 if dd <= 0.0 else _clamp01((wx * dx + wy * dy + wz * dz) / dd)
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    return ex * ex + ey * ey + ez * ez


@njit(cache=True)
def segment_hash(points, starts, lo, cell, dims):
    """Sort segments into cells by their midpoints.

    Returns ``order (S,)`` (segment ids, cell after cell) and ``first (ncell + 1,)`` (the
    slice of ``order`` in each cell).
    """
    s = starts.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    keys = np.empty(s, np.int64)
    for i in range(s):
        a = starts[i]
        cx = int((0.5 * (points[a, 0] + points[a + 1, 0]) - lo[0]) / cell)
        cy = int((0.5 * (points[a, 1] + points[a + 1, 1]) - lo[1]) / cell)
        cz = int((0.5 * (points[a, 2] + points[a + 1, 2]) - lo[2]) / cell)
        cx = min(max(cx, 0), nx - 1)
        cy = min(max(cy, 0), ny - 1)
        cz = min(max(cz, 0), nz - 1)
        keys[i] = (cx * ny + cy) * nz + cz
    order = np.argsort(keys, kind="mergesort")
    first = np.zeros(nx * ny * nz + 1, np.int64)
    for i in range(s):
        first[keys[i] + 1] += 1
    for c in range(nx * ny * nz):
        first[c + 1] += first[c]
    return order, first


@njit(cache=True)
def _cell_of(x, lo, cell, n):
    return min(max(int((x - lo) / cell), 0), n - 1)


@njit(cache=True, parallel=True)
def _contacts_pass(points, starts, seg_off, fiber, radius, gap, lo, cell, dims, order, first,
                   out, offs):  # fmt: skip
    """Per fiber ``f``, the fibers ``g > f`` it touches (some segment pair closer than
    ``r_f + r_g + gap``), each once: counted, or written to ``out`` from ``offs[f]``
    when ``out`` has rows."""
    nf = seg_off.shape[0] - 1
    counts = np.zeros(nf, np.int64)
    write = out.shape[0] > 0
    for f in prange(nf):
        u = _touching(f, points, starts, seg_off, fiber, radius, gap, lo, cell, dims, order,
                      first)  # fmt: skip
        m = u.shape[0]
        if write:
            for k in range(m):
                out[offs[f] + k, 0] = f
                out[offs[f] + k, 1] = u[k]
        counts[f] = m
    return counts


@njit(cache=True)
def _touching(f, points, starts, seg_off, fiber, radius, gap, lo, cell, dims, order, first):
    """The fibers ``g > f`` that fiber ``f`` touches, sorted, each once. (Its own function:
    the growing buffer would confuse a parallel loop's array analysis.)"""
    nx, ny, nz = dims[0], dims[1], dims[2]
    buf = np.empty(64, np.int64)
    n = 0
    for i in range(seg_off[f], seg_off[f + 1]):
        a = starts[i]
        mx = 0.5 * (points[a, 0] + points[a + 1, 0])
        my = 0.5 * (points[a, 1] + points[a + 1, 1])
        mz = 0.5 * (points[a, 2] + points[a + 1, 2])
        hi_ = 0.5 * math.sqrt(
            (points[a + 1, 0] - points[a, 0]) ** 2
            + (points[a + 1, 1] - points[a, 1]) ** 2
            + (points[a + 1, 2] - points[a, 2]) ** 2
        )
        cx = _cell_of(mx, lo[0], cell, nx)
        cy = _cell_of(my, lo[1], cell, ny)
        cz = _cell_of(mz, lo[2], cell, nz)
        for ix in range(max(cx - 1, 0), min(cx + 2, nx)):
            for iy in range(max(cy - 1, 0), min(cy + 2, ny)):
                for iz in range(max(cz - 1, 0), min(cz + 2, nz)):
                    c = (ix * ny + iy) * nz + iz
                    for q in range(first[c], first[c + 1]):
                        j = order[q]
                        fj = fiber[j]
                        if fj <= f or (n > 0 and buf[n - 1] == fj):
                            continue  # each pair once, from the lower fiber
                        b = starts[j]
                        reach = radius[i] + radius[j] + gap + hi_
                        # Midpoints further apart than both half lengths and the reach
                        # cannot touch: a cheap test before the exact distance.
                        ex = 0.5 * (points[b, 0] + points[b + 1, 0]) - mx
                        ey = 0.5 * (points[b, 1] + points[b + 1, 1]) - my
                        ez = 0.5 * (points[b, 2] + points[b + 1, 2]) - mz
                        hj = 0.5 * math.sqrt(
                            (points[b + 1, 0] - points[b, 0]) ** 2
                            + (points[b + 1, 1] - points[b, 1]) ** 2
                            + (points[b + 1, 2] - points[b, 2]) ** 2
                        )
                        if ex * ex + ey * ey + ez * ez > (reach + hj) ** 2:
                            continue
                        d = segment_distance(points[a], points[a + 1], points[b],
                                             points[b + 1])  # fmt: skip
                        if d <= radius[i] + radius[j] + gap:
                            if n == buf.shape[0]:
                                grown = np.empty(2 * n, np.int64)
                                grown[:n] = buf
                                buf = grown
                            buf[n] = fj
                            n += 1
    return np.unique(buf[:n])


def contact_pairs(points, starts, seg_off, fiber, radius, gap, lo, cell, dims):
    """``(P, 2)`` int64 fiber pairs ``f < g``, each once, whose segments come closer than
    ``r_f + r_g + gap``; ``seg_off (F + 1,)`` slices each fiber's segments."""
    order, first = segment_hash(points, starts, lo, cell, dims)
    empty = np.empty((0, 2), np.int64)
    zero = np.zeros(len(seg_off) - 1, np.int64)
    args = (points, starts, seg_off, fiber, radius, gap, lo, cell, dims, order, first)
    counts = _contacts_pass(*args, empty, zero)
    offs = np.zeros(len(counts), np.int64)
    np.cumsum(counts[:-1], out=offs[1:])
    out = np.empty((int(counts.sum()), 2), np.int64)
    if len(out):
        _contacts_pass(*args, out, offs)
    return out


@njit(cache=True, parallel=True)
def points_in_fibers(query, points, starts, radius, lo, cell, dims, order, first):
    """``(Q,)`` bool: whether each query point lies within a segment's radius."""
    nq = query.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    out = np.zeros(nq, np.bool_)
    for p in prange(nq):
        x, y, z = query[p, 0], query[p, 1], query[p, 2]
        cx = _cell_of(x, lo[0], cell, nx)
        cy = _cell_of(y, lo[1], cell, ny)
        cz = _cell_of(z, lo[2], cell, nz)
        hit = False
        for ix in range(max(cx - 1, 0), min(cx + 2, nx)):
            for iy in range(max(cy - 1, 0), min(cy + 2, ny)):
                for iz in range(max(cz - 1, 0), min(cz + 2, nz)):
                    c = (ix * ny + iy) * nz + iz
                    for q in range(first[c], first[c + 1]):
                        j = order[q]
                        a = starts[j]
                        if _point_segment_sq(x, y, z, points[a], points[a + 1]) <= radius[j] ** 2:
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    break
            if hit:
                break
        out[p] = hit
    return out


@njit(cache=True, inline="always")
def _merge(lo, hi, a, b):
    """Widen the interval ``[lo, hi]`` by ``[a, b]`` where ``a <= b``."""
    if a <= b:
        return min(lo, a), max(hi, b)
    return lo, hi


@njit(cache=True)
def _column_interval(x, y, a, b, r):
    """The ``z`` interval where the line ``(x, y, z)`` lies in the capsule of segment
    ``a b`` and radius ``r`` (empty: ``lo > hi``). The capsule is convex, so the union of
    its cylinder and two end balls meets the line in one interval."""
    lo, hi = 1e300, -1e300
    for e in range(2):
        c = a if e == 0 else b
        q = r * r - (x - c[0]) ** 2 - (y - c[1]) ** 2
        if q >= 0.0:
            w = math.sqrt(q)
            lo, hi = _merge(lo, hi, c[2] - w, c[2] + w)
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length <= 0.0:
        return lo, hi
    ux, uy, uz = dx / length, dy / length, dz / length
    w0x, w0y = x - a[0], y - a[1]
    wu = w0x * ux + w0y * uy  # (p - a) . u at z = a_z
    # Cylinder: |w|^2 - (w.u)^2 <= r^2 with w = (w0x, w0y, t), t = z - a_z.
    qa = 1.0 - uz * uz
    qb = -2.0 * wu * uz
    qc = w0x * w0x + w0y * w0y - wu * wu - r * r
    # Slab: 0 <= wu + t uz <= length.
    if abs(uz) > 1e-12:
        s0, s1 = -wu / uz, (length - wu) / uz
        t0, t1 = min(s0, s1), max(s0, s1)
    elif 0.0 <= wu <= length:
        t0, t1 = -1e300, 1e300
    else:
        return lo, hi
    if qa > 1e-12:
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            return lo, hi
        sq = math.sqrt(disc)
        c0, c1 = (-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)
    elif qc <= 0.0:
        c0, c1 = -1e300, 1e300
    else:
        return lo, hi
    lo, hi = _merge(lo, hi, a[2] + max(t0, c0), a[2] + min(t1, c1))
    return lo, hi


@njit(cache=True, parallel=True)
def voxelize_capsules(image, points, starts, radius, lo, h, label):
    """Set ``image[i, j, k] = label`` where voxel centre ``lo + (i, j, k, + 0.5) h`` lies in
    the capsule of a segment. Segments run in parallel; two may set the same voxel, both
    to the same value, so the race is harmless."""
    nx, ny, nz = image.shape
    s = starts.shape[0]
    for i in prange(s):
        a = points[starts[i]]
        b = points[starts[i] + 1]
        r = radius[i]
        ix0 = max(int(math.ceil((min(a[0], b[0]) - r - lo[0]) / h - 0.5)), 0)
        ix1 = min(int(math.floor((max(a[0], b[0]) + r - lo[0]) / h - 0.5)), nx - 1)
        iy0 = max(int(math.ceil((min(a[1], b[1]) - r - lo[1]) / h - 0.5)), 0)
        iy1 = min(int(math.floor((max(a[1], b[1]) + r - lo[1]) / h - 0.5)), ny - 1)
        for ix in range(ix0, ix1 + 1):
            x = lo[0] + (ix + 0.5) * h
            for iy in range(iy0, iy1 + 1):
                y = lo[1] + (iy + 0.5) * h
                z0, z1 = _column_interval(x, y, a, b, r)
                if z0 > z1:
                    continue
                k0 = max(int(math.ceil((z0 - lo[2]) / h - 0.5)), 0)
                k1 = min(int(math.floor((z1 - lo[2]) / h - 0.5)), nz - 1)
                for k in range(k0, k1 + 1):
                    image[ix, iy, k] = label


@njit(cache=True, parallel=True)
def relabel_boxes(image, los, size, src, dst):
    """In each cube of ``size`` voxels from corner ``los[b]`` (clipped to the image), set
    voxels labelled ``src`` to ``dst``."""
    nx, ny, nz = image.shape
    for b in prange(los.shape[0]):
        for i in range(max(los[b, 0], 0), min(los[b, 0] + size, nx)):
            for j in range(max(los[b, 1], 0), min(los[b, 1] + size, ny)):
                for k in range(max(los[b, 2], 0), min(los[b, 2] + size, nz)):
                    if image[i, j, k] == src:
                        image[i, j, k] = dst
