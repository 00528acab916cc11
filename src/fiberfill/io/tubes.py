"""Thin cylinders around each fiber: a triangle mesh for tools that cannot render curves.

The paper renders its fibers as thin cylinders; this builds them. Each fiber vertex gets a
ring of ``sides`` vertices at the fiber's radius, in a frame carried along the fiber by
parallel transport (so the tube does not twist), and consecutive rings are joined by two
triangles per side. ``caps`` closes both ends with a triangle fan, which makes every tube
a closed, outward-facing surface (a volume). The OBJ, PLY and glTF writers call it with
``tubes=True``.

The mesh grows as ``V * sides`` vertices: meant for thousands of fibers, not millions.
"""

from __future__ import annotations

import numpy as np

from .._util import FiberfillError
from ..aggregate import Aggregate

__all__ = ["tube_mesh", "tube_memory_bytes", "check_tube_memory"]


#: The most sides of a tube: the mesh grows as V * sides, and 64 sides are round at any size.
MAX_SIDES = 64
#: Peak bytes per ring vertex (``V * sides`` of them) while a tube mesh is built and
#: written: its vertices (24) and two int64 triangles (48), and the copies made on the way.
BYTES_PER_RING_VERTEX = 256


def tube_memory_bytes(n_vertices: int, sides: int) -> int:
    """Memory a tube mesh of ``n_vertices`` fiber vertices and ``sides`` sides needs, roughly."""
    return int(n_vertices) * int(sides) * BYTES_PER_RING_VERTEX


def check_tube_memory(n_fibers: int, n_vertices: int, sides: int, have=None) -> None:
    """Refuse a tube mesh larger than the memory available (``_util.available_memory``),
    before it is built: ``n_fibers`` fibers of ``n_vertices`` vertices in all."""
    from .. import _util

    need = tube_memory_bytes(n_vertices, sides)
    have = _util.available_memory() if have is None else have
    if have is not None and need > have:
        raise FiberfillError(
            f"--tubes: {n_fibers} fibers of {n_vertices} vertices in all, {sides} tube sides "
            f"each, make a mesh of about {need / 2**30:.1f} GiB; only {have / 2**30:.1f} GiB "
            "of memory is available (fewer fibers or --vertices, or a smaller --tube-sides)"
        )


def _frames(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals and binormals ``(G, n, 3)`` along polylines ``p (G, n, 3)`` (parallel transport)."""
    seg = np.diff(p, axis=1)
    seg /= np.maximum(np.linalg.norm(seg, axis=2, keepdims=True), 1e-300)
    t = np.empty_like(p)
    t[:, 0], t[:, -1] = seg[:, 0], seg[:, -1]
    t[:, 1:-1] = seg[:, :-1] + seg[:, 1:]
    t /= np.maximum(np.linalg.norm(t, axis=2, keepdims=True), 1e-300)
    # First normal: perpendicular to the first tangent, from the axis least aligned with it.
    axis = np.eye(3)[np.argmin(np.abs(t[:, 0]), axis=1)]
    nrm = np.empty_like(p)
    n0 = np.cross(t[:, 0], axis)
    nrm[:, 0] = n0 / np.linalg.norm(n0, axis=1, keepdims=True)
    for j in range(1, p.shape[1]):
        prev = nrm[:, j - 1]
        cur = prev - np.sum(prev * t[:, j], axis=1, keepdims=True) * t[:, j]
        length = np.linalg.norm(cur, axis=1, keepdims=True)
        # A 90-degree kink leaves no projection: fall back to any perpendicular.
        bad = length[:, 0] < 1e-9
        if bad.any():
            alt = np.cross(t[bad, j], np.eye(3)[np.argmin(np.abs(t[bad, j]), axis=1)])
            cur[bad], length[bad] = alt, np.linalg.norm(alt, axis=1, keepdims=True)
        nrm[:, j] = cur / length
    return nrm, np.cross(t, nrm)


def tube_mesh(
    aggregate: Aggregate, *, sides: int = 6, caps: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Triangle mesh of a cylinder around every fiber.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    sides : int
        Vertices per ring, at least 3.
    caps : bool
        Close both ends of each tube.

    Returns
    -------
    vertices : (V * sides, 3) float64
        Ring vertex ``k`` of fiber vertex ``i`` is row ``i * sides + k``.
    faces : (T, 3) int64
        ``T = (V - F) * 2 * sides`` side triangles, plus ``F * 2 * (sides - 2)`` cap
        triangles with ``caps``; counter-clockwise seen from outside.
    colors : (V * sides, 3) float32 or None
        Each vertex's fiber colour, where the aggregate has colours.

    Examples
    --------
    >>> import numpy as np, fiberfill as ff
    >>> agg = ff.Aggregate(np.array([[0, 0, 0], [0, 1, 0.0]]), [2], 0.1, 1.0)
    >>> v, f, _ = tube_mesh(agg, sides=4)
    >>> v.shape, f.shape
    ((8, 3), (12, 3))
    """
    if (
        isinstance(sides, bool)
        or not isinstance(sides, int | np.integer)
        or not 3 <= sides <= MAX_SIDES
    ):
        raise FiberfillError(
            f"tube sides is {sides!r}; it must be a whole number from 3 to {MAX_SIDES}"
        )
    sides = int(sides)
    check_tube_memory(aggregate.n_fibers, len(aggregate.points), sides)
    counts, offsets = aggregate.counts, aggregate.offsets
    angle = 2 * np.pi * np.arange(sides) / sides
    cos, sin = np.cos(angle), np.sin(angle)
    vertices = np.empty((len(aggregate.points) * sides, 3))
    k = np.arange(sides)
    faces = []
    for n in np.unique(counts):
        idx = np.flatnonzero(counts == n)
        ring0 = offsets[idx][:, None] + np.arange(n)[None, :]  # (G, n) fiber vertex index
        p = aggregate.points[ring0]
        nrm, bin_ = _frames(p)
        r = aggregate.radii[idx][:, None, None, None]
        ring = p[:, :, None, :] + r * (
            cos[None, None, :, None] * nrm[:, :, None, :]
            + sin[None, None, :, None] * bin_[:, :, None, :]
        )
        vid = ring0[:, :, None] * sides + k  # (G, n, sides)
        vertices[vid.reshape(-1)] = ring.reshape(-1, 3)
        a = vid[:, :-1, :]
        b = np.roll(vid, -1, axis=2)[:, :-1, :]
        c = np.roll(vid, -1, axis=2)[:, 1:, :]
        d = vid[:, 1:, :]
        faces.append(np.stack([a, b, c], axis=-1).reshape(-1, 3))
        faces.append(np.stack([a, c, d], axis=-1).reshape(-1, 3))
        if caps:
            fan = np.arange(1, sides - 1)
            start, end = vid[:, 0, :], vid[:, -1, :]
            faces.append(
                np.stack(
                    [np.repeat(start[:, :1], sides - 2, 1), start[:, fan + 1], start[:, fan]], -1
                ).reshape(-1, 3)
            )
            faces.append(
                np.stack(
                    [np.repeat(end[:, :1], sides - 2, 1), end[:, fan], end[:, fan + 1]], -1
                ).reshape(-1, 3)
            )
    faces = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
    colors = None
    if aggregate.colors is not None:
        colors = np.repeat(aggregate.colors, counts * sides, axis=0)
    return vertices, faces.astype(np.int64), colors
