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
