"""Wavefront OBJ polylines: ``v`` lines and one ``l`` element per fiber.

Blender, Houdini, trimesh and most DCC tools read OBJ ``l`` elements as curves or edges.
With ``tubes=True`` the file is a triangle mesh of thin cylinders instead (``io.tubes``):
``v`` and ``f`` lines, vertex colours as the common ``v x y z r g b`` extension.
"""

from __future__ import annotations

import numpy as np

from .._util import atomic_path
from ..aggregate import Aggregate
from . import tubes as _tubes

_CHUNK = 1 << 16  # fibers per formatted block: bounded memory for a million fibers


def write(
    aggregate: Aggregate,
    path,
    *,
    precision: int = 7,
    tubes: bool = False,
    sides: int = 6,
    caps: bool = True,
) -> None:
    """Write ``aggregate`` as OBJ polylines, or with ``tubes`` as a cylinder mesh.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``; ``radii (F,)`` and ``colors`` for tubes.
    path : path-like
        The ``.obj`` file.
    precision : int
        Significant digits of each coordinate.
    tubes, sides, caps
        Write a triangle mesh of cylinders (see ``io.tubes.tube_mesh``).
    """
    if tubes:
        vertices, faces, colors = _tubes.tube_mesh(aggregate, sides=sides, caps=caps)
        write_mesh(path, vertices, faces, colors=colors, precision=precision)
        return
    pts = aggregate.points
    counts = aggregate.counts
    offsets = aggregate.offsets
    fmt_v = f"v %.{precision}g %.{precision}g %.{precision}g\n"
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# fiberfill aggregate: {len(counts)} fibers, {len(pts)} vertices\n")
        for s in range(0, len(pts), _CHUNK * 32):
            block = pts[s : s + _CHUNK * 32]
            fh.write((fmt_v * len(block)) % tuple(block.ravel().tolist()))
        fh.write("g fibers\n")
        for f0 in range(0, len(counts), _CHUNK):
            f1 = min(len(counts), f0 + _CHUNK)
            n = int(counts[f0])
            if (counts[f0:f1] == n).all():
                # The usual case, fibers of one vertex count: one format for the block.
                idx = offsets[f0:f1, None] + np.arange(1, n + 1)
                fh.write((("l" + " %d" * n + "\n") * (f1 - f0)) % tuple(idx.ravel().tolist()))
                continue
            lines = []
            for f in range(f0, f1):
                idx = np.arange(offsets[f] + 1, offsets[f + 1] + 1)
                lines.append("l " + " ".join(map(str, idx.tolist())))
            fh.write("\n".join(lines) + "\n")


def write_mesh(
    path,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    precision: int = 7,
) -> None:
    """Write a triangle mesh: ``vertices (N, 3)``, ``faces (M, 3)``, ``colors (N, 3)`` in [0, 1]."""
    g = f"%.{precision}g"
    if colors is None:
        rows, fmt_v = vertices, f"v {g} {g} {g}\n"
    else:
        rows, fmt_v = np.hstack([vertices, colors]), f"v {g} {g} {g} %.4g %.4g %.4g\n"
    step = _CHUNK * 32
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# fiberfill tube mesh: {len(vertices)} vertices, {len(faces)} triangles\n")
        for s in range(0, len(rows), step):
            block = rows[s : s + step]
            fh.write((fmt_v * len(block)) % tuple(block.ravel().tolist()))
        fh.write("g tubes\n")
        for s in range(0, len(faces), step):
            block = faces[s : s + step] + 1
            fh.write(("f %d %d %d\n" * len(block)) % tuple(block.ravel().tolist()))
