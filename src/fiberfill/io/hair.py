"""Cem Yuksel's binary HAIR format (``.hair``), read by many hair renderers and research codes.

Layout (little-endian), after the format's published description: a 128-byte header

=======  ==========  =======================================================
offset   type        field
=======  ==========  =======================================================
0        char[4]     signature ``b"HAIR"``
4        uint32      number of strands
8        uint32      total number of points
12       uint32      bit flags of the arrays present: 1 segments, 2 points,
                     4 thickness, 8 transparency, 16 colour
16       uint32      default segments per strand (used without a segments array)
20       float32     default thickness
24       float32     default transparency
28       float32[3]  default colour
40       char[88]    information text, zero padded
=======  ==========  =======================================================

then, in this order and only where their bit is set: segments ``(F,) uint16`` (vertices
minus one), points ``(V, 3) float32``, thickness ``(V,) float32``, transparency
``(V,) float32`` and colour ``(V, 3) float32``. fiberfill writes the segments, points and
thickness arrays always (thickness is the fiber's diameter, twice its radius) and the
colour array when the aggregate has colours. Each array is one ``tobytes`` call, so a
million fibers take well under a second plus the disk.
"""

from __future__ import annotations

import logging
import struct

import numpy as np

from .._util import FiberfillError, atomic_path
from ..aggregate import Aggregate

__all__ = ["write", "read", "HEADER", "SEGMENTS_BIT", "POINTS_BIT", "THICKNESS_BIT"]

log = logging.getLogger(__name__)

#: ``struct`` layout of the 128-byte header.
HEADER = struct.Struct("<4sIIIIff3f88s")
SEGMENTS_BIT, POINTS_BIT, THICKNESS_BIT, TRANSPARENCY_BIT, COLORS_BIT = 1, 2, 4, 8, 16
_MAX_SEGMENTS = 0xFFFF


def write(aggregate: Aggregate, path, *, default_color=(0.5, 0.5, 0.5)) -> None:
    """Write ``aggregate`` as a HAIR file.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    path : path-like
        The ``.hair`` file.
    default_color : (3,) float
        The header's default colour, used by readers where the aggregate has no colours.
    """
    counts = aggregate.counts
    if len(counts) >= 2**32 or len(aggregate.points) >= 2**32:
        raise FiberfillError("HAIR counts are 32-bit: at most 2^32 - 1 strands and points")
    if len(counts) and counts.max() - 1 > _MAX_SEGMENTS:
        raise FiberfillError(
            f"a fiber has {int(counts.max())} vertices; HAIR allows at most "
            f"{_MAX_SEGMENTS + 1} per strand"
        )
    flags = SEGMENTS_BIT | POINTS_BIT | THICKNESS_BIT
    if aggregate.colors is not None:
        flags |= COLORS_BIT
    info = f"fiberfill: {len(counts)} fibers".encode("ascii")[:87]
    d_seg = int(counts[0] - 1) if len(counts) else 0
    d_thick = float(2 * aggregate.radii[0]) if len(counts) else 0.0
    header = HEADER.pack(
        b"HAIR",
        len(counts),
        len(aggregate.points),
        flags,
        d_seg,
        d_thick,
        0.0,
        *(float(c) for c in default_color),
        info,
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        fh.write((counts - 1).astype("<u2").tobytes())
        fh.write(np.ascontiguousarray(aggregate.points, "<f4").tobytes())
        fh.write(np.repeat((2 * aggregate.radii).astype("<f4"), counts).tobytes())
        if aggregate.colors is not None:
            fh.write(np.repeat(aggregate.colors.astype("<f4"), counts, axis=0).tobytes())
    log.info("wrote %s: %d fibers", path, len(counts))


def read(path) -> Aggregate:
    """Read a HAIR file (any combination of arrays) into an Aggregate.

    Per-point thickness becomes the per-fiber radius (half the strand's first thickness);
    per-point colour becomes the strand's first point's colour. Transparency is skipped.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    if len(data) < HEADER.size:
        raise FiberfillError(f"{str(path)!r} is {len(data)} bytes: a HAIR header needs 128")
    sig, n_strands, n_points, flags, d_seg, d_thick, d_transp, r, g, b, _info = HEADER.unpack_from(
        data
    )
    if sig != b"HAIR":
        raise FiberfillError(f"{str(path)!r} starts with {sig!r}; a HAIR file starts with b'HAIR'")
    pos = HEADER.size

    def take(dtype, count):
        nonlocal pos
        size = np.dtype(dtype).itemsize * count
        if pos + size > len(data):
            raise FiberfillError(f"{str(path)!r} is truncated: its header promises more data")
        arr = np.frombuffer(data, dtype, count, pos)
        pos += size
        return arr

    if not flags & POINTS_BIT:
        raise FiberfillError(f"{str(path)!r} has no points array")
    # The sizes the header claims, checked against the file before anything is allocated.
    need = 12 * n_points + (2 * n_strands if flags & SEGMENTS_BIT else 0)
    if need > len(data) - pos:
        raise FiberfillError(
            f"{str(path)!r} is truncated: its header promises {n_strands} strands and "
            f"{n_points} points, more than its {len(data)} bytes hold"
        )
    if flags & SEGMENTS_BIT:
        counts = take("<u2", n_strands).astype(np.int64) + 1
    elif n_strands * (d_seg + 1) != n_points:
        raise FiberfillError(
            f"{str(path)!r}: {n_strands} strands of {d_seg} segments are "
            f"{n_strands * (d_seg + 1)} points, header says {n_points}"
        )
    else:
        counts = np.full(n_strands, d_seg + 1, np.int64)
    points = take("<f4", 3 * n_points).reshape(-1, 3).astype(np.float64)
    if int(counts.sum()) != n_points:
        raise FiberfillError(
            f"{str(path)!r}: segments add up to {int(counts.sum())} points, header says {n_points}"
        )
    first = np.zeros(n_strands, np.int64)
    np.cumsum(counts[:-1], out=first[1:])
    if flags & THICKNESS_BIT:
        radii = take("<f4", n_points)[first] / 2.0 if n_strands else np.zeros(0)
    else:
        radii = np.full(n_strands, d_thick / 2.0)
    if flags & TRANSPARENCY_BIT:
        take("<f4", n_points)
    colors = None
    if flags & COLORS_BIT:
        colors = take("<f4", 3 * n_points).reshape(-1, 3)[first]
    for name, a in (("points", points), ("thickness", radii), ("colours", colors)):
        if a is not None and not np.isfinite(a).all():
            raise FiberfillError(f"{str(path)!r} has NaN or infinite {name}")
    if (radii < 0).any():
        raise FiberfillError(f"{str(path)!r} has negative thickness")
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    last = first + counts - 1
    lengths = cum[last] - cum[first] if n_strands else np.zeros(0)
    return Aggregate(points=points, counts=counts, radii=radii, lengths=lengths, colors=colors)
