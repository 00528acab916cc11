"""Compiled kernels of the non-penetration pass (``contact.py``): no checks.

Segments are named by the index of their first vertex ``v`` (the segment ``v -> v + 1``).
A uniform hash of segment midpoints (``segment_hash``) stores each segment's midpoint,
fiber and pad (how far from its midpoint the segment, its tube and any slack reach),
cell after cell; a query scans the cells that span its own pad plus the largest pad.

Parallel loops run over fibers, or, in a round of moves (``sweep``), over spatial blocks
of one colour: blocks so far apart that no fiber of one can reach a fiber of another
during the round. Within a block fibers move one after another. So no two threads ever
read or write the same fiber's vertices, and results do not depend on the number of
threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._kernels import _copy_rows, _grid, _rotate_into, _translated, _trilinear


@njit(cache=True, inline="always")
def _seg_dist(p0x, p0y, p0z, p1x, p1y, p1z, q0x, q0y, q0z, q1x, q1y, q1z):
    """Distance between segments ``p0 p1`` and ``q0 q1`` (Ericson, Real-Time Collision
    Detection, 5.1.9, with the degenerate cases)."""
    d1x, d1y, d1z = p1x - p0x, p1y - p0y, p1z - p0z
    d2x, d2y, d2z = q1x - q0x, q1y - q0y, q1z - q0z
    rx, ry, rz = p0x - q0x, p0y - q0y, p0z - q0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-300
    if a <= eps and e <= eps:
        s = 0.0
        t = 0.0
    elif a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            if denom > 0.0:
                s = min(max((b * f - c * e) / denom, 0.0), 1.0)
            else:
                s = 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, parallel=True)
def midpoints(points, offsets):
    """``(V, 3)``: row ``v`` is the midpoint of segment ``v -> v + 1`` (a fiber's last row
    is unused)."""
    out = np.zeros_like(points)
    for f in prange(offsets.shape[0] - 1):
        for v in range(offsets[f], offsets[f + 1] - 1):
            out[v, 0] = 0.5 * (points[v, 0] + points[v + 1, 0])
            out[v, 1] = 0.5 * (points[v, 1] + points[v + 1, 1])
            out[v, 2] = 0.5 * (points[v, 2] + points[v + 1, 2])
    return out


@njit(cache=True, parallel=True)
def bounds(points):
    """``(lo, hi)``: the smallest and largest coordinate of ``points (V, 3)`` on each
    axis (numpy's ``min(axis=0)`` is a strided, serial reduction)."""
    n = points.shape[0]
    chunks = 64
    part_lo = np.full((chunks, 3), np.inf)
    part_hi = np.full((chunks, 3), -np.inf)
    for c in prange(chunks):
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            for a in range(3):
                x = points[i, a]
                if x < part_lo[c, a]:
                    part_lo[c, a] = x
                if x > part_hi[c, a]:
                    part_hi[c, a] = x
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = part_lo[:, a].min()
        hi[a] = part_hi[:, a].max()
    return lo, hi


@njit(cache=True, parallel=True)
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
    nf = offsets.shape[0] - 1
    nx, ny, nz = dims[0], dims[1], dims[2]
    ncell = nx * ny * nz
    n_seg = offsets[nf] - nf
    keys = np.empty(n_seg, np.int64)
    inv = 1.0 / cell
    for f in prange(nf):
        for v in range(offsets[f], offsets[f + 1] - 1):
            ix, iy, iz = _cell_of(mids[v, 0], mids[v, 1], mids[v, 2], lo, inv, nx, ny, nz)
            keys[v - f] = (ix * ny + iy) * nz + iz  # segment v of fiber f is number v - f
    start = np.zeros(ncell + 1, np.int64)
    for k in range(n_seg):
        start[keys[k] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    rows = np.empty(n_seg, np.int64)
    fill = start[:-1].copy()
    for k in range(n_seg):
        rows[k] = fill[keys[k]]
        fill[keys[k]] += 1
    seg = np.empty(n_seg, np.int64)
    fib = np.empty(n_seg, np.int64)
    dat = np.empty((n_seg, 4))
    for f in prange(nf):
        for v in range(offsets[f], offsets[f + 1] - 1):
            row = rows[v - f]
            seg[row] = v
            fib[row] = f
            dat[row, 0] = mids[v, 0]
            dat[row, 1] = mids[v, 1]
            dat[row, 2] = mids[v, 2]
            dat[row, 3] = pad[f]
    return start, seg, fib, dat


@njit(cache=True, inline="always")
def _cell_of(x, y, z, lo, inv, nx, ny, nz):
    ix = min(max(int((x - lo[0]) * inv), 0), nx - 1)
    iy = min(max(int((y - lo[1]) * inv), 0), ny - 1)
    iz = min(max(int((z - lo[2]) * inv), 0), nz - 1)
    return ix, iy, iz


@njit(cache=True, inline="always")
def _span(x, q, lo, inv, n):
    """Cells ``[a, b)`` along one axis that hold every midpoint within ``q`` of ``x``."""
    a = min(max(int((x - q - lo) * inv), 0), n - 1)
    b = min(max(int((x + q - lo) * inv), 0), n - 1)
    return a, b + 1


@njit(cache=True, parallel=True)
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
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    pad_max = pad.max()
    m = which.shape[0]
    overlap = np.zeros(m)
    clearance = np.full(m, np.inf)
    for t in prange(m):
        f = which[t]
        rf = radii[f]
        pf = pad[f] + gap
        q = pf + pad_max
        acc = 0.0
        best = np.inf
        for v in range(offsets[f], offsets[f + 1] - 1):
            mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
            x0, x1 = _span(mx, q, lo[0], inv, nx)
            y0, y1 = _span(my, q, lo[1], inv, ny)
            z0, z1 = _span(mz, q, lo[2], inv, nz)
            for ax in range(x0, x1):
                for ay in range(y0, y1):
                    row = (ax * ny + ay) * nz
                    for k in range(start[row + z0], start[row + z1]):
                        g = fib[k]
                        if g == f:
                            continue
                        lim = pf + dat[k, 3]
                        dx = mx - dat[k, 0]
                        dy = my - dat[k, 1]
                        dz = mz - dat[k, 2]
                        if dx * dx + dy * dy + dz * dz >= lim * lim:
                            continue
                        u = seg[k]
                        d = _seg_dist(
                            points[v, 0], points[v, 1], points[v, 2],
                            points[v + 1, 0], points[v + 1, 1], points[v + 1, 2],
                            points[u, 0], points[u, 1], points[u, 2],
                            points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                        )  # fmt: skip
                        dmin = rf + radii[g] + gap
                        if d < dmin:
                            acc += dmin - d
                        if d - dmin < best:
                            best = d - dmin
        overlap[t] = acc
        clearance[t] = best
    return overlap, clearance


@njit(cache=True, parallel=True)
def pose_overlap(qpoints, qoffsets, qfiber, points, start, seg, fib, dat, lo, cell, dims, pad,
                 radii, gap, ignore):  # fmt: skip
    """Overlap of candidate poses ``qpoints`` (fibers ``qoffsets``, each a pose of fiber
    ``qfiber[t]``) with the fibers hashed from ``points``, leaving out those flagged in
    ``ignore``: ``(len(qoffsets) - 1,)``, the sum over pairs of segments of
    ``max(0, r + r_g + gap - distance)``. The hash is of ``points`` (``pad = r + s / 2``).
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    pad_max = pad.max()
    m = qoffsets.shape[0] - 1
    out = np.zeros(m)
    for t in prange(m):
        f = qfiber[t]
        rf = radii[f]
        pf = pad[f] + gap
        q = pf + pad_max
        acc = 0.0
        for v in range(qoffsets[t], qoffsets[t + 1] - 1):
            mx = 0.5 * (qpoints[v, 0] + qpoints[v + 1, 0])
            my = 0.5 * (qpoints[v, 1] + qpoints[v + 1, 1])
            mz = 0.5 * (qpoints[v, 2] + qpoints[v + 1, 2])
            x0, x1 = _span(mx, q, lo[0], inv, nx)
            y0, y1 = _span(my, q, lo[1], inv, ny)
            z0, z1 = _span(mz, q, lo[2], inv, nz)
            for ax in range(x0, x1):
                for ay in range(y0, y1):
                    row = (ax * ny + ay) * nz
                    for k in range(start[row + z0], start[row + z1]):
                        g = fib[k]
                        lim = pf + dat[k, 3]
                        dx = mx - dat[k, 0]
                        dy = my - dat[k, 1]
                        dz = mz - dat[k, 2]
                        if dx * dx + dy * dy + dz * dz >= lim * lim or ignore[g]:
                            continue
                        u = seg[k]
                        d = _seg_dist(
                            qpoints[v, 0], qpoints[v, 1], qpoints[v, 2],
                            qpoints[v + 1, 0], qpoints[v + 1, 1], qpoints[v + 1, 2],
                            points[u, 0], points[u, 1], points[u, 2],
                            points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                        )  # fmt: skip
                        dmin = rf + radii[g] + gap
                        if d < dmin:
                            acc += dmin - d
        out[t] = acc
    return out


@njit(cache=True)
def _neighbours(f, points, mids, offsets, start, seg, fib, dat, lo, cell, dims, pad, radii, gap,
                active, nb, table):  # fmt: skip
    """Distinct active fibers that overlap ``f``: some pair of segments closer than
    ``r_f + r_g + gap``. Writes them to ``nb`` in the order found, while it has room;
    returns how many there are. ``table`` (a power of two long, more than twice
    ``len(nb)``) is scratch space for the set of fibers already found. The hash is of
    ``points`` (``pad = r + s / 2``)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    cap = nb.shape[0]
    mask = table.shape[0] - 1
    table[:] = -1
    pf = pad[f] + gap
    q = pf + pad.max()
    k = 0
    for v in range(offsets[f], offsets[f + 1] - 1):
        mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
        x0, x1 = _span(mx, q, lo[0], inv, nx)
        y0, y1 = _span(my, q, lo[1], inv, ny)
        z0, z1 = _span(mz, q, lo[2], inv, nz)
        for ax in range(x0, x1):
            for ay in range(y0, y1):
                row = (ax * ny + ay) * nz
                for j in range(start[row + z0], start[row + z1]):
                    g = fib[j]
                    if g == f:
                        continue
                    lim = pf + dat[j, 3]
                    dx = mx - dat[j, 0]
                    dy = my - dat[j, 1]
                    dz = mz - dat[j, 2]
                    if dx * dx + dy * dy + dz * dz >= lim * lim or not active[g]:
                        continue
                    # Already found? (open addressing, linear probing)
                    slot = (g * 2654435761) & mask
                    while table[slot] != -1 and table[slot] != g:
                        slot = (slot + 1) & mask
                    if table[slot] == g:
                        continue
                    u = seg[j]
                    d = _seg_dist(
                        points[v, 0], points[v, 1], points[v, 2],
                        points[v + 1, 0], points[v + 1, 1], points[v + 1, 2],
                        points[u, 0], points[u, 1], points[u, 2],
                        points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                    )  # fmt: skip
                    if d >= radii[f] + radii[g] + gap:
                        continue
                    if k >= cap:
                        return k + 1  # out of room: the caller retries, larger
                    table[slot] = g
                    nb[k] = g
                    k += 1
    return k


@njit(cache=True, parallel=True)
def conflict_graph(which, points, mids, offsets, start, seg, fib, dat, lo, cell, dims, pad, radii,
                   gap, active):  # fmt: skip
    """The graph of overlapping active fibers, as CSR: ``nb[head[t]:head[t + 1]]`` are the
    active fibers that overlap ``which[t]``."""
    m = which.shape[0]
    deg = np.zeros(m, np.int64)
    lists = [np.empty(0, np.int64) for _ in range(m)]
    for t in prange(m):
        cap = 64
        while True:
            nb = np.empty(cap, np.int64)
            k = _neighbours(which[t], points, mids, offsets, start, seg, fib, dat, lo, cell,
                            dims, pad, radii, gap, active, nb,
                            np.empty(4 * cap, np.int64))  # fmt: skip
            if k <= cap:
                break
            cap *= 4
        deg[t] = k
        lists[t] = nb[:k].copy()
    head = np.zeros(m + 1, np.int64)
    for t in range(m):
        head[t + 1] = head[t] + deg[t]
    out = np.empty(head[m], np.int64)
    for t in prange(m):
        out[head[t] : head[t + 1]] = lists[t]
    return head, out


@njit(cache=True)
def independent_set(which, head, nb, rank, nf):
    """Greedy maximal independent set of the conflict graph, visiting fibers in the order
    ``rank`` (indices into ``which``). Serial, so it is fixed. Returns ``(F,)`` bool."""
    chosen = np.zeros(nf, np.bool_)
    blocked = np.zeros(nf, np.bool_)
    for i in range(rank.shape[0]):
        t = rank[i]
        f = which[t]
        if blocked[f]:
            continue
        chosen[f] = True
        for j in range(head[t], head[t + 1]):
            blocked[nb[j]] = True
    return chosen


@njit(cache=True, inline="always")
def _penalty(sdf, cx, cy, cz, r, n, margin, must_fit, pa, pu, pd, pc, n_pairs, points, rho,
             prior, step, rot, kind):  # fmt: skip
    """``(P, C)`` of one pose: P the overlap with the listed pairs plus, for a fiber that
    must fit, how far its vertices are outside by ``margin``; C the paper's ``-sum sdf``.

    ``kind`` is 0 for the pose the fiber starts from, 1 for a translation by ``step`` and
    2 for a rotation by ``rot`` after ``prior`` moves. A pair is skipped where it cannot
    overlap: its distance at the start ``pc``, less the farthest its own segment can
    have moved since, is at least the clearance needed. A segment whose vertices are at
    most ``rho`` from the middle vertex moves at most ``max(step, rho * rot)`` a move."""
    total = 0.0
    outside = 0.0
    for i in range(n):
        d = _trilinear(sdf, cx + r[i, 0], cy + r[i, 1], cz + r[i, 2])
        total -= d
        if must_fit and d > -margin:
            outside += d + margin
    over = 0.0
    for k in range(n_pairs):
        a = pa[k]
        if kind:
            ra = rho[a]
            shift = prior * max(step, ra * rot) + (step if kind == 1 else ra * rot)
            if pc[k] - shift >= pd[k]:
                continue
        u = pu[k]
        d = _seg_dist(
            cx + r[a, 0], cy + r[a, 1], cz + r[a, 2],
            cx + r[a + 1, 0], cy + r[a + 1, 1], cz + r[a + 1, 2],
            points[u, 0], points[u, 1], points[u, 2],
            points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
        )  # fmt: skip
        if d < pd[k]:
            over += pd[k] - d
    return over + outside, total


@njit(cache=True)
def _pairs(points, mids, s, e, f, reach, start, seg, fib, dat, lo, cell, dims, pad, pad_max,
           radii, gap, pa, pu, pd, pc, pg):  # fmt: skip
    """Count the pairs ``(own segment, other segment)`` of fiber ``f`` closer than
    ``r_f + r_g + gap + reach_f`` now (those that can touch while ``f`` moves by its
    reach), and list as many as ``pa, pu, pd, pc, pg`` hold: own segment, other
    segment's first vertex, clearance needed, distance now, other fiber.

    ``mids`` and the hash are a snapshot taken when no fiber had moved further than its
    reach from it, and ``pad = r + s / 2 + reach``; ``points`` are the positions now. So
    the candidates are the segments whose snapshot midpoints are closer than
    ``pad_f + pad_g + gap`` to one of this fiber's."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    pf = pad[f] + gap
    q = pf + pad_max
    n_pairs = 0
    for a in range(e - s - 1):
        v = s + a
        mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
        x0, x1 = _span(mx, q, lo[0], inv, nx)
        y0, y1 = _span(my, q, lo[1], inv, ny)
        z0, z1 = _span(mz, q, lo[2], inv, nz)
        for ax in range(x0, x1):
            for ay in range(y0, y1):
                row = (ax * ny + ay) * nz
                for k in range(start[row + z0], start[row + z1]):
                    g = fib[k]
                    if g == f:
                        continue
                    lim = pf + dat[k, 3]
                    dx = mx - dat[k, 0]
                    dy = my - dat[k, 1]
                    dz = mz - dat[k, 2]
                    if dx * dx + dy * dy + dz * dz >= lim * lim:
                        continue
                    u = seg[k]
                    d = _seg_dist(
                        points[v, 0], points[v, 1], points[v, 2],
                        points[v + 1, 0], points[v + 1, 1], points[v + 1, 2],
                        points[u, 0], points[u, 1], points[u, 2],
                        points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                    )  # fmt: skip
                    dmin = radii[f] + radii[g] + gap
                    if d >= dmin + reach[f]:
                        continue
                    if n_pairs < pa.shape[0]:
                        pa[n_pairs] = a
                        pu[n_pairs] = u
                        pd[n_pairs] = dmin
                        pc[n_pairs] = d
                        pg[n_pairs] = g
                    n_pairs += 1
    return n_pairs


@njit(cache=True)
def _free_one(points, mids, s, e, f, mid, step, rot_step, margin, must_fit, reach, start, seg,
              fib, dat, lo, cell, dims, pad, pad_max, radii, gap, values, origin, h, k_moves,
              dirty):  # fmt: skip
    """Up to ``k_moves`` of the 12-move search for fiber ``f``, against the others where
    they are now (which do not move meanwhile).

    The objective is the pair ``(P, C)`` compared in order: least penalty P (overlap plus,
    where the fiber must fit, protrusion), then the paper's largest ``C = -sum sdf``. As in
    the paper the best move is taken even when it is worse than staying. Writes the pose to
    ``points[s:e]``, and when it moved, flags it and every fiber it could have touched on
    the way in ``dirty``. Returns the moves made (0 where nothing overlapped or stuck out).
    """
    n = e - s
    # Pairs that can come within reach while this fiber moves at most k_moves steps; a
    # second scan, into room for all of them, only where the first ran out of room.
    cap = 32 * n
    while True:
        pa = np.empty(cap, np.int64)
        pu = np.empty(cap, np.int64)
        pd = np.empty(cap)
        pc = np.empty(cap)
        pg = np.empty(cap, np.int64)
        n_pairs = _pairs(points, mids, s, e, f, reach, start, seg, fib, dat, lo, cell, dims,
                         pad, pad_max, radii, gap, pa, pu, pd, pc, pg)  # fmt: skip
        if n_pairs <= cap:
            break
        cap = n_pairs
    sdf = _grid(values, origin, h)
    cx, cy, cz = points[s + mid, 0], points[s + mid, 1], points[s + mid, 2]
    r = np.empty((n, 3))
    for i in range(n):
        r[i, 0] = points[s + i, 0] - cx
        r[i, 1] = points[s + i, 1] - cy
        r[i, 2] = points[s + i, 2] - cz
    # How far each segment's vertices are from the middle vertex (rigid moves keep it).
    rho = np.empty(n)
    for i in range(n - 1):
        r0 = math.sqrt(r[i, 0] ** 2 + r[i, 1] ** 2 + r[i, 2] ** 2)
        r1 = math.sqrt(r[i + 1, 0] ** 2 + r[i + 1, 1] ** 2 + r[i + 1, 2] ** 2)
        rho[i] = max(r0, r1) * (1 + 1e-9)
    cand = np.empty((n, 3))
    best_r = np.empty((n, 3))
    cs, sn = math.cos(rot_step), math.sin(rot_step)
    P, C = _penalty(sdf, cx, cy, cz, r, n, margin, must_fit, pa, pu, pd, pc, n_pairs, points,
                    rho, 0, step, rot_step, 0)  # fmt: skip
    moves = 0
    while moves < k_moves and P > 0.0:
        best_p = np.inf
        best_c = -np.inf
        best_m = -1
        for m in range(12):
            if m < 6:
                tx, ty, tz = _translated(cx, cy, cz, m, step)
                p_, c_ = _penalty(sdf, tx, ty, tz, r, n, margin, must_fit, pa, pu, pd, pc,
                                  n_pairs, points, rho, moves, step, rot_step, 1)  # fmt: skip
            else:
                sign = 1.0 if m % 2 == 0 else -1.0
                _rotate_into(r, cand, n, (m - 6) // 2, cs, sign * sn)
                p_, c_ = _penalty(sdf, cx, cy, cz, cand, n, margin, must_fit, pa, pu, pd, pc,
                                  n_pairs, points, rho, moves, step, rot_step, 2)  # fmt: skip
            if p_ < best_p or (p_ == best_p and c_ > best_c):
                best_p, best_c, best_m = p_, c_, m
                if m >= 6:
                    _copy_rows(cand, best_r, n)
        if best_m < 6:
            cx, cy, cz = _translated(cx, cy, cz, best_m, step)
        else:
            _copy_rows(best_r, r, n)
        P = best_p
        moves += 1
    if moves:
        for i in range(n):
            points[s + i, 0] = cx + r[i, 0]
            points[s + i, 1] = cy + r[i, 1]
            points[s + i, 2] = cz + r[i, 2]
        # Every fiber within reach of the old or the new pose is in the pair list.
        dirty[f] = True
        for k in range(n_pairs):
            dirty[pg[k]] = True
    return moves


@njit(cache=True, parallel=True)
def sweep(points, mids, offsets, fibers, block_start, colour_start, mid_index, steps,
          rot_steps, margins, must_fit, reach, start, seg, fib, dat, lo, cell, dims, pad, radii,
          gap, values, origin, h, k_moves, dirty):  # fmt: skip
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
    """
    moves = np.zeros(fibers.shape[0], np.int64)
    pad_max = pad.max()
    for c in range(colour_start.shape[0] - 1):
        for b in prange(colour_start[c], colour_start[c + 1]):
            for j in range(block_start[b], block_start[b + 1]):
                f = fibers[j]
                moves[j] = _free_one(
                    points, mids, offsets[f], offsets[f + 1], f, mid_index[f], steps[f],
                    rot_steps[f], margins[f], must_fit[f], reach, start, seg, fib, dat, lo,
                    cell, dims, pad, pad_max, radii, gap, values, origin, h, k_moves, dirty,
                )  # fmt: skip
    return moves


@njit(cache=True, parallel=True)
def protrusion(points, offsets, which, margins, values, origin, h):
    """``(len(which),)``: sum over each fiber's vertices of ``max(0, sdf + margin)``."""
    sdf = _grid(values, origin, h)
    m = which.shape[0]
    out = np.zeros(m)
    for t in prange(m):
        f = which[t]
        acc = 0.0
        for v in range(offsets[f], offsets[f + 1]):
            d = _trilinear(sdf, points[v, 0], points[v, 1], points[v, 2])
            if d > -margins[f]:
                acc += d + margins[f]
        out[t] = acc
    return out


@njit(cache=True, inline="always")
def _seg_closest(p0x, p0y, p0z, p1x, p1y, p1z, q0x, q0y, q0z, q1x, q1y, q1z):
    """Parameters ``(s, t)`` of the closest points ``p0 + s (p1 - p0)`` and
    ``q0 + t (q1 - q0)`` of two segments (as ``_seg_dist``, Ericson 5.1.9)."""
    d1x, d1y, d1z = p1x - p0x, p1y - p0y, p1z - p0z
    d2x, d2y, d2z = q1x - q0x, q1y - q0y, q1z - q0z
    rx, ry, rz = p0x - q0x, p0y - q0y, p0z - q0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-300
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, min(max(f / e, 0.0), 1.0)
    c = d1x * rx + d1y * ry + d1z * rz
    if e <= eps:
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 0.0 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((b - c) / a, 0.0), 1.0)
    return s, t


@njit(cache=True, inline="always")
def _add_row(A, b, nx, ny, nz, ax, ay, az, inv_len, want, w):
    """Add one contact to the normal equations of a rigid step: the point at arm
    ``a`` from the middle vertex should move ``want`` along ``n``; the unknowns are the
    translation and the rotation vector times the fiber's extent (``inv_len`` is 1 over
    it), so that both have units of length."""
    j0, j1, j2 = nx, ny, nz
    j3 = (ay * nz - az * ny) * inv_len
    j4 = (az * nx - ax * nz) * inv_len
    j5 = (ax * ny - ay * nx) * inv_len
    J = (j0, j1, j2, j3, j4, j5)
    for i in range(6):
        ji = J[i] * w
        b[i] += ji * want
        for k in range(6):
            A[i, k] += ji * J[k]


@njit(cache=True)
def _solve6(A, b):
    """``A x = b`` for a symmetric positive definite 6 x 6 ``A`` (Cholesky, in place)."""
    L = np.zeros((6, 6))
    for i in range(6):
        for k in range(i + 1):
            acc = A[i, k]
            for m in range(k):
                acc -= L[i, m] * L[k, m]
            if i == k:
                L[i, i] = math.sqrt(max(acc, 1e-300))
            else:
                L[i, k] = acc / L[k, k]
    y = np.empty(6)
    for i in range(6):
        acc = b[i]
        for m in range(i):
            acc -= L[i, m] * y[m]
        y[i] = acc / L[i, i]
    x = np.empty(6)
    for i in range(5, -1, -1):
        acc = y[i]
        for m in range(i + 1, 6):
            acc -= L[m, i] * x[m]
        x[i] = acc / L[i, i]
    return x


@njit(cache=True, parallel=True)
def relax_step(points, out, offsets, mid_index, which, mids, start, seg, fib, dat, lo, cell,
               dims, pad, radii, scale, gap, extra, margins, must_fit, values, origin, h, cap,
               damping, depth, touched, hit):  # fmt: skip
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
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    pad_max = pad.max()
    sdf = _grid(values, origin, h)
    eh = 0.5 * h
    for t in prange(which.shape[0]):
        f = which[t]
        s, e = offsets[f], offsets[f + 1]
        cm = s + mid_index[f]
        cx, cy, cz = points[cm, 0], points[cm, 1], points[cm, 2]
        ext = 0.0
        for i in range(s, e):
            ext = max(ext, (points[i, 0] - cx) ** 2 + (points[i, 1] - cy) ** 2
                      + (points[i, 2] - cz) ** 2)  # fmt: skip
        ext = max(math.sqrt(ext), 1e-12)
        inv_len = 1.0 / ext
        A = np.zeros((6, 6))
        b = np.zeros(6)
        en = 0.0
        real = False
        pf = pad[f] + gap + extra
        q = pf + pad_max
        for v in range(s, e - 1):
            mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
            x0, x1 = _span(mx, q, lo[0], inv, nx)
            y0, y1 = _span(my, q, lo[1], inv, ny)
            z0, z1 = _span(mz, q, lo[2], inv, nz)
            for axx in range(x0, x1):
                for ayy in range(y0, y1):
                    row = (axx * ny + ayy) * nz
                    for k in range(start[row + z0], start[row + z1]):
                        g = fib[k]
                        if g == f:
                            continue
                        lim = pf + dat[k, 3]
                        dx = mx - dat[k, 0]
                        dy = my - dat[k, 1]
                        dz = mz - dat[k, 2]
                        if dx * dx + dy * dy + dz * dz >= lim * lim:
                            continue
                        u = seg[k]
                        sp, tq = _seg_closest(
                            points[v, 0], points[v, 1], points[v, 2],
                            points[v + 1, 0], points[v + 1, 1], points[v + 1, 2],
                            points[u, 0], points[u, 1], points[u, 2],
                            points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                        )  # fmt: skip
                        px = points[v, 0] + sp * (points[v + 1, 0] - points[v, 0])
                        py = points[v, 1] + sp * (points[v + 1, 1] - points[v, 1])
                        pz = points[v, 2] + sp * (points[v + 1, 2] - points[v, 2])
                        qx = points[u, 0] + tq * (points[u + 1, 0] - points[u, 0])
                        qy = points[u, 1] + tq * (points[u + 1, 1] - points[u, 1])
                        qz = points[u, 2] + tq * (points[u + 1, 2] - points[u, 2])
                        nxx, nyy, nzz = px - qx, py - qy, pz - qz
                        d = math.sqrt(nxx * nxx + nyy * nyy + nzz * nzz)
                        base = radii[f] + radii[g] + gap
                        dmin = scale * (radii[f] + radii[g]) + gap + extra
                        if d >= dmin:
                            continue
                        if d < base:
                            real = True
                        hit[f] = True
                        hit[g] = True
                        if d > 1e-12:
                            nxx, nyy, nzz = nxx / d, nyy / d, nzz / d
                        else:
                            # Axes that meet: push apart across both directions.
                            ux = points[v + 1, 0] - points[v, 0]
                            uy = points[v + 1, 1] - points[v, 1]
                            uz = points[v + 1, 2] - points[v, 2]
                            wx = points[u + 1, 0] - points[u, 0]
                            wy = points[u + 1, 1] - points[u, 1]
                            wz = points[u + 1, 2] - points[u, 2]
                            nxx, nyy, nzz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
                            nn = math.sqrt(nxx * nxx + nyy * nyy + nzz * nzz)
                            if nn < 1e-12:
                                nxx, nyy, nzz, nn = -uy, ux, 0.0, math.sqrt(ux * ux + uy * uy)
                            if nn < 1e-12:
                                nxx, nyy, nzz, nn = 1.0, 0.0, 0.0, 1.0
                            if f > g:
                                nn = -nn
                            nxx, nyy, nzz = nxx / nn, nyy / nn, nzz / nn
                        over = dmin - d
                        en += over * over
                        _add_row(A, b, nxx, nyy, nzz, px - cx, py - cy, pz - cz, inv_len,
                                 0.5 * over, 1.0)  # fmt: skip
        if must_fit[f]:
            mg = margins[f]
            for i in range(s, e):
                x, y, z = points[i, 0], points[i, 1], points[i, 2]
                dv = _trilinear(sdf, x, y, z)
                over = dv + mg + extra
                if over <= 0.0:
                    continue
                if dv + mg > 0.0:
                    real = True
                hit[f] = True
                gx = _trilinear(sdf, x + eh, y, z) - _trilinear(sdf, x - eh, y, z)
                gy = _trilinear(sdf, x, y + eh, z) - _trilinear(sdf, x, y - eh, z)
                gz = _trilinear(sdf, x, y, z + eh) - _trilinear(sdf, x, y, z - eh)
                gn = math.sqrt(gx * gx + gy * gy + gz * gz)
                if gn < 1e-12:
                    continue
                en += over * over
                # The wall does not move: the whole depth, and weighed up.
                _add_row(A, b, -gx / gn, -gy / gn, -gz / gn, x - cx, y - cy, z - cz, inv_len,
                         over, 4.0)  # fmt: skip
        depth[t] = en
        touched[t] = real
        if en == 0.0:
            for i in range(s, e):
                out[i, 0] = points[i, 0]
                out[i, 1] = points[i, 1]
                out[i, 2] = points[i, 2]
            continue
        # Levenberg-Marquardt damping: a straight fiber cannot turn about its own axis.
        tr = 0.0
        for i in range(6):
            tr += A[i, i]
        for i in range(6):
            A[i, i] += 0.1 * A[i, i] + 1e-3 * tr / 6 + 1e-12
        x6 = _solve6(A, b)
        tx, ty, tz = damping * x6[0], damping * x6[1], damping * x6[2]
        wx, wy, wz = damping * x6[3] * inv_len, damping * x6[4] * inv_len, damping * x6[5] * inv_len
        ang = math.sqrt(wx * wx + wy * wy + wz * wz)
        most = math.sqrt(tx * tx + ty * ty + tz * tz) + ang * ext
        if most > cap[f]:
            k_ = cap[f] / most
            tx, ty, tz, wx, wy, wz, ang = (
                k_ * tx,
                k_ * ty,
                k_ * tz,
                k_ * wx,
                k_ * wy,
                k_ * wz,
                k_ * ang,
            )
        # Rodrigues' rotation about the middle vertex, then the translation.
        if ang > 0.0:
            kx, ky, kz = wx / ang, wy / ang, wz / ang
            ca, sa = math.cos(ang), math.sin(ang)
        else:
            kx, ky, kz, ca, sa = 1.0, 0.0, 0.0, 1.0, 0.0
        for i in range(s, e):
            rx, ry, rz = points[i, 0] - cx, points[i, 1] - cy, points[i, 2] - cz
            kd = kx * rx + ky * ry + kz * rz
            crx, cry, crz = ky * rz - kz * ry, kz * rx - kx * rz, kx * ry - ky * rx
            out[i, 0] = cx + tx + rx * ca + crx * sa + kx * kd * (1.0 - ca)
            out[i, 1] = cy + ty + ry * ca + cry * sa + ky * kd * (1.0 - ca)
            out[i, 2] = cz + tz + rz * ca + crz * sa + kz * kd * (1.0 - ca)
