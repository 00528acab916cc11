"""Wavefront OBJ polylines: ``v`` lines and one ``l`` element per fiber.

Blender, Houdini, trimesh and most DCC tools read OBJ ``l`` elements as curves or edges.
"""

from __future__ import annotations

import numpy as np

from .._util import atomic_path
from ..aggregate import Aggregate

_CHUNK = 1 << 16  # fibers per formatted block: bounded memory for a million fibers


def write(aggregate: Aggregate, path, *, precision: int = 7) -> None:
    pts = aggregate.points
    counts = aggregate.counts
    offsets = aggregate.offsets
    fmt_v = f"v %.{precision}g %.{precision}g %.{precision}g\n"
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# fiberfill aggregate: {len(counts)} fibers, {len(pts)} vertices\n")
        for s in range(0, len(pts), _CHUNK * 32):
            block = pts[s : s + _CHUNK * 32]
            fh.write((fmt_v * len(block)) % tuple(block.ravel()))
        fh.write("g fibers\n")
        for f0 in range(0, len(counts), _CHUNK):
            f1 = min(len(counts), f0 + _CHUNK)
            lines = []
            for f in range(f0, f1):
                idx = np.arange(offsets[f] + 1, offsets[f + 1] + 1)
                lines.append("l " + " ".join(map(str, idx.tolist())))
            fh.write("\n".join(lines) + "\n")
