"""Compiled kernels of the signed distance build (``sdf.py``): arrays in, arrays out, no checks.

``sdf.py`` validates and prepares; ``tests/reference_sdf.py`` holds a plain numpy version of
each kernel for the tests.

Grid convention: node ``(i, j, k)`` sits at ``origin + h * (i, j, k)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _seg_dist2(px, py, pz, ax, ay, az, bx, by, bz):
    """Squared distance from a point to the segment ``ab`` (``ab`` may be a point)."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    wx, wy, wz = px - ax, py - ay, pz - az
    uu = ux * ux + uy * uy + uz * uz
    t = 0.0
    if uu > 0.0:
        t = (wx * ux + wy * uy + wz * uz) / uu
        t = min(max(t, 0.0), 1.0)
    dx, dy, dz = wx - t * ux, wy - t * uy, wz - t * uz
    return dx * dx + dy * dy + dz * dz


@njit(cache=True, inline="always")
def _tri_dist2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Squared distance from a point to a triangle (Ericson, *Real-Time Collision
    Detection* §5.1.5, by Voronoi regions); a degenerate triangle falls back to its edges."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    nn = nx * nx + ny * ny + nz * nz
    ll = abx * abx + aby * aby + abz * abz + acx * acx + acy * acy + acz * acz
    if nn <= 1e-24 * ll * ll:
        d = _seg_dist2(px, py, pz, ax, ay, az, bx, by, bz)
        d = min(d, _seg_dist2(px, py, pz, bx, by, bz, cx, cy, cz))
        return min(d, _seg_dist2(px, py, pz, cx, cy, cz, ax, ay, az))
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        qx, qy, qz = apx - v * abx, apy - v * aby, apz - v * abz
        return qx * qx + qy * qy + qz * qz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        qx, qy, qz = apx - w * acx, apy - w * acy, apz - w * acz
        return qx * qx + qy * qy + qz * qz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        qx = bpx - w * (cx - bx)
        qy = bpy - w * (cy - by)
        qz = bpz - w * (cz - bz)
        return qx * qx + qy * qy + qz * qz
    # Inside the face region: the distance to the plane.
    s = nx * apx + ny * apy + nz * apz
    return s * s / nn


@njit(cache=True, parallel=True)
def point_triangle_dist2(points, V, F, tri):
    """Squared distance ``(N,)`` from ``points (N, 3)`` to triangle ``tri[n]`` of ``V, F``."""
    n = points.shape[0]
    out = np.empty(n)
    for p in prange(n):
        t = tri[p]
        a, b, c = F[t, 0], F[t, 1], F[t, 2]
        out[p] = _tri_dist2(
            points[p, 0], points[p, 1], points[p, 2],
            V[a, 0], V[a, 1], V[a, 2], V[b, 0], V[b, 1], V[b, 2], V[c, 0], V[c, 1], V[c, 2],
        )  # fmt: skip
    return out


@njit(cache=True)
def _plane_lists(lo_i, hi_i, nplanes):
    """CSR lists of the items whose index range ``[lo_i, hi_i]`` covers each plane."""
    counts = np.zeros(nplanes + 1, np.int64)
    for t in range(lo_i.shape[0]):
        for i in range(lo_i[t], hi_i[t] + 1):
            counts[i + 1] += 1
    for i in range(nplanes):
        counts[i + 1] += counts[i]
    items = np.empty(counts[nplanes], np.int64)
    fill = counts[:-1].copy()
    for t in range(lo_i.shape[0]):
        for i in range(lo_i[t], hi_i[t] + 1):
            items[fill[i]] = t
            fill[i] += 1
    return counts, items


@njit(cache=True)
def _item_ranges(lo, hi, origin, h, dims, radius):
    """Node index range ``[lo_i, hi_i]`` per axis of each box ``lo..hi (T, 3)`` grown by
    ``radius``, clipped to the grid; empty ranges come out with ``lo_i > hi_i``."""
    T = lo.shape[0]
    lo_i = np.empty((T, 3), np.int64)
    hi_i = np.empty((T, 3), np.int64)
    for t in range(T):
        for a in range(3):
            lo_i[t, a] = max(0, int(math.ceil((lo[t, a] - radius - origin[a]) / h)))
            hi_i[t, a] = min(dims[a] - 1, int(math.floor((hi[t, a] + radius - origin[a]) / h)))
    return lo_i, hi_i


@njit(cache=True, parallel=True)
def band_distance(V, F, origin, h, dims, radius):
    """Exact squared distance to the nearest triangle at every node within ``radius`` of
    the mesh; the nearest triangle's index there.

    Returns ``dist2 (nx, ny, nz) float64`` (``inf`` where no triangle came within reach;
    values above ``radius**2`` are upper bounds, not exact) and ``tri (nx, ny, nz) int32``
    (``-1`` where ``dist2`` is ``inf``). Work is split by x-planes, each thread owning
    whole planes, so no two threads write the same node.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    T = F.shape[0]
    tlo = np.empty((T, 3))
    thi = np.empty((T, 3))
    for t in range(T):
        for a in range(3):
            x0, x1, x2 = V[F[t, 0], a], V[F[t, 1], a], V[F[t, 2], a]
            tlo[t, a] = min(x0, min(x1, x2))
            thi[t, a] = max(x0, max(x1, x2))
    lo_i, hi_i = _item_ranges(tlo, thi, origin, h, dims, radius)
    starts, items = _plane_lists(lo_i[:, 0].copy(), hi_i[:, 0].copy(), nx)
    dist2 = np.full((nx, ny, nz), np.inf)
    tri = np.full((nx, ny, nz), -1, np.int32)
    r2 = radius * radius
    # Interleave the planes so every thread gets some of the busy middle ones (7919 is
    # prime, so this is a permutation unless it divides nx).
    order = np.arange(nx)
    if nx % 7919 != 0:
        order = (order * 7919) % nx
    for q in prange(nx):
        i = order[q]
        px = origin[0] + h * i
        for s in range(starts[i], starts[i + 1]):
            t = items[s]
            a, b, c = F[t, 0], F[t, 1], F[t, 2]
            ax, ay, az = V[a, 0], V[a, 1], V[a, 2]
            bx, by, bz = V[b, 0], V[b, 1], V[b, 2]
            cx, cy, cz = V[c, 0], V[c, 1], V[c, 2]
            # Unit normal for the cheap plane-distance rejection.
            ux, uy, uz = bx - ax, by - ay, bz - az
            vx, vy, vz = cx - ax, cy - ay, cz - az
            mx, my, mz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            mn = math.sqrt(mx * mx + my * my + mz * mz)
            if mn > 0.0:
                mx, my, mz = mx / mn, my / mn, mz / mn
            # Bounding sphere about the centroid for a cheap lateral rejection.
            gx, gy, gz = (ax + bx + cx) / 3.0, (ay + by + cy) / 3.0, (az + bz + cz) / 3.0
            rad = math.sqrt(max((ax - gx) ** 2 + (ay - gy) ** 2 + (az - gz) ** 2,
                                (bx - gx) ** 2 + (by - gy) ** 2 + (bz - gz) ** 2,
                                (cx - gx) ** 2 + (cy - gy) ** 2 + (cz - gz) ** 2))  # fmt: skip
            ex = px - gx
            for j in range(lo_i[t, 1], hi_i[t, 1] + 1):
                py = origin[1] + h * j
                ey = py - gy
                for k in range(lo_i[t, 2], hi_i[t, 2] + 1):
                    pz = origin[2] + h * k
                    best = min(dist2[i, j, k], r2)
                    ez = pz - gz
                    g = math.sqrt(ex * ex + ey * ey + ez * ez) - rad
                    if g > 0.0 and g * g >= best:
                        continue
                    if mn > 0.0:
                        e = mx * (px - ax) + my * (py - ay) + mz * (pz - az)
                        if e * e >= best:
                            continue
                    d = _tri_dist2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz)
                    if d < dist2[i, j, k]:
                        dist2[i, j, k] = d
                        tri[i, j, k] = t
    return dist2, tri


@njit(cache=True, parallel=True)
def far_distance(V, F, origin, h, dist2, tri, r2, ix, iy, iz):
    """Unsigned distance ``(nx, ny, nz) float32`` at every node: exact where
    ``dist2 <= r2`` (the band); elsewhere the distance to the nearest triangle of the
    nearest band node (``ix, iy, iz``, from a Euclidean distance transform), or to the
    node's own candidate triangle when that is nearer. Both are upper bounds on the true
    distance, and within a fraction of a cell of it."""
    nx, ny, nz = dist2.shape
    out = np.empty((nx, ny, nz), np.float32)
    for i in prange(nx):
        px = origin[0] + h * i
        for j in range(ny):
            py = origin[1] + h * j
            for k in range(nz):
                d = dist2[i, j, k]
                if d > r2:
                    pz = origin[2] + h * k
                    t = tri[ix[i, j, k], iy[i, j, k], iz[i, j, k]]
                    a, b, c = F[t, 0], F[t, 1], F[t, 2]
                    e = _tri_dist2(
                        px, py, pz,
                        V[a, 0], V[a, 1], V[a, 2], V[b, 0], V[b, 1], V[b, 2],
                        V[c, 0], V[c, 1], V[c, 2],
                    )  # fmt: skip
                    d = min(d, e)
                out[i, j, k] = math.sqrt(d)
    return out


@njit(cache=True, inline="always")
def _cell_end(c, s, n):
    return min(s * (c + 1), n - 1)


@njit(cache=True, inline="always")
def _cells(n, s):
    return max(1, (n - 2) // s + 1)


@njit(cache=True, parallel=True)
def surface_cells(udf, s, clear):
    """Coarse cells (``s`` nodes a side) that the surface may pass through: those with a
    node within ``clear`` of the mesh. ``(ncx, ncy, ncz) bool``; coarse cell ``(a, b, c)``
    spans fine nodes ``s a .. min(s (a + 1), n - 1)`` on each axis."""
    nx, ny, nz = udf.shape
    ncx, ncy, ncz = _cells(nx, s), _cells(ny, s), _cells(nz, s)
    out = np.zeros((ncx, ncy, ncz), np.bool_)
    for a in prange(ncx):
        for b in range(ncy):
            for c in range(ncz):
                hit = False
                for i in range(s * a, _cell_end(a, s, nx) + 1):
                    for j in range(s * b, _cell_end(b, s, ny) + 1):
                        for k in range(s * c, _cell_end(c, s, nz) + 1):
                            if udf[i, j, k] <= clear:
                                hit = True
                                break
                        if hit:
                            break
                    if hit:
                        break
                out[a, b, c] = hit
    return out


@njit(cache=True, parallel=True)
def cell_nodes(cells, s, nx, ny, nz):
    """``(nx, ny, nz) bool``: the fine nodes of the marked coarse ``cells``."""
    ncx, ncy, ncz = cells.shape
    out = np.zeros((nx, ny, nz), np.bool_)
    for a in prange(ncx):
        for b in range(ncy):
            for c in range(ncz):
                if not cells[a, b, c]:
                    continue
                for i in range(s * a, _cell_end(a, s, nx) + 1):
                    for j in range(s * b, _cell_end(b, s, ny) + 1):
                        for k in range(s * c, _cell_end(c, s, nz) + 1):
                            out[i, j, k] = True
    return out


@njit(cache=True, parallel=True)
def classify_cells(wc, surface, s, nx, ny, nz, lo_w, hi_w):
    """Sign of the nodes of the coarse cells that their corners' winding numbers decide.

    ``wc (ncx + 1, ncy + 1, ncz + 1)`` holds the winding number at the coarse lattice
    nodes. A cell the surface does not pass through (``~surface``) is decided when all
    eight corners are above ``hi_w`` (inside) or all below ``lo_w`` (outside); the margin
    covers the smooth variation of the winding number across holes.
    Returns ``sign (nx, ny, nz) int8``: -1 inside, +1 outside, 0 undecided.
    """
    ncx, ncy, ncz = surface.shape
    sign = np.zeros((nx, ny, nz), np.int8)
    for a in prange(ncx):
        for b in range(ncy):
            for c in range(ncz):
                if surface[a, b, c]:
                    continue
                wmin = 1e300
                wmax = -1e300
                for da in range(2):
                    for db in range(2):
                        for dc in range(2):
                            w = wc[a + da, b + db, c + dc]
                            wmin = min(wmin, w)
                            wmax = max(wmax, w)
                if wmin > hi_w:
                    v = -1
                elif wmax < lo_w:
                    v = 1
                else:
                    continue
                # Neighbouring cells share face nodes; a decided neighbour writes the same
                # sign there (or the winding number overrides it later), so the race is benign.
                for i in range(s * a, _cell_end(a, s, nx) + 1):
                    for j in range(s * b, _cell_end(b, s, ny) + 1):
                        for k in range(s * c, _cell_end(c, s, nz) + 1):
                            sign[i, j, k] = v
    return sign


@njit(cache=True, inline="always")
def _odd_axes(i, j, k, nx, ny, nz):
    """Axes on which node ``(i, j, k)`` is off the stride-2 lattice (odd and not last)."""
    m = 0
    if i % 2 == 1 and i != nx - 1:
        m += 1
    if j % 2 == 1 and j != ny - 1:
        m += 1
    if k % 2 == 1 and k != nz - 1:
        m += 1
    return m


@njit(cache=True)
def _lower(i, n):
    """The stride-2 lattice index at or just below node index ``i`` of ``n``."""
    if i % 2 == 1 and i != n - 1:
        return i - 1
    return i


@njit(cache=True, parallel=True)
def fine_needs(udf, surf2, h):
    """Nodes of the stride-2 surface cells whose winding number must be evaluated when the
    mesh is closed: the cells' corners, and the nodes no nearer to their lower corner than
    to the surface. ``(nx, ny, nz) bool``.

    On a closed mesh the winding number is constant on each surface-free region, and the
    ball of radius ``udf`` about a node is surface-free; a node farther from the surface
    than from its lower corner ``(2 floor(i/2), ...)`` (``h sqrt(m)`` away, ``m`` the axes
    where the node is off the lattice) has that corner's sign (see ``sign_from_corner``).
    """
    nx, ny, nz = udf.shape
    ncx, ncy, ncz = surf2.shape
    out = np.zeros((nx, ny, nz), np.bool_)
    for a in prange(ncx):
        for b in range(ncy):
            for c in range(ncz):
                if not surf2[a, b, c]:
                    continue
                for i in range(2 * a, _cell_end(a, 2, nx) + 1):
                    for j in range(2 * b, _cell_end(b, 2, ny) + 1):
                        for k in range(2 * c, _cell_end(c, 2, nz) + 1):
                            m = _odd_axes(i, j, k, nx, ny, nz)
                            if m == 0 or udf[i, j, k] <= 1.000001 * h * math.sqrt(m):
                                out[i, j, k] = True
    return out


@njit(cache=True, parallel=True)
def sign_from_corner(udf, sign, h):
    """Give every unsigned node off the stride-2 lattice the sign of its lower corner when
    it is farther from the surface than from that corner (closed meshes only: see
    ``fine_needs``). In place; lattice nodes are only read."""
    nx, ny, nz = udf.shape
    for p in prange(nx):
        i = np.int64(p)  # the prange index may be unsigned; i - 1 must stay an integer
        for j in range(ny):
            for k in range(nz):
                if sign[i, j, k] != 0:
                    continue
                m = _odd_axes(i, j, k, nx, ny, nz)
                if m == 0 or udf[i, j, k] <= 1.000001 * h * math.sqrt(m):
                    continue
                sign[i, j, k] = sign[_lower(i, nx), _lower(j, ny), _lower(k, nz)]
    return sign


@njit(cache=True, parallel=True)
def sign_from_corner_open(udf, sign, wgrid, h, A, B, margin):
    """``sign_from_corner`` for a mesh with boundary (open) edges ``A -> B (E, 3)``.

    Off the surface, the gradient of the winding number is a line integral over the
    boundary only (the solid angle's gradient is the Biot-Savart field of the boundary
    curve), so ``|grad w(y)| <= sum_e len_e / (4 pi dist(y, e)^2)``. Along the segment
    from a node to its lower corner (``delta`` long, inside the surface-free ball of radius
    ``udf``), ``w`` then changes by at most ``delta`` times that sum with every distance
    shortened by ``delta``. The node takes the corner's sign when the corner's winding
    number ``wgrid`` is farther from 1/2 than that bound plus ``margin``. In place.
    """
    nx, ny, nz = udf.shape
    E = A.shape[0]
    inv4pi = 1.0 / (4.0 * math.pi)
    for p in prange(nx):
        i = np.int64(p)  # the prange index may be unsigned; i - 1 must stay an integer
        for j in range(ny):
            for k in range(nz):
                if sign[i, j, k] != 0:
                    continue
                m = _odd_axes(i, j, k, nx, ny, nz)
                delta = h * math.sqrt(m)
                if m == 0 or udf[i, j, k] <= 1.000001 * delta:
                    continue
                ci, cj, ck = _lower(i, nx), _lower(j, ny), _lower(k, nz)
                wc = wgrid[ci, cj, ck]
                if not (wc == wc):  # NaN: the corner was not evaluated
                    continue
                px, py, pz = i * h, j * h, k * h  # grid frame: A, B are given in it
                total = 0.0
                ok = True
                for e in range(E):
                    d = math.sqrt(
                        _seg_dist2(px, py, pz, A[e, 0], A[e, 1], A[e, 2], B[e, 0], B[e, 1], B[e, 2])
                    )
                    if d <= delta:
                        ok = False
                        break
                    ln = math.sqrt(
                        (B[e, 0] - A[e, 0]) ** 2
                        + (B[e, 1] - A[e, 1]) ** 2
                        + (B[e, 2] - A[e, 2]) ** 2
                    )
                    total += ln / ((d - delta) * (d - delta))
                if ok and abs(wc - 0.5) > delta * inv4pi * total + margin:
                    sign[i, j, k] = -1 if wc > 0.5 else 1
    return sign


@njit(cache=True, parallel=True)
def apply_sign(udf, sign):
    """``udf`` with the sign of ``sign`` (-1 inside, +1 outside), in place; returns it."""
    nx, ny, nz = udf.shape
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                if sign[i, j, k] < 0:
                    udf[i, j, k] = -udf[i, j, k]
    return udf


@njit(cache=True, parallel=True)
def band_nearest_point(P, origin, h, dims, radius):
    """Nearest of the points ``P (M, 3)`` at every node within ``radius`` of one of them.

    Returns ``dist2 (nx, ny, nz) float64`` (``inf`` where no point came within reach) and
    ``idx (nx, ny, nz) int32`` (``-1`` there). Split by x-planes like ``band_distance``.
    """
    nx = dims[0]
    lo_i, hi_i = _item_ranges(P, P, origin, h, dims, radius)
    starts, items = _plane_lists(lo_i[:, 0].copy(), hi_i[:, 0].copy(), nx)
    dist2 = np.full((dims[0], dims[1], dims[2]), np.inf)
    idx = np.full((dims[0], dims[1], dims[2]), -1, np.int32)
    order = np.arange(nx)
    if nx % 7919 != 0:
        order = (order * 7919) % nx
    for q in prange(nx):
        i = order[q]
        px = origin[0] + h * i
        for s in range(starts[i], starts[i + 1]):
            t = items[s]
            dx = px - P[t, 0]
            for j in range(lo_i[t, 1], hi_i[t, 1] + 1):
                dy = origin[1] + h * j - P[t, 1]
                for k in range(lo_i[t, 2], hi_i[t, 2] + 1):
                    dz = origin[2] + h * k - P[t, 2]
                    d = dx * dx + dy * dy + dz * dz
                    if d < dist2[i, j, k]:
                        dist2[i, j, k] = d
                        idx[i, j, k] = t
    return dist2, idx


@njit(cache=True, parallel=True)
def nearest_vertex_grid(P, N, origin, h, dist2, idx, r2, ix, iy, iz):
    """The paper's signed distance (§3.2.1) at every node, ``(nx, ny, nz) float32``.

    The nearest point is exact where ``dist2 <= r2`` (the band); elsewhere it is the
    nearer of the node's own candidate and the nearest point of the nearest band node
    (``ix, iy, iz`` from a Euclidean distance transform). The value is ``|x - p|``,
    negative when ``(x - p) . n_p < 0``.
    """
    nx, ny, nz = dist2.shape
    out = np.empty((nx, ny, nz), np.float32)
    for i in prange(nx):
        px = origin[0] + h * i
        for j in range(ny):
            py = origin[1] + h * j
            for k in range(nz):
                pz = origin[2] + h * k
                v = idx[i, j, k]
                d = dist2[i, j, k]
                if d > r2:
                    u = idx[ix[i, j, k], iy[i, j, k], iz[i, j, k]]
                    e = (px - P[u, 0]) ** 2 + (py - P[u, 1]) ** 2 + (pz - P[u, 2]) ** 2
                    if e < d:
                        d = e
                        v = u
                dot = (px - P[v, 0]) * N[v, 0] + (py - P[v, 1]) * N[v, 1] + (pz - P[v, 2]) * N[v, 2]
                out[i, j, k] = -math.sqrt(d) if dot < 0.0 else math.sqrt(d)
    return out


@njit(cache=True, parallel=True)
def nearest_vertex_sdf(points, verts, normals, idx):
    """The paper's signed distance (§3.2.1) at ``points (N, 3)`` given the nearest vertex
    ``idx (N,)``: ``|x - v|``, negative when ``(x - v) . n_v < 0`` (inside)."""
    n = points.shape[0]
    out = np.empty(n)
    for p in prange(n):
        v = idx[p]
        dx = points[p, 0] - verts[v, 0]
        dy = points[p, 1] - verts[v, 1]
        dz = points[p, 2] - verts[v, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if dx * normals[v, 0] + dy * normals[v, 1] + dz * normals[v, 2] < 0.0:
            d = -d
        out[p] = d
    return out
