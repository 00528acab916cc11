"""Signed distance grids (paper §3.2, SPEC §3): build them from a shape, sample them.

The fit reads the signed distance millions of times, so it reads a regular node grid by
trilinear interpolation rather than the mesh. Outside the grid the sampled value is the
boundary value plus the distance to the grid box, so a fiber tip that leaves the grid is
still pulled back.

Two ways to build a mesh's grid (``method=``; ``docs/sdf.md`` compares them):

``"exact"`` (the default)
    Exact point-to-triangle distance at every node within :data:`BAND_CELLS` cells of the
    surface; farther out, the distance to the nearest triangle of the nearest band node
    (found by a Euclidean distance transform). The sign is the generalised winding number
    (``> 1/2`` inside), evaluated on a stride-4 lattice, refined to stride 2 and then to
    every node only in the cells the surface may cross or whose corners disagree; a node
    farther from the surface than from a lattice corner takes the corner's sign when the
    mesh is closed, or when the boundary's bound on the winding number's drift allows it.
``"nearest-vertex"``
    The paper's formula (§3.2.1): distance to the nearest surface vertex, negative when
    ``(x - v) . n_v < 0``, after Loop subdivision until the mean edge is at most
    :data:`NV_SPACING_CELLS` of a cell. Point clouds with normals always use it.

Mesh grids are cached on disk (``cache.py``) under a key of the mesh content, transform,
resolution, padding and method.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import _threads
from . import cache as _cache
from ._util import FiberfillError
from .kernels import fit as _kernels
from .kernels import sdf as _sdf_kernels
from .sdf_nearest import (
    NV_MAX_LEVELS,
    NV_SPACING_CELLS,
    dense_surface,
    nearest_vertex_values,
    weld,
)
from .shapes import Mesh, PointCloud, Shape

__all__ = [
    "SDFGrid",
    "sdf_grid",
    "grid_padding",
    "METHODS",
    "dense_surface",
    "NV_MAX_LEVELS",
    "NV_SPACING_CELLS",
]

#: Grid build methods for meshes (``--sdf``).
METHODS = ("exact", "nearest-vertex")
#: Grid cells along the longest side of the shape's box: the fit's grid error at the
#: default is a small share of a fiber segment (docs/sdf.md).
DEFAULT_RESOLUTION = 128
#: Half-width of the exact band, in cells: every node this close to the mesh gets its
#: exact distance, so the trilinear stencil of any point within two cells is exact.
BAND_CELLS = 3.0
#: Node stride of the coarse winding-number lattice (even: the next level is half of it).
SIGN_STRIDE = 4
#: A coarse cell may hold surface when one of its nodes is this close (cells) to the
#: mesh: any point of a cell lies within sqrt(3)/2 cell of one of its nodes.
CLEAR_CELLS = 0.87
#: A coarse cell is decided when all its corners' winding numbers are beyond 1/2 by this.
SIGN_MARGIN = 0.1
#: Near an open mesh a node takes its lower corner's sign only when the corner's winding
#: number clears 1/2 by the bound on its change plus this (``sign_from_corner_open``):
#: slack for the fast winding number's own error.
OPEN_SIGN_MARGIN = 0.02
#: A mesh is an open sheet, and rejected, when its winding number stays below this on
#: the grid. The bare rule "never above 1/2" lets every curved sheet through: on its
#: concave side the winding number is a little above 1/2 (0.58 for a wavy height field),
#: while a solid, even with holes in it, reaches nearly 1 inside (0.95 in the holed bunny).
OPEN_SHEET_WINDING = 0.75
#: The sign shortcut near open meshes sums over every boundary edge per node; above this
#: many boundary edges the build evaluates the winding number instead.
MAX_OPEN_EDGES = 4096
#: Bumped whenever the build changes what it writes, so old cache entries miss.
BUILD_VERSION = 3

log = logging.getLogger(__name__)


@dataclass
class SDFGrid:
    """Signed distance sampled on the nodes of a regular grid.

    Attributes
    ----------
    values : (nx, ny, nz) float32
        Signed distance at node ``(i, j, k)``, which sits at ``origin + h * (i, j, k)``.
    origin : (3,) float64
        Position of node ``(0, 0, 0)``.
    h : float
        Node spacing (cubic cells).
    method : str
        How the values were computed.
    build_seconds : float
        Wall time of the build.
    """

    values: np.ndarray
    origin: np.ndarray
    h: float
    method: str = "analytic"
    build_seconds: float = 0.0
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        # The kernels read the values flattened in C order (``_kernels._grid``).
        self.values = np.ascontiguousarray(self.values)

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.values.shape

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.origin, self.origin + self.h * (np.array(self.values.shape) - 1)

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Trilinear signed distance at ``points (N, 3)``: ``(N,)``."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return _kernels.sample_grid(self.values, self.origin, float(self.h), points)

    def fiber_worst(self, points, offsets, margins, near=None, pick=None):
        """Per fiber ``f`` (vertices ``offsets[f]:offsets[f + 1]`` of ``points (V, 3)``):
        ``(worst, inside, near_mask, picked)``, the largest ``sdf + margins[f]`` ``(F,)``,
        the vertices with ``sdf <= 0`` ``(F,)``, with ``near`` the vertices with
        ``|sdf| <= near`` ``(V,) bool``, and with ``pick`` (sorted vertex indices, or
        ``"all"``) their ``sdf`` ``(K,)`` (empty arrays without them). The same values as
        ``sample``, without its ``(V,)`` array (``_kernels.fiber_worst``)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return _kernels.fiber_worst(
            self.values, self.origin, float(self.h), points, np.asarray(offsets, np.int64),
            np.ascontiguousarray(margins, np.float64), -1.0 if near is None else float(near),
            pick if pick is None or isinstance(pick, str) else np.ascontiguousarray(pick, np.int64),
        )  # fmt: skip

    def inside_volume(self) -> float:
        """Volume of the inside, estimated from the nodes with a negative value (counted
        once per grid: its values do not change)."""
        cached = self.__dict__.get("_inside_volume")
        if cached is None:
            cached = self.__dict__["_inside_volume"] = (
                float(np.count_nonzero(self.values < 0)) * self.h**3
            )
        return cached


def grid_padding(max_fiber_length: float, h: float) -> float:
    """Padding around the shape's box: half the longest fiber plus two cells (SPEC §3)."""
    return 0.5 * max_fiber_length + 2.0 * h


#: The most grid nodes built (float32 values: 1 GiB, and about as much again while it is
#: built). A shape of 50 units at --resolution 128 with 10-unit fibers has 7.6 M nodes.
MAX_GRID_NODES = 2**28


def _grid_nodes(lo, hi, resolution, max_fiber_length):
    extent = float((hi - lo).max())
    h = extent / resolution
    pad = grid_padding(max_fiber_length, h)
    origin = lo - pad
    with np.errstate(over="ignore", invalid="ignore"):  # an absurd length is refused below
        span = np.ceil((hi + pad - origin) / h) + 1
        nodes = float(np.prod(span))
    if not nodes <= MAX_GRID_NODES:
        raise FiberfillError(
            f"the signed distance grid would have {nodes:.3g} nodes ({4 * nodes / 2**30:.3g} GiB), "
            f"more than the {MAX_GRID_NODES / 2**20:g} M allowed: it spans the shape "
            f"({extent:.3g} units across) plus half the longest fiber ({max_fiber_length:.3g}) "
            f"on each side in {resolution} cells per shape width; use shorter fibers "
            "(--length), a larger shape (--scale-to) or a lower --resolution"
        )
    return origin, h, span.astype(int)


def check_grid_nodes(bounds, resolution: int | None, max_fiber_length: float) -> None:
    """Refuse, before anything is built, the grid ``sdf_grid`` would make for a shape of
    ``bounds (lo, hi)`` over ``MAX_GRID_NODES`` (a batch checks its jobs with it)."""
    lo, hi = (np.asarray(b, float) for b in bounds)
    res = DEFAULT_RESOLUTION if resolution is None else int(resolution)
    _grid_nodes(lo, hi, res, float(max_fiber_length))


def _node_points(origin, h, dims, i0, i1):
    """Node positions of x-slabs ``i0 .. i1-1``: ``((i1-i0) * ny * nz, 3)``."""
    xs = origin[0] + h * np.arange(i0, i1)
    ys = origin[1] + h * np.arange(dims[1])
    zs = origin[2] + h * np.arange(dims[2])
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)


def sdf_grid(
    shape: Shape,
    *,
    resolution: int | None = None,
    max_fiber_length: float = 0.0,
    progress: Callable[[float], None] | None = None,
    method: str | None = None,
    cache: bool = True,
) -> SDFGrid:
    """Sample the signed distance of ``shape`` on a grid.

    Parameters
    ----------
    shape : Shape
        A built-in shape, a Mesh or a PointCloud.
    resolution : int, optional
        Cells along the longest side of the shape's bounding box (default
        ``DEFAULT_RESOLUTION``).
    max_fiber_length : float
        The longest fiber to be fitted; the grid is padded by half of it plus two cells.
    progress : callable, optional
        Called with the fraction done, 0 to 1.
    method : {"exact", "nearest-vertex"}, optional
        How a mesh's grid is built (see the module doc). Default: ``"exact"`` for meshes,
        ``"nearest-vertex"`` (the only one possible) for point clouds. Ignored for
        analytic shapes, which are sampled exactly.
    cache : bool
        Read and write the on-disk grid cache.

    Returns
    -------
    SDFGrid
        ``values (nx, ny, nz) float32``; ``info`` records the build's details and whether
        it came from the cache.

    Examples
    --------
    >>> import fiberfill as ff
    >>> g = ff.sdf_grid(ff.builtin("sphere"), resolution=32)
    >>> float(g.sample([[0.0, 0.0, 0.0]])[0]) < 0
    True
    """
    resolution, method = _checked_args(shape, resolution, max_fiber_length, method)
    t0 = time.perf_counter()
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    origin, h, dims = _grid_nodes(lo, hi, int(resolution), float(max_fiber_length))
    info = {"resolution": int(resolution)}
    is_mesh = isinstance(shape, Mesh | PointCloud)
    # Analytic grids are cached too: the blob's 16 spheres cost seconds at 128 cells.
    key = _cache.grid_key(
        "fiberfill-sdf", BUILD_VERSION, method if is_mesh else "analytic", shape.digest(),
        int(resolution), float(max_fiber_length), origin, float(h), dims,
    )  # fmt: skip
    # An analytic grid this process has built or loaded is kept in memory (a batch worker
    # fills one built-in shape many times): before the disk cache, whose read, digest check
    # and copy cost a fill of 2048 fibers about a quarter of its time.
    remembered = None if is_mesh else _cache.recall(key)
    if remembered is not None:
        info.update(cached=True)
        grid = SDFGrid(remembered, origin, float(h), "analytic", time.perf_counter() - t0, info)
        if progress is not None:
            progress(1.0)
        return grid
    hit = _cache.load_grid(key) if cache else None
    if hit is not None and hit[0].shape == tuple(dims):
        values, origin, h, meta = hit
        name = meta.pop("method", _method_name(method) if is_mesh else "analytic")
        info.update(meta, cached=True)
        if not is_mesh:
            _cache.remember(key, values)
        grid = SDFGrid(values, origin, float(h), name, time.perf_counter() - t0, info)
        log.info("loaded %s grid %s from the cache", name, values.shape)
        if progress is not None:
            progress(1.0)
        return grid
    values = _node_values(shape, method, is_mesh, key, origin, h, dims, info, progress)
    if not np.isfinite(values).all():
        raise FiberfillError(f"signed distance of {shape.name!r} has NaN values on the grid")
    if not (values < 0).any():
        raise FiberfillError(
            f"shape {shape.name!r} has no inside at grid resolution {resolution}: no grid node "
            "lies inside it (an open sheet, a zero-volume mesh, or a shape thinner than a cell); "
            "a closed or nearly closed surface is required"
        )
    name = _method_name(method) if is_mesh else "analytic"
    grid = SDFGrid(values, origin, float(h), name, time.perf_counter() - t0, info)
    log.info("built %s grid %s in %.3f s", name, values.shape, grid.build_seconds)
    info["cached"] = False
    if cache:
        meta = {k: v for k, v in info.items() if k != "cached"} | {"method": name}
        _cache.store_grid(key, values, origin, h, meta)
    return grid


def _method_name(method):
    return {"exact": "mesh-exact-winding", "nearest-vertex": "nearest-vertex"}[method]


def _analytic_values(shape, origin, h, dims, progress):
    values = np.empty(tuple(dims), dtype=np.float32)
    slab = max(1, int(2**18 // (dims[1] * dims[2])))
    for i0 in range(0, dims[0], slab):
        i1 = min(dims[0], i0 + slab)
        pts = _node_points(origin, h, dims, i0, i1)
        values[i0:i1] = shape.sdf(pts).reshape(i1 - i0, dims[1], dims[2])
        if progress is not None:
            progress(i1 / dims[0])
    return values


def _coarse_index(n, s):
    """Fine indices of the coarse lattice nodes along an axis of ``n`` nodes."""
    cells = max(1, -(-(n - 1) // s))
    return np.minimum(s * np.arange(cells + 1), n - 1)


def _winding(mesh, points):
    return mesh.winding_number(points)


def _open_sheet_error(mesh, wmax, wmin=0.0):
    if wmin <= -OPEN_SHEET_WINDING:
        return FiberfillError(
            f"mesh {mesh.name!r} is inside out: its winding number reaches {wmin:.2f} inside, "
            "where a solid reaches +1; its faces wind clockwise seen from outside: flip them "
            "(reverse each face's vertex order, e.g. trimesh's mesh.invert())"
        )
    return FiberfillError(
        f"mesh {mesh.name!r} encloses no volume: its winding number is at most {wmax:.2f} "
        f"on the grid, where a solid reaches about 1 inside (at least {OPEN_SHEET_WINDING} "
        "is required); it is an open sheet or a surface with huge holes: a closed or nearly "
        "closed surface is required"
    )


def _open_edges(mesh):
    """The welded mesh's boundary as directed segments ``(E, 2, 3)``: each directed edge
    ``a -> b`` as many times as it outnumbers ``b -> a``. None of them means a closed surface
    (non-manifold edges allowed) whose winding number is a whole number, constant on each
    region the surface bounds; otherwise the winding number's gradient off the surface is
    a line integral over these segments only."""
    V, F = weld(mesh.vertices, mesh.faces)
    n = np.int64(len(V))
    a = F.reshape(-1).astype(np.int64)
    b = F[:, [1, 2, 0]].reshape(-1).astype(np.int64)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n + hi
    orient = np.where(a < b, 1, -1)
    uniq, inv = np.unique(key, return_inverse=True)
    net = np.bincount(inv.reshape(-1), weights=orient, minlength=len(uniq)).astype(np.int64)
    keep = net != 0
    u, c = uniq[keep], net[keep]
    s, t = u // n, u % n
    s, t = np.where(c > 0, s, t), np.where(c > 0, t, s)
    reps = np.abs(c)
    s, t = np.repeat(s, reps), np.repeat(t, reps)
    return np.stack([V[s], V[t]], axis=1)


def _reject_open_sheet(mesh, origin, h, values, rng_seed=0):
    """Raise if the winding number stays below :data:`OPEN_SHEET_WINDING` at the nodes
    ``values`` puts inside (up to 20000 of them, drawn with a fixed seed)."""
    inside = np.flatnonzero(values.reshape(-1) < 0)
    if len(inside) == 0:
        return  # the caller's "no inside" check reports it
    if len(inside) > 20000:
        inside = np.random.default_rng(rng_seed).choice(inside, 20000, replace=False)
    ijk = np.stack(np.unravel_index(inside, values.shape), -1)
    w = _winding(mesh, origin + h * ijk)
    if not (w >= OPEN_SHEET_WINDING).any():
        raise _open_sheet_error(mesh, float(w.max()), float(w.min()))


def _exact_values(mesh, origin, h, dims, info, progress):
    """Exact-near-the-surface signed distance of a mesh at the grid nodes (module doc)."""
    from scipy import ndimage

    V, F = mesh.vertices, mesh.faces
    dims = np.asarray(dims, np.int64)
    radius = BAND_CELLS * h
    t = time.perf_counter()
    dist2, tri = _sdf_kernels.band_distance(V, F, origin, float(h), dims, float(radius))
    band = dist2 <= radius * radius
    # Nearest band node of every node: its triangle is (almost always) the nearest one.
    edt = ndimage.distance_transform_edt  # seconds in a fine grid: Ctrl-C need not wait
    ix, iy, iz = _threads.interruptible(edt, ~band, return_distances=False, return_indices=True)
    udf = _sdf_kernels.far_distance(
        V, F, origin, float(h), dist2, tri, float(radius * radius), ix, iy, iz
    )
    del dist2, tri, ix, iy, iz
    t_dist = time.perf_counter() - t
    if progress is not None:
        progress(0.4)

    # Sign: the winding number on a stride-4 lattice; in the stride-4 cells the surface
    # may cross, on a stride-2 lattice; in the stride-2 cells it may cross, at every node.
    # Which nodes those are follows from the distance alone, so they go in one batch. A
    # cell without surface takes its corners' sign when they agree by a margin; the few
    # nodes left (near holes, where the winding number drifts) go in a second batch.
    t = time.perf_counter()
    nx, ny, nz = (int(n) for n in dims)
    s4, s2 = SIGN_STRIDE, SIGN_STRIDE // 2
    clear = float(CLEAR_CELLS * h)
    ci4 = [_coarse_index(n, s4) for n in (nx, ny, nz)]
    ci2 = [_coarse_index(n, s2) for n in (nx, ny, nz)]
    surf4 = _sdf_kernels.surface_cells(udf, s4, clear)
    surf2 = _sdf_kernels.surface_cells(udf, s2, clear)
    # Stride-2 cells inside a stride-4 surface cell are decided at level 2; others skip.
    in4 = surf4[np.ix_(*[np.arange(len(c) - 1) // (s4 // s2) for c in ci2])]
    skip2 = surf2 | ~in4
    # Corners of the stride-2 cells decided by their corners.
    corners2 = np.zeros(tuple(len(c) for c in ci2), bool)
    open2 = ~skip2
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                corners2[
                    dx : dx + open2.shape[0], dy : dy + open2.shape[1], dz : dz + open2.shape[2]
                ] |= open2
    rim = _open_edges(mesh)
    closed = len(rim) == 0
    shortcut = len(rim) <= MAX_OPEN_EDGES
    if shortcut:
        evaluate = _sdf_kernels.fine_needs(udf, surf2, float(h))
    else:
        evaluate = _sdf_kernels.cell_nodes(surf2, s2, nx, ny, nz)
    evaluate[np.ix_(*ci4)] = True
    c2 = np.nonzero(corners2)
    evaluate[ci2[0][c2[0]], ci2[1][c2[1]], ci2[2][c2[2]]] = True
    first = np.flatnonzero(evaluate.reshape(-1))
    del evaluate
    w = _winding(mesh, origin + h * np.stack(np.unravel_index(first, (nx, ny, nz)), -1))
    wgrid = np.full(nx * ny * nz, np.nan)
    wgrid[first] = w
    wgrid = wgrid.reshape(nx, ny, nz).astype(np.float32)
    if progress is not None:
        progress(0.8)
    lo_w, hi_w = 0.5 - SIGN_MARGIN, 0.5 + SIGN_MARGIN
    sign = _sdf_kernels.classify_cells(
        np.ascontiguousarray(wgrid[np.ix_(*ci4)]), surf4, s4, nx, ny, nz, lo_w, hi_w
    )
    sign2 = _sdf_kernels.classify_cells(
        np.ascontiguousarray(wgrid[np.ix_(*ci2)]), skip2, s2, nx, ny, nz, lo_w, hi_w
    )
    np.copyto(sign, sign2, where=sign2 != 0)
    del sign2
    flat = sign.reshape(-1)
    flat[first] = np.where(w > 0.5, -1, 1)
    if closed:
        _sdf_kernels.sign_from_corner(udf, sign, float(h))
    elif shortcut:
        # Boundary edges in the grid's frame (node (i, j, k) at h * (i, j, k)).
        A = np.ascontiguousarray(rim[:, 0] - origin)
        B = np.ascontiguousarray(rim[:, 1] - origin)
        _sdf_kernels.sign_from_corner_open(udf, sign, wgrid, float(h), A, B, OPEN_SIGN_MARGIN)
    del wgrid
    todo = np.flatnonzero(flat == 0)
    w2 = _winding(mesh, origin + h * np.stack(np.unravel_index(todo, (nx, ny, nz)), -1))
    flat[todo] = np.where(w2 > 0.5, -1, 1)
    wmax = max(float(w.max()), float(w2.max()) if len(w2) else -np.inf)
    if wmax < OPEN_SHEET_WINDING:
        wmin = min(float(w.min()), float(w2.min()) if len(w2) else np.inf)
        raise _open_sheet_error(mesh, wmax, wmin)
    values = _sdf_kernels.apply_sign(udf, sign)
    t_sign = time.perf_counter() - t
    if progress is not None:
        progress(1.0)
    info.update(
        band_cells=BAND_CELLS,
        sign_stride=SIGN_STRIDE,
        winding_evaluations=int(len(w) + len(w2)),
        closed=bool(closed),
        open_edges=int(len(rim)),
        nodes=int(np.prod(dims)),
        distance_seconds=t_dist,
        sign_seconds=t_sign,
    )
    return values


def _checked_args(shape, resolution, max_fiber_length, method):
    """``sdf_grid``'s resolution and method, checked; the method a shape kind implies."""
    resolution = DEFAULT_RESOLUTION if resolution is None else resolution
    if (
        not isinstance(resolution, int | np.integer)
        or isinstance(resolution, bool)
        or not 8 <= resolution <= 1024
    ):
        raise FiberfillError(f"grid resolution is {resolution!r}; it must be in [8, 1024]")
    if not (
        isinstance(max_fiber_length, int | float | np.number)
        and np.isfinite(max_fiber_length)
        and max_fiber_length >= 0
    ):
        raise FiberfillError(
            f"max_fiber_length is {max_fiber_length!r}; it must be a finite number >= 0"
        )
    if method is not None and method not in METHODS:
        raise FiberfillError(f"signed distance method is {method!r}; known: {', '.join(METHODS)}")
    if isinstance(shape, PointCloud):
        if method == "exact":
            raise FiberfillError(
                f"{shape.name!r} is a point cloud with normals; it has no triangles for the "
                "exact method: use method 'nearest-vertex' (--sdf nearest-vertex)"
            )
        method = "nearest-vertex"
    elif isinstance(shape, Mesh):
        method = method or "exact"
    return resolution, method


def _node_values(shape, method, is_mesh, key, origin, h, dims, info, progress):
    """The signed distance at every node: a mesh's (exact or the paper's nearest-vertex
    formula), a point cloud's (nearest-vertex), or an analytic shape's."""
    if is_mesh:
        if isinstance(shape, PointCloud):
            values = nearest_vertex_values(
                shape.points, shape.normals, origin, h, dims, info, progress, BAND_CELLS
            )
        elif method == "nearest-vertex":
            pts, nrm = dense_surface(shape, NV_SPACING_CELLS * h, info)
            values = nearest_vertex_values(pts, nrm, origin, h, dims, info, progress, BAND_CELLS)
            _reject_open_sheet(shape, origin, h, values)
        else:
            values = _exact_values(shape, origin, h, dims, info, progress)
    else:
        # Also kept in memory (``sdf_grid`` reads it first), with or without the disk cache.
        values = _analytic_values(shape, origin, h, dims, progress)
        _cache.remember(key, values)
    return values
