"""Solid voxel images of an aggregate, for materials tools (porespy, PuMA, GeoDict).

Every fiber is a chain of capsules (cylinders with round ends) of its radius; a voxel is
solid where its centre lies in one. Optionally the shape's inside (not fiber) gets a
second label, so that the porosity of the shape, not of its bounding box, can be read
off the image. Labels: 0 void outside the shape (or everywhere without a shape),
1 fiber, 2 void inside the shape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._util import FiberfillError, available_memory
from ..aggregate import Aggregate, segment_pairs
from ..kernels import material as _mk
from ..shapes import Mesh, PointCloud, Shape

__all__ = [
    "VoxelImage",
    "voxelize",
    "voxel_plan",
    "voxel_box",
    "check_voxel_budget",
    "default_voxel_size",
]

#: Labels of the image.
VOID, FIBER, INSIDE = 0, 1, 2

#: Voxels per side of the blocks whose centre decides a whole block's inside label when
#: the surface is further than the block's half diagonal.
_BLOCK = 8


@dataclass
class VoxelImage:
    """A labelled voxel image.

    Attributes
    ----------
    values : (nx, ny, nz) uint8
        ``values[i, j, k]`` is the voxel with centre ``origin + (i + 0.5, j + 0.5,
        k + 0.5) * voxel_size``: 0 void, 1 fiber, 2 the shape's inside (when asked).
    origin : (3,) float64
        The image's lower corner.
    voxel_size : float
    """

    values: np.ndarray
    origin: np.ndarray
    voxel_size: float

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.origin, self.origin + self.voxel_size * np.array(self.values.shape)

    def solid_fraction(self) -> float:
        """Fiber voxels over the shape's voxels (labels 1 and 2), or over all voxels when
        the shape is not labelled."""
        fiber = np.count_nonzero(self.values == FIBER)
        inside = np.count_nonzero(self.values == INSIDE)
        total = fiber + inside if inside else self.values.size
        return fiber / total

    def sidecar(self) -> dict:
        """The JSON description written beside an image file."""
        lo, hi = self.bounds
        return {
            "format": "fiberfill-voxels",
            "version": 1,
            "voxel_size": float(self.voxel_size),
            "origin": lo.tolist(),
            "bounds": [lo.tolist(), hi.tolist()],
            "dims": list(self.values.shape),
            "labels": {"0": "void", "1": "fiber", "2": "void inside the shape"},
            "solid_fraction": self.solid_fraction(),
        }


def default_voxel_size(radii) -> float:
    """A fifth of the smallest fiber radius: a fiber's cross-section spans ten voxels."""
    r = np.asarray(radii, float)
    r = r[r > 0]
    if len(r) == 0:
        raise FiberfillError("a voxel image needs fibers with a radius > 0; all radii are 0")
    return float(r.min()) / 5.0


def voxel_box(lo, hi, max_radius: float, voxel_size: float):
    """The image's lower corner and dims for points in ``[lo, hi]``, padded by the largest
    radius and one voxel."""
    pad = float(max_radius) + voxel_size
    lo = np.asarray(lo, float) - pad
    hi = np.asarray(hi, float) + pad
    dims = np.maximum(1, np.ceil((hi - lo) / voxel_size).astype(np.int64))
    return lo, dims


def check_voxel_budget(
    dims, *, with_shape: bool = False, max_bytes: int | None = None, what: str = "voxel image"
) -> int:
    """Refuse an image of ``dims`` voxels that would need more than ``max_bytes`` (default:
    half the available memory, ``_util.available_memory``); returns the bytes it needs:
    one per voxel for the image, one for the writer's copy, one more for the shape's mask
    ``with_shape``."""
    dims = [int(d) for d in dims]
    need = (3 if with_shape else 2) * math.prod(dims)
    limit = max_bytes
    if limit is None:
        have = available_memory()
        limit = None if have is None else have // 2
    if limit is not None and need > limit:
        raise FiberfillError(
            f"{what} of {dims[0]} x {dims[1]} x {dims[2]} voxels needs about "
            f"{need / 2**30:.2f} GiB; the limit is {limit / 2**30:.2f} GiB (half the available "
            "memory): use a larger --voxel-size"
        )
    return need


def _check_voxel_size(voxel_size):
    if not (isinstance(voxel_size, int | float) and math.isfinite(voxel_size) and voxel_size > 0):
        raise FiberfillError(f"voxel size is {voxel_size!r}; it must be a number > 0")
    return float(voxel_size)


def _label_inside(image, origin, h, test: ShapeTest):
    """Set void voxels inside ``shape`` to INSIDE, coarse to fine: the signed distance at
    a cube's centre decides the whole cube where the surface is further than its half
    diagonal; the other cubes are split in eight, down to single voxels, which the inside
    test decides (the winding number for meshes). Work grows with the surface, not the
    volume."""
    dims = np.array(image.shape)
    size = _BLOCK
    nb = -(-dims // size)
    los = np.stack(np.meshgrid(*[np.arange(n) for n in nb], indexing="ij"), -1).reshape(-1, 3)
    los = los * size
    kids = np.stack(np.meshgrid(*[np.arange(2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    step = 1 << 20
    while len(los):
        if size == 1:
            for i in range(0, len(los), step):
                g = los[i : i + step]
                g = g[image[g[:, 0], g[:, 1], g[:, 2]] == VOID]
                w = g[test.inside(origin + (g + 0.5) * h)]
                image[w[:, 0], w[:, 1], w[:, 2]] = INSIDE
            return
        centres = origin + (los + 0.5 * size) * h
        sd = np.concatenate([test.sdf(centres[i : i + step]) for i in range(0, len(centres), step)])
        half_diag = 0.5 * math.sqrt(3.0) * size * h
        if test.grid is not None:  # room for the grid's interpolation error
            half_diag += test.NEAR * test.grid.h
        deep = np.ascontiguousarray(los[sd < -half_diag], np.int64)
        if len(deep):
            _mk.relabel_boxes(image, deep, size, np.uint8(VOID), np.uint8(INSIDE))
        near = los[np.abs(sd) <= half_diag]
        size //= 2
        los = (near[:, None, :] + size * kids[None]).reshape(-1, 3)
        los = los[np.all(los < dims, axis=1)]


class ShapeTest:
    """Fast signed distance and inside tests of a shape for the materials tools.

    Analytic shapes answer exactly. A mesh answers from its signed distance grid (built
    once, or read from the cache the fill wrote): ``sdf`` is the grid's, and ``inside``
    takes the grid's sign where the grid value is clear of the surface by more than a
    quarter cell (``NEAR``), the exact winding number nearer. (The grid's zero level lies
    within a small part of a cell of the mesh except at sharp features.)
    """

    NEAR = 0.25

    def __init__(
        self, shape: Shape, *, resolution: int | None = None, max_fiber_length: float = 0.0
    ):
        self.shape = shape
        self.grid = None
        if isinstance(shape, Mesh | PointCloud):
            from ..sdf import sdf_grid

            self.grid = sdf_grid(shape, resolution=resolution, max_fiber_length=max_fiber_length)

    @classmethod
    def of(cls, agg: Aggregate, shape: Shape) -> ShapeTest:
        """The test for the shape ``agg`` was filled in: its grid at the fill's resolution
        (from the fill's cache), else at ``sdf.DEFAULT_RESOLUTION``."""
        res = agg.params.get("resolution")
        return cls(shape, resolution=int(res) if res else None,
                   max_fiber_length=float(agg.lengths.max()))  # fmt: skip

    def sdf(self, pts: np.ndarray) -> np.ndarray:
        if self.grid is None:
            return self.shape.sdf(pts)
        return self.grid.sample(pts)

    def inside(self, pts: np.ndarray) -> np.ndarray:
        if self.grid is None:
            return self.shape.sdf(pts) < 0
        s = self.grid.sample(pts)
        out = s < 0
        near = np.flatnonzero(np.abs(s) <= self.NEAR * self.grid.h)
        if len(near):
            if isinstance(self.shape, Mesh):
                out[near] = self.shape.winding_number(pts[near]) > 0.5
            else:
                out[near] = self.shape.sdf(pts[near]) < 0
        return out


def voxel_plan(lo, hi, radii, voxel_size=None, *, with_shape=False, max_bytes=None):
    """Check an image of the box ``[lo, hi]`` before making it.

    Parameters
    ----------
    lo, hi : (3,) float
        What the image must cover (fiber vertices; the shape's box with a shape label).
    radii : (F,) float
        Fiber radii (the default voxel size and the padding come from them).
    voxel_size : float, optional
    with_shape, max_bytes
        As ``check_voxel_budget``.

    Returns
    -------
    voxel_size : float
    origin : (3,) float64
    dims : (3,) int64
    """
    radii = np.asarray(radii, float)
    voxel_size = _check_voxel_size(default_voxel_size(radii) if voxel_size is None else voxel_size)
    origin, dims = voxel_box(lo, hi, float(radii.max(initial=0.0)), voxel_size)
    check_voxel_budget(dims, with_shape=with_shape, max_bytes=max_bytes)
    return voxel_size, origin, dims


def voxelize(
    agg: Aggregate,
    voxel_size: float | None = None,
    *,
    shape: Shape | None = None,
    max_bytes: int | None = None,
) -> VoxelImage:
    """A solid image of ``agg``'s fibers as capsules of their radius.

    Parameters
    ----------
    agg : Aggregate
    voxel_size : float, optional
        Edge of a voxel, in shape units; default ``default_voxel_size(agg.radii)``, a
        fifth of the smallest radius.
    shape : Shape, optional
        Label its inside 2 where there is no fiber; the image then covers the shape too.
    max_bytes : int, optional
        Refuse an image needing more (default: half the available memory), before any
        work.

    Returns
    -------
    VoxelImage

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.Aggregate([[0, 0, 0], [1.2, 0.9, 1.3]], [2], 0.5, 2.0)  # l = 1.99
    >>> im = voxelize(agg, 0.05)
    >>> round(float((im.values == 1).sum()) * 0.05**3, 3)  # pi r^2 l + 4/3 pi r^3 = 2.083
    2.086
    """
    if agg.n_fibers == 0:
        raise FiberfillError("the aggregate has no fibers; there is nothing to voxelise")
    lo, hi = agg.bounds()
    if shape is not None:
        s_lo, s_hi = (np.asarray(b, float) for b in shape.bounds)
        lo, hi = np.minimum(lo, s_lo), np.maximum(hi, s_hi)
    voxel_size, origin, dims = voxel_plan(
        lo, hi, agg.radii, voxel_size, with_shape=shape is not None, max_bytes=max_bytes
    )
    image = np.zeros(tuple(int(d) for d in dims), np.uint8)
    seg = segment_pairs(agg.counts, np.int64)
    fib = np.repeat(np.arange(agg.n_fibers), agg.counts - 1)
    _mk.voxelize_capsules(image, agg.points, seg[:, 0].copy(), agg.radii[fib], origin,
                          voxel_size, np.uint8(FIBER))  # fmt: skip
    if shape is not None:
        _label_inside(image, origin, voxel_size, ShapeTest.of(agg, shape))
    return VoxelImage(image, origin, voxel_size)
