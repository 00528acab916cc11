"""Compiled kernels of the non-penetration pass (``contact.py``): no checks.

Segments are named by the index of their first vertex ``v`` (the segment ``v -> v + 1``).
A uniform hash of segment midpoints (cells at least as large as the reach of any pair
that can touch during one round) finds every pair in a cell's 3x3x3 neighbourhood.

Every parallel loop here runs over fibers. In a round of moves, the fibers that move form
an independent set (no two within reach of each other: the one with the higher priority
among neighbours moves, the other waits), the hash and the pair lists read a frozen
snapshot of the midpoints, and a fiber reads only its own vertices and those of fibers
that do not move this round; so results do not depend on the number of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._kernels import _rotate_into, _trilinear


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


@njit(cache=True)
def segment_hash(mids, offsets, lo, cell, dims):
    """Counting sort of every segment by the cell of its midpoint ``mids (V, 3)``.

    Returns ``order (S,)`` (first-vertex indices of the segments, cell after cell) and
    ``start (nx * ny * nz + 1,)``: the segments of cell ``c`` are
    ``order[start[c]:start[c + 1]]``. Serial, so the order is fixed.
    """
    nf = offsets.shape[0] - 1
    nx, ny, nz = dims[0], dims[1], dims[2]
    ncell = nx * ny * nz
    n_seg = offsets[nf] - nf
    keys = np.empty(n_seg, np.int64)
    segs = np.empty(n_seg, np.int64)
    inv = 1.0 / cell
    k = 0
    for f in range(nf):
        for v in range(offsets[f], offsets[f + 1] - 1):
            ix, iy, iz = _cell_of(mids[v, 0], mids[v, 1], mids[v, 2], lo, inv, nx, ny, nz)
            keys[k] = (ix * ny + iy) * nz + iz
            segs[k] = v
            k += 1
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n_seg):
        start[keys[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n_seg, np.int64)
    for i in range(n_seg):
        order[fill[keys[i]]] = segs[i]
        fill[keys[i]] += 1
    return order, start


@njit(cache=True)
def near_fibers(which, snap, mids, offsets, fiber_of, order, start, lo, cell, dims, radii, gap,
                seg_len, reach, out):  # fmt: skip
    """Set ``out[g] = True`` for the fibers in ``which`` and every fiber ``g`` that one of
    them could touch after moving by its reach (the fibers whose overlap a move of
    ``which`` can change). Serial."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    for t in range(which.shape[0]):
        f = which[t]
        out[f] = True
        for v in range(offsets[f], offsets[f + 1] - 1):
            ix, iy, iz = _cell_of(mids[v, 0], mids[v, 1], mids[v, 2], lo, inv, nx, ny, nz)
            for ax in range(max(ix - 1, 0), min(ix + 2, nx)):
                for ay in range(max(iy - 1, 0), min(iy + 2, ny)):
                    for az in range(max(iz - 1, 0), min(iz + 2, nz)):
                        c = (ax * ny + ay) * nz + az
                        for q in range(start[c], start[c + 1]):
                            u = order[q]
                            g = fiber_of[u]
                            if out[g]:
                                continue
                            near = radii[f] + radii[g] + gap + reach[f]
                            lim = near + 0.5 * (seg_len[f] + seg_len[g])
                            dx = mids[v, 0] - mids[u, 0]
                            dy = mids[v, 1] - mids[u, 1]
                            dz = mids[v, 2] - mids[u, 2]
                            if dx * dx + dy * dy + dz * dz >= lim * lim:
                                continue
                            d = _seg_dist(
                                snap[v, 0], snap[v, 1], snap[v, 2],
                                snap[v + 1, 0], snap[v + 1, 1], snap[v + 1, 2],
                                snap[u, 0], snap[u, 1], snap[u, 2],
                                snap[u + 1, 0], snap[u + 1, 1], snap[u + 1, 2],
                            )  # fmt: skip
                            if d < near:
                                out[g] = True


@njit(cache=True, inline="always")
def _cell_of(x, y, z, lo, inv, nx, ny, nz):
    ix = min(max(int((x - lo[0]) * inv), 0), nx - 1)
    iy = min(max(int((y - lo[1]) * inv), 0), ny - 1)
    iz = min(max(int((z - lo[2]) * inv), 0), nz - 1)
    return ix, iy, iz


@njit(cache=True, parallel=True)
def overlap_state(points, mids, offsets, fiber_of, order, start, lo, cell, dims, radii, gap,
                  seg_len, which):  # fmt: skip
    """Overlap of each fiber in ``which`` with every other fiber, on the frozen snapshot.

    Returns ``overlap (len(which),)``: the sum over pairs of one of its segments and a
    segment of another fiber of ``max(0, r_f + r_g + gap - distance)``, and
    ``clearance (len(which),)``: the smallest ``distance - (r_f + r_g + gap)`` over the
    pairs whose midpoints are close enough for the segments to touch (``inf`` where there
    are none). Cells must be at least ``max(r_f + r_g) + gap + max(s)``.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    m = which.shape[0]
    overlap = np.zeros(m)
    clearance = np.full(m, np.inf)
    for t in prange(m):
        f = which[t]
        rf = radii[f]
        acc = 0.0
        best = np.inf
        for v in range(offsets[f], offsets[f + 1] - 1):
            p0x, p0y, p0z = points[v, 0], points[v, 1], points[v, 2]
            p1x, p1y, p1z = points[v + 1, 0], points[v + 1, 1], points[v + 1, 2]
            ix, iy, iz = _cell_of(
                0.5 * (p0x + p1x), 0.5 * (p0y + p1y), 0.5 * (p0z + p1z), lo, inv, nx, ny, nz
            )
            for ax in range(max(ix - 1, 0), min(ix + 2, nx)):
                for ay in range(max(iy - 1, 0), min(iy + 2, ny)):
                    for az in range(max(iz - 1, 0), min(iz + 2, nz)):
                        c = (ax * ny + ay) * nz + az
                        for q in range(start[c], start[c + 1]):
                            u = order[q]
                            g = fiber_of[u]
                            if g == f:
                                continue
                            dmin = rf + radii[g] + gap
                            lim = dmin + 0.5 * (seg_len[f] + seg_len[g])
                            dx = mids[v, 0] - mids[u, 0]
                            dy = mids[v, 1] - mids[u, 1]
                            dz = mids[v, 2] - mids[u, 2]
                            if dx * dx + dy * dy + dz * dz >= lim * lim:
                                continue
                            d = _seg_dist(
                                p0x, p0y, p0z, p1x, p1y, p1z,
                                points[u, 0], points[u, 1], points[u, 2],
                                points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                            )  # fmt: skip
                            if d < dmin:
                                acc += dmin - d
                            if d - dmin < best:
                                best = d - dmin
        overlap[t] = acc
        clearance[t] = best
    return overlap, clearance


@njit(cache=True)
def _neighbours(f, points, mids, offsets, fiber_of, order, start, lo, cell, dims, radii, gap,
                seg_len, reach, active, nb, table):  # fmt: skip
    """Distinct active fibers that could interact with ``f`` when both move by their reach:
    some pair of segments closer than ``r_f + r_g + gap + reach_f + reach_g``. Writes them
    to ``nb`` in the order found, while it has room; returns how many there are.
    ``table`` (a power of two long, more than twice ``len(nb)``) is scratch space for the
    set of fibers already found."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    cap = nb.shape[0]
    mask = table.shape[0] - 1
    table[:] = -1
    k = 0
    for v in range(offsets[f], offsets[f + 1] - 1):
        mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
        ix, iy, iz = _cell_of(mx, my, mz, lo, inv, nx, ny, nz)
        for ax in range(max(ix - 1, 0), min(ix + 2, nx)):
            for ay in range(max(iy - 1, 0), min(iy + 2, ny)):
                for az in range(max(iz - 1, 0), min(iz + 2, nz)):
                    c = (ax * ny + ay) * nz + az
                    for q in range(start[c], start[c + 1]):
                        u = order[q]
                        g = fiber_of[u]
                        if g == f or not active[g]:
                            continue
                        near = radii[f] + radii[g] + gap + reach[f] + reach[g]
                        lim = near + 0.5 * (seg_len[f] + seg_len[g])
                        dx = mx - mids[u, 0]
                        dy = my - mids[u, 1]
                        dz = mz - mids[u, 2]
                        if dx * dx + dy * dy + dz * dz >= lim * lim:
                            continue
                        # Already found? (open addressing, linear probing)
                        slot = (g * 2654435761) & mask
                        while table[slot] != -1 and table[slot] != g:
                            slot = (slot + 1) & mask
                        if table[slot] == g:
                            continue
                        d = _seg_dist(
                            points[v, 0], points[v, 1], points[v, 2],
                            points[v + 1, 0], points[v + 1, 1], points[v + 1, 2],
                            points[u, 0], points[u, 1], points[u, 2],
                            points[u + 1, 0], points[u + 1, 1], points[u + 1, 2],
                        )  # fmt: skip
                        if d >= near:
                            continue
                        if k >= cap:
                            return k + 1  # out of room: the caller retries, larger
                        table[slot] = g
                        nb[k] = g
                        k += 1
    return k


@njit(cache=True, parallel=True)
def conflict_graph(which, points, mids, offsets, fiber_of, order, start, lo, cell, dims, radii,
                   gap, seg_len, reach, active):  # fmt: skip
    """The graph of active fibers that must not move in the same round, as CSR:
    ``nb[head[t]:head[t + 1]]`` are the neighbours of ``which[t]``."""
    m = which.shape[0]
    deg = np.zeros(m, np.int64)
    lists = [np.empty(0, np.int64) for _ in range(m)]
    for t in prange(m):
        cap = 64
        while True:
            nb = np.empty(cap, np.int64)
            k = _neighbours(which[t], points, mids, offsets, fiber_of, order, start, lo, cell,
                            dims, radii, gap, seg_len, reach, active, nb,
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


@njit(cache=True)
def colouring(which, head, nb, rank, nf):
    """Greedy colouring of the conflict graph, visiting fibers in the order ``rank``
    (indices into ``which``): each takes the smallest colour none of its coloured
    neighbours has. Serial, so it is fixed. Returns ``colour (len(which),)``; fibers of one
    colour form an independent set."""
    colour_of = np.full(nf, -1, np.int64)
    out = np.empty(which.shape[0], np.int64)
    used = np.zeros(16, np.int64)  # used[c] == stamp: colour c is taken by a neighbour
    for i in range(rank.shape[0]):
        t = rank[i]
        stamp = i + 1
        for j in range(head[t], head[t + 1]):
            c = colour_of[nb[j]]
            if c >= 0:
                if c >= used.shape[0]:
                    grown = np.zeros(2 * c + 2, np.int64)
                    grown[: used.shape[0]] = used
                    used = grown
                used[c] = stamp
        c = 0
        while c < used.shape[0] and used[c] == stamp:
            c += 1
        colour_of[which[t]] = c
        out[t] = c
    return out


@njit(cache=True, inline="always")
def _penalty(values, ox, oy, oz, inv_h, h, cx, cy, cz, r, n, margin, must_fit, pa, pu, pd,
             n_pairs, points):  # fmt: skip
    """``(P, C)`` of one pose: P the overlap with the listed pairs plus, for a fiber that
    must fit, how far its vertices are outside by ``margin``; C the paper's ``-sum sdf``."""
    total = 0.0
    outside = 0.0
    for i in range(n):
        d = _trilinear(values, ox, oy, oz, inv_h, h, cx + r[i, 0], cy + r[i, 1], cz + r[i, 2])
        total -= d
        if must_fit and d > -margin:
            outside += d + margin
    over = 0.0
    for k in range(n_pairs):
        a = pa[k]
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
def _pairs(snap, mids, s, e, f, reach, fiber_of, order, start, lo, cell, dims, radii, gap, seg_len,
           pa, pu, pd, store):  # fmt: skip
    """Count (and, with ``store``, list) the pairs ``(own segment, other segment)`` of
    fiber ``f`` closer than ``r_f + r_g + gap + reach_f`` in the snapshot ``snap``: those
    that can touch after ``f`` moves by its reach."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    n_pairs = 0
    for a in range(e - s - 1):
        v = s + a
        mx, my, mz = mids[v, 0], mids[v, 1], mids[v, 2]
        ix, iy, iz = _cell_of(mx, my, mz, lo, inv, nx, ny, nz)
        for ax in range(max(ix - 1, 0), min(ix + 2, nx)):
            for ay in range(max(iy - 1, 0), min(iy + 2, ny)):
                for az in range(max(iz - 1, 0), min(iz + 2, nz)):
                    c = (ax * ny + ay) * nz + az
                    for q in range(start[c], start[c + 1]):
                        u = order[q]
                        g = fiber_of[u]
                        if g == f:
                            continue
                        dmin = radii[f] + radii[g] + gap
                        lim = dmin + 0.5 * (seg_len[f] + seg_len[g]) + reach[f]
                        dx = mx - mids[u, 0]
                        dy = my - mids[u, 1]
                        dz = mz - mids[u, 2]
                        if dx * dx + dy * dy + dz * dz >= lim * lim:
                            continue
                        d = _seg_dist(
                            snap[v, 0], snap[v, 1], snap[v, 2],
                            snap[v + 1, 0], snap[v + 1, 1], snap[v + 1, 2],
                            snap[u, 0], snap[u, 1], snap[u, 2],
                            snap[u + 1, 0], snap[u + 1, 1], snap[u + 1, 2],
                        )  # fmt: skip
                        if d >= dmin + reach[f]:
                            continue
                        if store:
                            pa[n_pairs] = a
                            pu[n_pairs] = u
                            pd[n_pairs] = dmin
                        n_pairs += 1
    return n_pairs


@njit(cache=True)
def _free_one(points, snap, mids, s, e, f, mid, step, rot_step, margin, must_fit, reach, fiber_of,
              order, start, lo, cell, dims, radii, gap, seg_len, values, origin, h, k_moves,
              active):  # fmt: skip
    """Up to ``k_moves`` of the 12-move search for fiber ``f`` (the others stay put).

    The objective is the pair ``(P, C)`` compared in order: least penalty P (overlap plus,
    where the fiber must fit, protrusion), then the paper's largest ``C = -sum sdf``. As in
    the paper the best move is taken even when it is worse than staying. Writes the pose to
    ``points[s:e]``; returns ``(moves, P)`` of the final pose (``P = -1`` when it waited).
    """
    n = e - s
    # Pairs that can come within reach while this fiber moves at most k_moves steps.
    empty_i = np.empty(0, np.int64)
    n_pairs = _pairs(snap, mids, s, e, f, reach, fiber_of, order, start, lo, cell, dims, radii,
                     gap, seg_len, empty_i, empty_i, np.empty(0), False)  # fmt: skip
    pa = np.empty(n_pairs, np.int64)
    pu = np.empty(n_pairs, np.int64)
    pd = np.empty(n_pairs)
    _pairs(snap, mids, s, e, f, reach, fiber_of, order, start, lo, cell, dims, radii, gap, seg_len,
           pa, pu, pd, True)  # fmt: skip
    # The movers of a round are an independent set of the conflict graph, so no other
    # mover is in this list; this check only guards that promise (it never fires).
    for k in range(n_pairs):
        if active[fiber_of[pu[k]]]:
            return 0, -1.0
    ox, oy, oz = origin[0], origin[1], origin[2]
    inv_h = 1.0 / h
    cx, cy, cz = snap[s + mid, 0], snap[s + mid, 1], snap[s + mid, 2]
    r = np.empty((n, 3))
    for i in range(n):
        r[i, 0] = snap[s + i, 0] - cx
        r[i, 1] = snap[s + i, 1] - cy
        r[i, 2] = snap[s + i, 2] - cz
    cand = np.empty((n, 3))
    best_r = np.empty((n, 3))
    cs, sn = math.cos(rot_step), math.sin(rot_step)
    P, C = _penalty(values, ox, oy, oz, inv_h, h, cx, cy, cz, r, n, margin, must_fit,
                    pa, pu, pd, n_pairs, snap)  # fmt: skip
    moves = 0
    while moves < k_moves and P > 0.0:
        best_p = np.inf
        best_c = -np.inf
        best_m = -1
        for m in range(12):
            axis = (m % 6) // 2
            sign = 1.0 if m % 2 == 0 else -1.0
            if m < 6:
                tx = cx + (sign * step if axis == 0 else 0.0)
                ty = cy + (sign * step if axis == 1 else 0.0)
                tz = cz + (sign * step if axis == 2 else 0.0)
                p_, c_ = _penalty(values, ox, oy, oz, inv_h, h, tx, ty, tz, r, n, margin,
                                  must_fit, pa, pu, pd, n_pairs, snap)  # fmt: skip
            else:
                _rotate_into(r, cand, n, axis, cs, sign * sn)
                p_, c_ = _penalty(values, ox, oy, oz, inv_h, h, cx, cy, cz, cand, n, margin,
                                  must_fit, pa, pu, pd, n_pairs, snap)  # fmt: skip
            if p_ < best_p or (p_ == best_p and c_ > best_c):
                best_p, best_c, best_m = p_, c_, m
                if m >= 6:
                    best_r[:, :] = cand
        if best_m < 6:
            axis = best_m // 2
            sign = 1.0 if best_m % 2 == 0 else -1.0
            if axis == 0:
                cx += sign * step
            elif axis == 1:
                cy += sign * step
            else:
                cz += sign * step
        else:
            r[:, :] = best_r
        P = best_p
        moves += 1
    for i in range(n):
        points[s + i, 0] = cx + r[i, 0]
        points[s + i, 1] = cy + r[i, 1]
        points[s + i, 2] = cz + r[i, 2]
    return moves, P


@njit(cache=True, parallel=True)
def free_fibers(points, snap, mids, offsets, which, mid_index, steps, rot_steps, margins, must_fit,
                reach, fiber_of, order, start, lo, cell, dims, radii, gap, seg_len, values,
                origin, h, k_moves, active):  # fmt: skip
    """One round: the fibers in ``which`` move; each reads the snapshot ``snap`` (a copy of
    ``points`` before the round) and writes only its own rows of ``points``. ``active``
    flags them; they must form an independent set of ``conflict_graph``, so none of them
    is within reach of another and the result is the same as moving them one by one.

    ``mids`` and the hash ``order, start`` are the snapshot taken before the round.
    Returns ``moves (len(which),)`` (0 for a fiber that waited) and ``penalty
    (len(which),)`` after the moves (-1 for a fiber that waited).
    """
    m = which.shape[0]
    moves = np.zeros(m, np.int64)
    penalty = np.zeros(m)
    for t in prange(m):
        f = which[t]
        mv, p = _free_one(
            points, snap, mids, offsets[f], offsets[f + 1], f, mid_index[f], steps[f], rot_steps[f],
            margins[f], must_fit[f], reach, fiber_of, order, start, lo, cell, dims, radii,
            gap, seg_len, values, origin, h, k_moves, active,
        )  # fmt: skip
        moves[t] = mv
        penalty[t] = p
    return moves, penalty


@njit(cache=True, parallel=True)
def protrusion(points, offsets, which, margins, values, origin, h):
    """``(len(which),)``: sum over each fiber's vertices of ``max(0, sdf + margin)``."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    inv_h = 1.0 / h
    m = which.shape[0]
    out = np.zeros(m)
    for t in prange(m):
        f = which[t]
        acc = 0.0
        for v in range(offsets[f], offsets[f + 1]):
            d = _trilinear(values, ox, oy, oz, inv_h, h, points[v, 0], points[v, 1], points[v, 2])
            if d > -margins[f]:
                acc += d + margins[f]
        out[t] = acc
    return out
