"""Kernels of the signed distance build (``sdf.py``), compiled in ``_core``
(``src/native/sdf_kernels.cpp``): arrays in, arrays out.

``sdf.py`` prepares the inputs; each function here checks what its kernel relies on
(dtypes, shapes, index bounds), converts what it may (``np.ascontiguousarray``), allocates
the outputs and calls ``_core`` with the thread count of ``_threads.threads()``. The kernels
release the GIL; their results do not depend on the thread count.
``tests/reference_sdf.py`` holds a plain numpy version of each kernel for the tests.

Grid convention: node ``(i, j, k)`` sits at ``origin + h * (i, j, k)``.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._threads import threads

#: The most items (triangles, points) a band kernel indexes: its index grid is int32.
MAX_ITEMS = 2**31 - 1


def _rows3(x, name):
    """``x`` as C-contiguous float64 ``(N, 3)``."""
    x = np.ascontiguousarray(x, np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{name} has shape {x.shape}; (N, 3) is required")
    return x


def _indices(x, n, name, shape=None, dtype=np.int64):
    """Integer array ``x`` checked to lie in ``[0, n)`` (and to have ``shape``), as
    C-contiguous ``dtype``."""
    x = np.asarray(x)
    if x.dtype.kind not in "iu":
        raise ValueError(f"{name} has dtype {x.dtype}; integer indices are required")
    if shape is not None and x.shape != tuple(shape):
        raise ValueError(f"{name} has shape {x.shape}; {tuple(shape)} is required")
    if x.size and (int(x.min()) < 0 or int(x.max()) >= n):
        raise ValueError(
            f"{name} holds indices in [{int(x.min())}, {int(x.max())}]; [0, {n}) is required"
        )
    return np.ascontiguousarray(x, dtype)


def _mesh(V, F):
    """Vertices ``(nv, 3)`` float64 and faces ``(T, 3)`` int64 with indices in ``[0, nv)``."""
    V = _rows3(V, "V")
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"F has shape {F.shape}; (T, 3) is required")
    return V, _indices(F, V.shape[0], "F")


def _origin(origin):
    origin = np.ascontiguousarray(origin, np.float64).reshape(-1)
    if origin.shape != (3,):
        raise ValueError(f"origin has {origin.size} values; 3 are required")
    return origin


def _spacing(h, name="h"):
    h = float(h)
    if not (math.isfinite(h) and h > 0.0):
        raise ValueError(f"{name} is {h!r}; a finite spacing > 0 is required")
    return h


def _dims(dims):
    d = np.asarray(dims).reshape(-1)
    if d.shape != (3,) or d.dtype.kind not in "iu" or (d < 0).any():
        raise ValueError(f"dims is {dims!r}; three whole numbers >= 0 are required")
    return tuple(int(n) for n in d)


def _radius(radius):
    radius = float(radius)
    if not (math.isfinite(radius) and radius >= 0.0):
        raise ValueError(f"radius is {radius!r}; a finite number >= 0 is required")
    return radius


def _stride(s):
    if isinstance(s, bool) or int(s) != s or int(s) < 1:
        raise ValueError(f"stride s is {s!r}; a whole number >= 1 is required")
    return int(s)


def _grid(x, name, dtypes=(np.float32, np.float64)):
    """A 3-D grid as C-contiguous, its dtype kept where it is one of ``dtypes`` (else the
    first of them that is float64, or the last)."""
    x = np.asarray(x)
    if x.ndim != 3:
        raise ValueError(f"{name} has shape {x.shape}; (nx, ny, nz) is required")
    if x.dtype not in dtypes:
        x = x.astype(np.float64 if np.float64 in dtypes else dtypes[-1])
    return np.ascontiguousarray(x)


def _flags(x, name, shape=None):
    """A boolean grid (any dtype: its truth values) as C-contiguous bool."""
    x = np.asarray(x)
    if x.ndim != 3:
        raise ValueError(f"{name} has shape {x.shape}; 3 dimensions are required")
    if shape is not None and x.shape != tuple(shape):
        raise ValueError(f"{name} has shape {x.shape}; {tuple(shape)} is required")
    return np.ascontiguousarray(x if x.dtype == np.bool_ else x != 0)


def _writable(x, name, dtypes, shape):
    """An array written in place: it must already be C-contiguous, writeable, of one of
    ``dtypes`` and of ``shape`` (a converted copy would take the writes)."""
    if not isinstance(x, np.ndarray) or x.dtype not in dtypes:
        what = getattr(x, "dtype", type(x).__name__)
        raise ValueError(f"{name} is {what}; a {' or '.join(map(str, dtypes))} array is required")
    if not (x.flags.c_contiguous and x.flags.writeable):
        raise ValueError(f"{name} must be C-contiguous and writeable (it is written in place)")
    if x.shape != tuple(shape):
        raise ValueError(f"{name} has shape {x.shape}; {tuple(shape)} is required")
    return x


def _index_grid(x, shape, name):
    """An int index grid of ``shape`` as C-contiguous int32; the kernel checks the values
    it reads (where they are int32 already; others are range-checked here first)."""
    x = np.asarray(x)
    if x.shape != tuple(shape) or x.dtype.kind not in "iu":
        raise ValueError(f"{name} is {x.dtype} {x.shape}; integer {tuple(shape)} is required")
    if x.dtype != np.int32 and x.size and (int(x.min()) < -(2**31) or int(x.max()) >= 2**31):
        raise ValueError(f"{name} holds values beyond int32")
    return np.ascontiguousarray(x, np.int32)


def point_triangle_dist2(points, V, F, tri):
    """Squared distance ``(N,)`` from ``points (N, 3)`` to triangle ``tri[n]`` of ``V, F``."""
    points = _rows3(points, "points")
    V, F = _mesh(V, F)
    tri = _indices(tri, F.shape[0], "tri", shape=(points.shape[0],))
    out = np.empty(points.shape[0])
    _core.sdf_point_triangle_dist2(points, V, F, tri, out, threads())
    return out


def band_distance(V, F, origin, h, dims, radius):
    """Exact squared distance to the nearest triangle at every node within ``radius`` of
    the mesh; the nearest triangle's index there.

    Returns ``dist2 (nx, ny, nz) float64`` (``inf`` where no triangle came within reach;
    values above ``radius**2`` are upper bounds, not exact) and ``tri (nx, ny, nz) int32``
    (``-1`` where ``dist2`` is ``inf``). Work is split by x-planes, each thread owning
    whole planes, so no two threads write the same node.
    """
    V, F = _mesh(V, F)
    origin, h, shape, radius, dist2, tri = _band(origin, h, dims, radius, F.shape[0], "triangles")
    _core.sdf_band_distance(V, F, origin, h, *shape, radius, dist2, tri, threads())
    return dist2, tri


def far_distance(V, F, origin, h, dist2, tri, r2, ix, iy, iz):
    """Unsigned distance ``(nx, ny, nz) float32`` at every node: exact where
    ``dist2 <= r2`` (the band); elsewhere the distance to the nearest triangle of the
    nearest band node (``ix, iy, iz``, from a Euclidean distance transform), or to the
    node's own candidate triangle when that is nearer. Both are upper bounds on the true
    distance, and within a fraction of a cell of it."""
    V, F = _mesh(V, F)
    origin, h = _origin(origin), float(h)
    dist2 = _grid(dist2, "dist2", (np.float64,))
    shape = dist2.shape
    tri = _index_grid(tri, shape, "tri")
    ix, iy, iz = (_index_grid(a, shape, n) for a, n in ((ix, "ix"), (iy, "iy"), (iz, "iz")))
    out = np.empty(shape, np.float32)
    if not _core.sdf_far_distance(V, F, origin, h, dist2, tri, float(r2), ix, iy, iz, out,
                                  threads()):  # fmt: skip
        raise ValueError(
            "far_distance: a node's nearest band node (ix, iy, iz) is off the grid or has "
            "no triangle (tri < 0 or >= the face count)"
        )
    return out


def _cells(n, s):
    return max(1, (n - 2) // s + 1)


def surface_cells(udf, s, clear):
    """Coarse cells (``s`` nodes a side) that the surface may pass through: those with a
    node within ``clear`` of the mesh. ``(ncx, ncy, ncz) bool``; coarse cell ``(a, b, c)``
    spans fine nodes ``s a .. min(s (a + 1), n - 1)`` on each axis."""
    udf = _grid(udf, "udf")
    s = _stride(s)
    out = np.empty(tuple(_cells(n, s) for n in udf.shape), np.bool_)
    _core.sdf_surface_cells(udf, s, float(clear), out, threads())
    return out


def cell_nodes(cells, s, nx, ny, nz):
    """``(nx, ny, nz) bool``: the fine nodes of the marked coarse ``cells``."""
    cells = _flags(cells, "cells")
    s = _stride(s)
    shape = _dims((nx, ny, nz))
    out = np.empty(shape, np.bool_)
    _core.sdf_cell_nodes(cells, s, out, threads())
    return out


def classify_cells(wc, surface, s, nx, ny, nz, lo_w, hi_w):
    """Sign of the nodes of the coarse cells that their corners' winding numbers decide.

    ``wc (ncx + 1, ncy + 1, ncz + 1)`` holds the winding number at the coarse lattice
    nodes. A cell the surface does not pass through (``~surface``) is decided when all
    eight corners are above ``hi_w`` (inside) or all below ``lo_w`` (outside); the margin
    covers the smooth variation of the winding number across holes.
    Returns ``sign (nx, ny, nz) int8``: -1 inside, +1 outside, 0 undecided.

    Neighbouring cells share face nodes; where two decided cells would give one a
    different sign (only possible through NaN corners, which the min and max skip), the
    node keeps the one the serial loop over ``(a, b, c)`` leaves, on any thread count.
    """
    wc = _grid(wc, "wc")
    surface = _flags(surface, "surface")
    if any(w < c + 1 for w, c in zip(wc.shape, surface.shape, strict=True)):
        raise ValueError(
            f"wc has shape {wc.shape}; at least {tuple(c + 1 for c in surface.shape)} "
            f"(the corners of surface {surface.shape}) is required"
        )
    s = _stride(s)
    sign = np.empty(_dims((nx, ny, nz)), np.int8)
    _core.sdf_classify_cells(wc, surface, s, float(lo_w), float(hi_w), sign, threads())
    return sign


def fine_needs(udf, surf2, h):
    """Nodes of the stride-2 surface cells whose winding number must be evaluated when the
    mesh is closed: the cells' corners, and the nodes no nearer to their lower corner than
    to the surface. ``(nx, ny, nz) bool``.

    On a closed mesh the winding number is constant on each surface-free region, and the
    ball of radius ``udf`` about a node is surface-free; a node farther from the surface
    than from its lower corner ``(2 floor(i/2), ...)`` (``h sqrt(m)`` away, ``m`` the axes
    where the node is off the lattice) has that corner's sign (see ``sign_from_corner``).
    """
    udf = _grid(udf, "udf")
    surf2 = _flags(surf2, "surf2")
    out = np.empty(udf.shape, np.bool_)
    _core.sdf_fine_needs(udf, surf2, float(h), out, threads())
    return out


def sign_from_corner(udf, sign, h):
    """Give every unsigned node off the stride-2 lattice the sign of its lower corner when
    it is farther from the surface than from that corner (closed meshes only: see
    ``fine_needs``). In place on ``sign (nx, ny, nz) int8``; lattice nodes are only read.
    Returns ``sign``."""
    udf = _grid(udf, "udf")
    _writable(sign, "sign", (np.int8,), udf.shape)
    _core.sdf_sign_from_corner(udf, sign, float(h), threads())
    return sign


def sign_from_corner_open(udf, sign, wgrid, h, A, B, margin):
    """``sign_from_corner`` for a mesh with boundary (open) edges ``A -> B (E, 3)``.

    Off the surface, the gradient of the winding number is a line integral over the
    boundary only (the solid angle's gradient is the Biot-Savart field of the boundary
    curve), so ``|grad w(y)| <= sum_e len_e / (4 pi dist(y, e)^2)``. Along the segment
    from a node to its lower corner (``delta`` long, inside the surface-free ball of radius
    ``udf``), ``w`` then changes by at most ``delta`` times that sum with every distance
    shortened by ``delta``. The node takes the corner's sign when the corner's winding
    number ``wgrid`` is farther from 1/2 than that bound plus ``margin``. In place;
    returns ``sign``.
    """
    udf = _grid(udf, "udf")
    _writable(sign, "sign", (np.int8,), udf.shape)
    wgrid = _grid(wgrid, "wgrid")
    if wgrid.shape != udf.shape:
        raise ValueError(f"wgrid has shape {wgrid.shape}; {udf.shape} is required")
    A, B = _rows3(A, "A"), _rows3(B, "B")
    if A.shape != B.shape:
        raise ValueError(f"A has shape {A.shape} and B {B.shape}; the same is required")
    _core.sdf_sign_from_corner_open(udf, sign, wgrid, float(h), A, B, float(margin), threads())
    return sign


def apply_sign(udf, sign):
    """``udf`` with the sign of ``sign`` (-1 inside, +1 outside), in place; returns it."""
    _writable(udf, "udf", (np.float32, np.float64), np.shape(udf))
    if udf.ndim != 3:
        raise ValueError(f"udf has shape {udf.shape}; (nx, ny, nz) is required")
    sign = np.asarray(sign)
    if sign.shape != udf.shape or sign.dtype.kind not in "iub":
        raise ValueError(f"sign is {sign.dtype} {sign.shape}; integer {udf.shape} is required")
    if sign.dtype != np.int8:
        sign = np.where(sign < 0, -1, 0).astype(np.int8)
    _core.sdf_apply_sign(udf, np.ascontiguousarray(sign), threads())
    return udf


def band_nearest_point(P, origin, h, dims, radius):
    """Nearest of the points ``P (M, 3)`` at every node within ``radius`` of one of them.

    Returns ``dist2 (nx, ny, nz) float64`` (``inf`` where no point came within reach) and
    ``idx (nx, ny, nz) int32`` (``-1`` there). Split by x-planes like ``band_distance``.
    """
    P = _rows3(P, "P")
    origin, h, shape, radius, dist2, idx = _band(origin, h, dims, radius, P.shape[0], "points")
    _core.sdf_band_nearest_point(P, origin, h, *shape, radius, dist2, idx, threads())
    return dist2, idx


def _band(origin, h, dims, radius, items, what):
    """The checked grid arguments of a band kernel over ``items`` triangles or points, and
    its outputs: ``dist2`` and the nearest item's index per node."""
    if items > MAX_ITEMS:
        raise ValueError(f"{items} {what}; at most {MAX_ITEMS} are supported")
    origin, h, radius = _origin(origin), _spacing(h), _radius(radius)
    shape = _dims(dims)
    return origin, h, shape, radius, np.empty(shape), np.empty(shape, np.int32)


def nearest_vertex_grid(P, N, origin, h, dist2, idx, r2, ix, iy, iz):
    """The paper's signed distance (§3.2.1) at every node, ``(nx, ny, nz) float32``.

    The nearest point is exact where ``dist2 <= r2`` (the band); elsewhere it is the
    nearer of the node's own candidate and the nearest point of the nearest band node
    (``ix, iy, iz`` from a Euclidean distance transform). The value is ``|x - p|``,
    negative when ``(x - p) . n_p < 0``.
    """
    P, N = _rows3(P, "P"), _rows3(N, "N")
    if N.shape != P.shape:
        raise ValueError(f"N has shape {N.shape}; {P.shape} (one normal a point) is required")
    origin, h = _origin(origin), float(h)
    dist2 = _grid(dist2, "dist2", (np.float64,))
    shape = dist2.shape
    idx = _index_grid(idx, shape, "idx")
    ix, iy, iz = (_index_grid(a, shape, n) for a, n in ((ix, "ix"), (iy, "iy"), (iz, "iz")))
    out = np.empty(shape, np.float32)
    if not _core.sdf_nearest_vertex_grid(P, N, origin, h, dist2, idx, float(r2), ix, iy, iz,
                                         out, threads()):  # fmt: skip
        raise ValueError(
            "nearest_vertex_grid: a node's nearest point (idx) or nearest band node "
            "(ix, iy, iz) is off the point set or the grid"
        )
    return out


def nearest_vertex_sdf(points, verts, normals, idx):
    """The paper's signed distance (§3.2.1) at ``points (N, 3)`` given the nearest vertex
    ``idx (N,)``: ``|x - v|``, negative when ``(x - v) . n_v < 0`` (inside)."""
    points = _rows3(points, "points")
    verts, normals = _rows3(verts, "verts"), _rows3(normals, "normals")
    if normals.shape != verts.shape:
        raise ValueError(f"normals have shape {normals.shape}; {verts.shape} is required")
    idx = _indices(idx, verts.shape[0], "idx", shape=(points.shape[0],))
    out = np.empty(points.shape[0])
    _core.sdf_nearest_vertex_sdf(points, verts, normals, idx, out, threads())
    return out
