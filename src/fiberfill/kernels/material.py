"""Compiled kernels of the materials tools (``stats.py``, ``voxel.py``).

A segment hash (cells at least as large as the longest segment plus twice the largest
radius plus the contact gap, keyed by segment midpoints) serves the contact count and
the solid test of points; the voxeliser fills each capsule column by column. The kernels
are C++ (``src/native/material_kernels.cpp``); these wrappers check dtypes, shapes and
every index an input array holds, allocate the outputs and pass the thread count.
``tests/reference.py`` holds a plain numpy version of each kernel.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _core
from .._threads import threads

__all__ = [
    "segment_distance",
    "segment_hash",
    "contact_pairs",
    "points_in_fibers",
    "voxelize_capsules",
    "relabel_boxes",
]

#: Box corners and sizes of ``relabel_boxes`` stay below this, so corner + size cannot
#: overflow an int64.
_MAX_INDEX = 1 << 62
#: The segment hash's cells at most (its ``first`` array is as long).
_MAX_CELLS = 1 << 31


def _rows3(x, what):
    x = np.ascontiguousarray(x, np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{what} have shape {x.shape}; (N, 3) is required")
    return x


def _vector(x, n, dtype, what):
    x = np.ascontiguousarray(x, dtype)
    if x.shape != (n,):
        raise ValueError(f"{what} has shape {x.shape}; ({n},) is required")
    return x


def _index_array(x, what):
    """``x`` as a C-contiguous 1-D int64 array (integers only)."""
    a = np.asarray(x)
    if a.size and a.dtype.kind not in "iu":
        raise ValueError(f"{what} must hold integers, not {a.dtype}")
    a = np.ascontiguousarray(a, np.int64)
    if a.ndim != 1:
        raise ValueError(f"{what} has shape {a.shape}; a 1-D array is required")
    return a


def _in_range(a, lo, hi, what):
    """Every value of ``a`` within ``lo .. hi`` (inclusive)."""
    if a.size and (int(a.min()) < lo or int(a.max()) > hi):
        raise ValueError(f"{what} holds values outside {lo} .. {hi}")


def _number(x, what, positive=False):
    x = float(x)
    if not math.isfinite(x) or (positive and x <= 0.0):
        need = "a finite number > 0" if positive else "a finite number"
        raise ValueError(f"{what} is {x!r}; {need} is required")
    return x


def _label(x, what):
    if isinstance(x, bool) or int(x) != x or not 0 <= int(x) <= 255:
        raise ValueError(f"{what} is {x!r}; a whole number 0 to 255 is required")
    return int(x)


def _image(image):
    """The image to write into: a C-contiguous, writeable uint8 (nx, ny, nz) array (a copy
    would take the writes instead of it)."""
    if not (
        isinstance(image, np.ndarray)
        and image.dtype == np.uint8
        and image.ndim == 3
        and image.flags.c_contiguous
        and image.flags.writeable
    ):
        raise ValueError("image must be a writeable, C-contiguous uint8 (nx, ny, nz) array")
    return image


def _segments(points, starts, radius):
    """``points (V, 3)``, the segments' first vertices ``starts (S,)`` (segment ``i`` runs
    from ``starts[i]`` to ``starts[i] + 1``) and ``radius (S,)``, checked."""
    points = _rows3(points, "points")
    starts = _index_array(starts, "starts")
    _in_range(starts, 0, points.shape[0] - 2, "starts")
    radius = _vector(radius, starts.shape[0], np.float64, "radius")
    return points, starts, radius


def _hash_box(lo, cell, dims):
    lo = _vector(lo, 3, np.float64, "lo")
    cell = _number(cell, "cell", positive=True)
    dims = _index_array(dims, "dims")
    if dims.shape != (3,) or dims.min() < 1:
        raise ValueError(f"dims is {dims.tolist()}; three whole numbers >= 1 are required")
    ncell = math.prod(int(d) for d in dims)
    if ncell > _MAX_CELLS:
        raise ValueError(f"dims {dims.tolist()} make {ncell} cells; at most {_MAX_CELLS}")
    return lo, cell, dims, ncell


def _pair(p0, p1, q0, q1):
    """The four endpoint arrays as C-contiguous float64, all ``(3,)`` or all ``(N, 3)``."""
    arrays = [np.ascontiguousarray(x, np.float64) for x in (p0, p1, q0, q1)]
    shape = arrays[0].shape
    if any(a.shape != shape for a in arrays) or not (
        shape == (3,) or (len(shape) == 2 and shape[1] == 3)
    ):
        raise ValueError("segment_distance needs four (3,) or four (N, 3) arrays")
    return arrays


def segment_distance(p0, p1, q0, q1):
    """Shortest distance between segments ``p0 p1`` and ``q0 q1`` (each ``(3,)``: a
    float), by clamping the closest parameters (Ericson, Real-Time Collision Detection
    §5.1.9); rows of ``(N, 3)`` arrays give ``(N,)`` distances."""
    arrays = _pair(p0, p1, q0, q1)
    one = arrays[0].ndim == 1
    rows = [a.reshape(-1, 3) for a in arrays]
    out = np.empty(rows[0].shape[0])
    _core.segment_distances(*rows, out)
    return float(out[0]) if one else out


def segment_hash(points, starts, lo, cell, dims):
    """Sort segments into cells by their midpoints.

    Returns ``order (S,)`` (segment ids, cell after cell, in id order within a cell) and
    ``first (ncell + 1,)`` (the slice of ``order`` in each cell).
    """
    points = _rows3(points, "points")
    starts = _index_array(starts, "starts")
    _in_range(starts, 0, points.shape[0] - 2, "starts")
    lo, cell, dims, ncell = _hash_box(lo, cell, dims)
    order = np.empty(starts.shape[0], np.int64)
    first = np.zeros(ncell + 1, np.int64)
    _core.segment_hash(points, starts, lo, cell, dims, order, first)
    return order, first


def _check_hash(order, first, s, ncell):
    order = _index_array(order, "order")
    if order.shape != (s,):
        raise ValueError(f"order has shape {order.shape}; ({s},) is required")
    _in_range(order, 0, s - 1, "order")
    first = _index_array(first, "first")
    if first.shape != (ncell + 1,):
        raise ValueError(f"first has shape {first.shape}; ({ncell + 1},) is required")
    _in_range(first, 0, s, "first")
    return order, first


def contact_pairs(points, starts, seg_off, fiber, radius, gap, lo, cell, dims):
    """``(P, 2)`` int64 fiber pairs ``f < g``, each once, whose segments come closer than
    ``r_f + r_g + gap``; ``seg_off (F + 1,)`` slices each fiber's segments, ``fiber (S,)``
    is each segment's fiber. Sorted by ``f``, then ``g``."""
    points, starts, radius = _segments(points, starts, radius)
    s = starts.shape[0]
    seg_off = _index_array(seg_off, "seg_off")
    if seg_off.shape[0] < 1:
        raise ValueError("seg_off needs F + 1 >= 1 entries")
    _in_range(seg_off, 0, s, "seg_off")
    fiber = _index_array(fiber, "fiber")
    if fiber.shape != (s,):
        raise ValueError(f"fiber has shape {fiber.shape}; ({s},) is required")
    gap = _number(gap, "gap")
    order, first = segment_hash(points, starts, lo, cell, dims)
    lo, cell, dims, _ = _hash_box(lo, cell, dims)
    return _core.contact_pairs(points, starts, seg_off, fiber, radius, gap, lo, cell, dims,
                               order, first, threads())  # fmt: skip


def points_in_fibers(query, points, starts, radius, lo, cell, dims, order, first):
    """``(Q,)`` bool: whether each query point lies within a segment's radius."""
    query = _rows3(query, "query points")
    points, starts, radius = _segments(points, starts, radius)
    lo, cell, dims, ncell = _hash_box(lo, cell, dims)
    order, first = _check_hash(order, first, starts.shape[0], ncell)
    out = np.empty(query.shape[0], np.bool_)
    _core.points_in_fibers(query, points, starts, radius, lo, cell, dims, order, first, out,
                           threads())  # fmt: skip
    return out


def voxelize_capsules(image, points, starts, radius, lo, h, label):
    """Set ``image[i, j, k] = label`` where voxel centre ``lo + (i, j, k, + 0.5) h`` lies in
    the capsule of a segment. Each thread draws the capsules' parts in its own slab of x
    planes, so the image is the same on any thread count."""
    image = _image(image)
    points, starts, radius = _segments(points, starts, radius)
    lo = _vector(lo, 3, np.float64, "lo")
    h = _number(h, "voxel size h", positive=True)
    _core.voxelize_capsules(image, points, starts, radius, lo, h, _label(label, "label"),
                            threads())  # fmt: skip


def relabel_boxes(image, los, size, src, dst):
    """In each cube of ``size`` voxels from corner ``los[b]`` (clipped to the image), set
    voxels labelled ``src`` to ``dst``."""
    image = _image(image)
    los = np.asarray(los)
    if los.size and los.dtype.kind not in "iu":
        raise ValueError(f"box corners must be integers, not {los.dtype}")
    los = np.ascontiguousarray(los.reshape(0, 3) if los.size == 0 else los, np.int64)
    if los.ndim != 2 or los.shape[1] != 3:
        raise ValueError(f"box corners have shape {los.shape}; (B, 3) is required")
    if isinstance(size, bool) or int(size) != size or not 0 <= int(size) < _MAX_INDEX:
        raise ValueError(f"box size is {size!r}; a whole number >= 0 is required")
    _in_range(los, -_MAX_INDEX, _MAX_INDEX, "box corners")
    _core.relabel_boxes(image, los, int(size), _label(src, "src"), _label(dst, "dst"),
                        threads())  # fmt: skip
