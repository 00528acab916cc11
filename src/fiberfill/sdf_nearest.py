"""The paper's nearest-vertex signed distance (§3.2) on a grid: the nearest surface point
and its normal give each node's distance and sign. A mesh is first subdivided (Loop) until
its vertices are dense enough for the formula; a point cloud with normals is used as it
is."""

from __future__ import annotations

import logging
import time

import numpy as np

from ._util import FiberfillError
from .kernels import sdf as _sdf_kernels
from .shapes import Mesh

log = logging.getLogger(__name__)

#: Loop subdivision (nearest-vertex method) stops when the mean edge is below this many
#: cells: then the formula's overestimate between vertices (up to edge / sqrt 3 on the
#: surface) stays under a third of a cell, about the grid's own interpolation error.
NV_SPACING_CELLS = 0.5
#: At most this many Loop levels, and no level that would pass this many faces.
NV_MAX_LEVELS = 3
NV_MAX_FACES = 4_000_000


def nearest_vertex_values(points, normals, origin, h, dims, info, progress, band_cells):
    """The paper's formula at every node: nearest surface point and its normal, found
    exactly within ``band_cells`` cells (``sdf.BAND_CELLS``) of a point and through the
    nearest band node farther out (the same route as the exact method's distance)."""
    from scipy import ndimage

    t = time.perf_counter()
    dims = np.asarray(dims, np.int64)
    radius = band_cells * h
    dist2, idx = _sdf_kernels.band_nearest_point(points, origin, float(h), dims, float(radius))
    band = dist2 <= radius * radius
    if progress is not None:
        progress(0.4)
    ix, iy, iz = ndimage.distance_transform_edt(~band, return_distances=False, return_indices=True)
    values = _sdf_kernels.nearest_vertex_grid(
        points, normals, origin, float(h), dist2, idx, float(radius * radius), ix, iy, iz
    )
    if progress is not None:
        progress(1.0)
    info.update(surface_points=int(len(points)), query_seconds=time.perf_counter() - t)
    return values


def weld(vertices, faces):
    """Merge vertices at exactly the same position; drop faces that collapse."""
    rows = np.ascontiguousarray(vertices).view(np.dtype((np.void, 24))).reshape(-1)
    _, first, inv = np.unique(rows, return_index=True, return_inverse=True)
    uniq = vertices[first]
    f = inv.reshape(-1)[faces]
    ok = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    return uniq, np.ascontiguousarray(f[ok])


def _singular_reason(F):
    """Why Loop subdivision does not apply to faces ``F`` (None if it does): non-manifold
    edges or vertices, or boundary edges (paper: no subdivision at singular points)."""
    import igl

    e = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(e[:, 0] * (int(F.max()) + 1) + e[:, 1], return_counts=True)
    if (counts > 2).any():
        return f"{int((counts > 2).sum())} non-manifold edges"
    if (counts == 1).any():
        return f"{int((counts == 1).sum())} boundary edges"
    if not np.asarray(igl.is_vertex_manifold(F)).all():
        return "non-manifold vertices"
    return None


def _mean_edge(V, F):
    e = V[F[:, [1, 2, 0]]] - V[F]
    return float(np.sqrt((e * e).sum(-1)).mean())


def dense_surface(
    mesh: Mesh, spacing: float, info: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Surface vertices and unit normals for the paper's formula (§3.2.1).

    Duplicate vertices are welded, then the mesh is Loop-subdivided until its mean edge
    length is at most ``spacing`` (at most :data:`NV_MAX_LEVELS` levels and
    :data:`NV_MAX_FACES` faces). A mesh with non-manifold edges or vertices or with
    boundary edges is not subdivided (the paper skips meshes with singular points).

    Parameters
    ----------
    mesh : Mesh
    spacing : float
        Target mean edge length, > 0.
    info : dict, optional
        Receives ``loop_levels``, ``loop_skipped`` (the reason, or None) and
        ``mean_edge``.

    Returns
    -------
    points : (P, 3) float64
    normals : (P, 3) float64
        Angle-weighted vertex normals, unit length.
    """
    import igl

    if not (np.isfinite(spacing) and spacing > 0):
        raise FiberfillError(f"vertex spacing is {spacing!r}; it must be a number > 0")
    V, F = weld(mesh.vertices, mesh.faces)
    reason = _singular_reason(F)
    levels = 0
    if reason is None:
        while _mean_edge(V, F) > spacing and levels < NV_MAX_LEVELS and 4 * len(F) <= NV_MAX_FACES:
            V, F = igl.loop(V, F)
            levels += 1
    N = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE)
    edge = _mean_edge(V, F)
    N = np.nan_to_num(np.asarray(N, float))
    # Vertices without a usable normal (unreferenced, or in a degenerate fan) cannot give
    # the formula a sign; leave them out.
    used = np.zeros(len(V), bool)
    used[F.reshape(-1)] = True
    ln = np.linalg.norm(N, axis=1)
    keep = used & (ln > 0)
    V, N = V[keep], N[keep] / ln[keep, None]
    if info is not None:
        info.update(loop_levels=levels, loop_skipped=reason, mean_edge=edge)
    log.info(
        "nearest-vertex surface: %d vertices after %d Loop levels%s",
        len(V),
        levels,
        f" (subdivision skipped: {reason})" if reason else "",
    )
    return np.ascontiguousarray(V), np.ascontiguousarray(N)
