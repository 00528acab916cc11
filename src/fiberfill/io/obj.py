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
from ._text import decimals_for, format_rows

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
        Significant digits of the largest coordinate (fixed point: every coordinate gets
        the same number of decimals).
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
    dec = decimals_for(pts, precision)
    step = _CHUNK * 32
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(f"# fiberfill aggregate: {len(counts)} fibers, {len(pts)} vertices\n".encode())
        for s in range(0, len(pts), step):
            fh.write(format_rows(pts[s : s + step], [b"v ", b" ", b" ", b"\n"], dec))
        fh.write(b"g fibers\n")
        for f0 in range(0, len(counts), _CHUNK):
            f1 = min(len(counts), f0 + _CHUNK)
            n = int(counts[f0])
            if (counts[f0:f1] == n).all():
                # The usual case, fibers of one vertex count: one table for the block.
                idx = offsets[f0:f1, None] + np.arange(1, n + 1)
                fh.write(format_rows(idx, [b"l "] + [b" "] * (n - 1) + [b"\n"], 0))
                continue
            lines = []
            for f in range(f0, f1):
                idx = np.arange(offsets[f] + 1, offsets[f + 1] + 1)
                lines.append("l " + " ".join(map(str, idx.tolist())))
            fh.write(("\n".join(lines) + "\n").encode())


def write_mesh(
    path,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    precision: int = 7,
) -> None:
    """Write a triangle mesh: ``vertices (N, 3)``, ``faces (M, 3)``, ``colors (N, 3)`` in [0, 1]."""
    dec = [decimals_for(vertices, precision)] * 3
    if colors is None:
        rows, lits = vertices, [b"v ", b" ", b" ", b"\n"]
    else:
        rows, lits = np.hstack([vertices, colors]), [b"v "] + [b" "] * 5 + [b"\n"]
        dec += [4, 4, 4]
    step = _CHUNK * 32
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(
            f"# fiberfill tube mesh: {len(vertices)} vertices, {len(faces)} triangles\n".encode()
        )
        for s in range(0, len(rows), step):
            fh.write(format_rows(rows[s : s + step], lits, dec))
        fh.write(b"g tubes\n")
        for s in range(0, len(faces), step):
            fh.write(format_rows(faces[s : s + step] + 1, [b"f ", b" ", b" ", b"\n"], 0))
