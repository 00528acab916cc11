"""Plain numpy versions of the signed distance kernels (``_sdf_kernels.py``), for the tests.

Slow and obvious: every triangle against every point, every vertex against every point.
"""

from __future__ import annotations

import numpy as np


def segment_distance(p, a, b):
    """Distance ``(N,)`` from ``p (N, 3)`` to the segment ``a b`` (each ``(3,)``)."""
    u = b - a
    uu = u @ u
    t = np.zeros(len(p)) if uu == 0 else np.clip((p - a) @ u / uu, 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * u, axis=1)


def triangle_distance(p, a, b, c):
    """Distance ``(N,)`` from ``p (N, 3)`` to the triangle ``a b c``: the distance to the
    plane where the projection falls inside the triangle, else the nearest edge."""
    p = np.asarray(p, float)
    edges = np.minimum(
        np.minimum(segment_distance(p, a, b), segment_distance(p, b, c)),
        segment_distance(p, c, a),
    )
    n = np.cross(b - a, c - a)
    nn = n @ n
    if nn <= 1e-24 * (np.sum((b - a) ** 2) + np.sum((c - a) ** 2)) ** 2:
        return edges
    s = (p - a) @ n / nn
    q = p - s[:, None] * n  # projection on the plane
    # Barycentric coordinates of the projection.
    v0, v1, v2 = b - a, c - a, q - a
    d00, d01, d11 = v0 @ v0, v0 @ v1, v1 @ v1
    d20, d21 = v2 @ v0, v2 @ v1
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (v >= 0) & (w >= 0) & (v + w <= 1)
    plane = np.abs(s) * np.sqrt(nn)
    return np.where(inside, plane, edges)


def mesh_distance(p, V, F):
    """Unsigned distance ``(N,)`` from ``p (N, 3)`` to the mesh ``V, F``: every triangle."""
    out = np.full(len(p), np.inf)
    for f in F:
        out = np.minimum(out, triangle_distance(p, V[f[0]], V[f[1]], V[f[2]]))
    return out


def winding_number(p, V, F):
    """Generalised winding number ``(N,)``: the sum of the triangles' signed solid angles
    over 4 pi (van Oosterom and Strackee)."""
    total = np.zeros(len(p))
    for f in F:
        a, b, c = V[f[0]] - p, V[f[1]] - p, V[f[2]] - p
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("ij,ij->i", a, b) * lc
            + np.einsum("ij,ij->i", b, c) * la
            + np.einsum("ij,ij->i", c, a) * lb
        )
        total += 2.0 * np.arctan2(det, den)
    return total / (4.0 * np.pi)


def nearest_vertex_sdf(p, P, N):
    """The paper's formula (§3.2.1) by brute force: ``|x - v|`` for the nearest point ``v``,
    negative when ``(x - v) . n_v < 0``."""
    d = np.linalg.norm(p[:, None, :] - P[None, :, :], axis=2)
    i = d.argmin(axis=1)
    out = d[np.arange(len(p)), i]
    inside = np.einsum("ij,ij->i", p - P[i], N[i]) < 0
    return np.where(inside, -out, out)


# --- the sign pass's cell kernels: plain loops over the coarse cells, numpy within them ---


def _cell_slices(a, b, c, s, shape):
    """The fine nodes of coarse cell ``(a, b, c)``: ``s a .. min(s (a + 1), n - 1)`` an axis."""
    return tuple(slice(s * q, min(s * (q + 1), n - 1) + 1) for q, n in zip((a, b, c), shape))


def surface_cells(udf, s, clear):
    """Coarse cells with a node within ``clear``: ``(ncx, ncy, ncz) bool``."""
    nc = [max(1, (n - 2) // s + 1) for n in udf.shape]
    out = np.zeros(nc, bool)
    for a, b, c in np.ndindex(*nc):
        out[a, b, c] = (udf[_cell_slices(a, b, c, s, udf.shape)] <= clear).any()
    return out


def cell_nodes(cells, s, nx, ny, nz):
    """The fine nodes of the marked coarse cells."""
    out = np.zeros((nx, ny, nz), bool)
    for a, b, c in zip(*np.nonzero(cells), strict=True):
        out[_cell_slices(a, b, c, s, out.shape)] = True
    return out


def classify_cells(wc, surface, s, nx, ny, nz, lo_w, hi_w):
    """Sign of the nodes of the cells decided by their corners (NaN corners skipped); cells
    in C order, a later cell's write winning on shared nodes."""
    sign = np.zeros((nx, ny, nz), np.int8)
    for a, b, c in np.ndindex(*surface.shape):
        if surface[a, b, c]:
            continue
        w = wc[a : a + 2, b : b + 2, c : c + 2].astype(np.float64)
        w = w[~np.isnan(w)]
        lo = w.min() if len(w) else 1e300
        hi = w.max() if len(w) else -1e300
        if lo > hi_w:
            sign[_cell_slices(a, b, c, s, sign.shape)] = -1
        elif hi < lo_w:
            sign[_cell_slices(a, b, c, s, sign.shape)] = 1
    return sign


def odd_axes(shape):
    """Per node, the axes on which it is off the stride-2 lattice (odd and not last)."""
    m = np.zeros(shape, np.int64)
    for axis, n in enumerate(shape):
        i = np.arange(n)
        odd = (i % 2 == 1) & (i != n - 1)
        m += odd.reshape([-1 if a == axis else 1 for a in range(3)])
    return m


def lower_corner(shape):
    """Per axis, the stride-2 lattice index at or just below each node index."""
    return [np.where((np.arange(n) % 2 == 1) & (np.arange(n) != n - 1), np.arange(n) - 1,
                     np.arange(n)) for n in shape]  # fmt: skip


def fine_needs(udf, surf2, h):
    """Nodes of the stride-2 surface cells that are corners, or no farther from the surface
    than from their lower corner."""
    m = odd_axes(udf.shape)
    near = udf.astype(np.float64) <= 1.000001 * h * np.sqrt(m)
    return cell_nodes(surf2, 2, *udf.shape) & ((m == 0) | near)


def sign_from_corner(udf, sign, h):
    """Unsigned off-lattice nodes farther from the surface than from their lower corner
    take its sign (a new array)."""
    m = odd_axes(udf.shape)
    far = udf.astype(np.float64) > 1.000001 * h * np.sqrt(m)
    li, lj, lk = lower_corner(udf.shape)
    corner = sign[np.ix_(li, lj, lk)]
    return np.where((sign == 0) & (m > 0) & far, corner, sign).astype(np.int8)


def sign_from_corner_open(udf, sign, wgrid, h, A, B, margin):
    """``sign_from_corner`` bounded by the boundary edges' Biot-Savart sum (a new array)."""
    out = sign.copy()
    m = odd_axes(udf.shape)
    li, lj, lk = lower_corner(udf.shape)
    for i, j, k in zip(*np.nonzero((sign == 0) & (m > 0)), strict=True):
        delta = h * np.sqrt(m[i, j, k])
        if udf[i, j, k] <= 1.000001 * delta:
            continue
        wc = float(wgrid[li[i], lj[j], lk[k]])
        if np.isnan(wc):
            continue
        p = np.array([i, j, k], float) * h
        d = np.array([segment_distance(p[None], a, b)[0] for a, b in zip(A, B, strict=True)])
        if (d <= delta).any():
            continue
        bound = delta / (4 * np.pi) * np.sum(np.linalg.norm(B - A, axis=1) / (d - delta) ** 2)
        if abs(wc - 0.5) > bound + margin:
            out[i, j, k] = -1 if wc > 0.5 else 1
    return out


def band_nearest_point(P, origin, h, dims, radius):
    """Per node, the nearest (first on ties) of the points whose box grown by ``radius``
    holds the node: ``dist2`` (``inf`` where none) and ``idx`` (``-1``)."""
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in dims], indexing="ij"), -1).reshape(-1, 3)
    lo = np.maximum(0, np.ceil((P - radius - origin) / h)).astype(np.int64)
    hi = np.minimum(np.asarray(dims) - 1, np.floor((P + radius - origin) / h)).astype(np.int64)
    x = origin + h * ijk
    d = ((x[:, None, :] - P[None, :, :]) ** 2).sum(-1)
    ok = ((ijk[:, None, :] >= lo[None]) & (ijk[:, None, :] <= hi[None])).all(-1)
    d = np.where(ok, d, np.inf)
    idx = np.where(np.isfinite(d).any(1), d.argmin(1), -1).astype(np.int32)
    return d.min(1).reshape(tuple(dims)), idx.reshape(tuple(dims))
