"""Signed distance grids (paper §3.2, SPEC §3): build them from a shape, sample them.

The fit reads the signed distance millions of times, so it reads a regular node grid by
trilinear interpolation rather than the mesh. Outside the grid the sampled value is the
boundary value plus the distance to the grid box, so a fiber tip that leaves the grid is
still pulled back.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import _kernels
from ._util import FiberfillError
from .shapes import Mesh, Shape

__all__ = ["SDFGrid", "sdf_grid", "grid_padding"]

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

    def inside_volume(self) -> float:
        """Volume of the inside, estimated from the nodes with a negative value."""
        return float(np.count_nonzero(self.values < 0)) * self.h**3


def grid_padding(max_fiber_length: float, h: float) -> float:
    """Padding around the shape's box: half the longest fiber plus two cells (SPEC §3)."""
    return 0.5 * max_fiber_length + 2.0 * h


def _grid_nodes(lo, hi, resolution, max_fiber_length):
    extent = float((hi - lo).max())
    h = extent / resolution
    pad = grid_padding(max_fiber_length, h)
    origin = lo - pad
    dims = np.ceil((hi + pad - origin) / h).astype(int) + 1
    return origin, h, dims


def _node_points(origin, h, dims, i0, i1):
    """Node positions of x-slabs ``i0 .. i1-1``: ``((i1-i0) * ny * nz, 3)``."""
    xs = origin[0] + h * np.arange(i0, i1)
    ys = origin[1] + h * np.arange(dims[1])
    zs = origin[2] + h * np.arange(dims[2])
    return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)


def sdf_grid(
    shape: Shape,
    *,
    resolution: int = 128,
    max_fiber_length: float = 0.0,
    progress: Callable[[float], None] | None = None,
) -> SDFGrid:
    """Sample the signed distance of ``shape`` on a grid.

    Parameters
    ----------
    shape : Shape
        A built-in shape or a Mesh.
    resolution : int
        Cells along the longest side of the shape's bounding box.
    max_fiber_length : float
        The longest fiber to be fitted; the grid is padded by half of it plus two cells.
    progress : callable, optional
        Called with the fraction done, 0 to 1.

    Returns
    -------
    SDFGrid
    """
    if not isinstance(resolution, int | np.integer) or not 8 <= resolution <= 1024:
        raise FiberfillError(f"grid resolution is {resolution!r}; it must be in [8, 1024]")
    t0 = time.perf_counter()
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    origin, h, dims = _grid_nodes(lo, hi, int(resolution), float(max_fiber_length))
    values = np.empty(tuple(dims), dtype=np.float32)
    slab = max(1, int(2**18 // (dims[1] * dims[2])))
    for i0 in range(0, dims[0], slab):
        i1 = min(dims[0], i0 + slab)
        pts = _node_points(origin, h, dims, i0, i1)
        values[i0:i1] = shape.sdf(pts).reshape(i1 - i0, dims[1], dims[2])
        if progress is not None:
            progress(i1 / dims[0])
    if not np.isfinite(values).all():
        raise FiberfillError(f"signed distance of {shape.name!r} has NaN values on the grid")
    if not (values < 0).any():
        raise FiberfillError(
            f"shape {shape.name!r} has no inside at grid resolution {resolution}: no grid node "
            "lies inside it (an open sheet, a zero-volume mesh, or a shape thinner than a cell); "
            "a closed or nearly closed surface is required"
        )
    method = "mesh-exact-winding" if isinstance(shape, Mesh) else "analytic"
    grid = SDFGrid(
        values, origin, float(h), method, time.perf_counter() - t0, {"resolution": int(resolution)}
    )
    log.info("built %s grid %s in %.3f s", method, values.shape, grid.build_seconds)
    return grid
