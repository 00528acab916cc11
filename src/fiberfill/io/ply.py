"""PLY (``.ply``): the fibers as a ``vertex`` element and an ``edge`` element.

Each vertex has ``x y z`` (float32), ``radius`` (float32, its fiber's radius), a ``fiber``
index (int32) and, where the aggregate has colours, ``red green blue`` (uchar). Each edge
(``vertex1 vertex2``, int32) joins two consecutive vertices of a fiber, the element name
and properties of the PLY description (Turk, 1994), so trimesh, Blender, MeshLab and
CloudCompare read the fibers as polylines. With ``tubes=True`` the file holds a triangle
mesh of thin cylinders instead (``io.tubes``). Binary little-endian by default, written
as a few ``tobytes`` blocks.
"""

from __future__ import annotations

import logging

import numpy as np

from .._util import atomic_path
from ..aggregate import Aggregate, segment_pairs
from . import tubes as _tubes

__all__ = ["write", "write_mesh"]

log = logging.getLogger(__name__)


def _rgb8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(colors) * 255.0), 0, 255).astype(np.uint8)


def _header(fmt: str, comment: str, elements: list[tuple[str, int, list[str]]]) -> bytes:
    lines = ["ply", f"format {fmt} 1.0", f"comment {comment}"]
    for name, count, props in elements:
        lines.append(f"element {name} {count}")
        lines.extend(f"property {p}" for p in props)
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def _write_table(fh, table: np.ndarray, binary: bool, fmt_row: str) -> None:
    if binary:
        fh.write(table.view(np.uint8))  # the records as they are, no copy
        return
    flat = [table[name] for name in table.dtype.names]
    columns = []
    for col in flat:
        columns.append(col.reshape(len(table), -1))
    rows = np.concatenate([c.astype(np.float64) for c in columns], axis=1)
    step = 1 << 16
    for s in range(0, len(rows), step):
        block = rows[s : s + step]
        fh.write(((fmt_row * len(block)) % tuple(block.ravel())).encode("ascii"))


def write(
    aggregate: Aggregate,
    path,
    *,
    binary: bool = True,
    tubes: bool = False,
    sides: int = 6,
    caps: bool = True,
) -> None:
    """Write ``aggregate`` as PLY polylines (vertex + edge), or as a tube mesh.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    path : path-like
        The ``.ply`` file.
    binary : bool
        Binary little-endian (default) or ASCII.
    tubes, sides, caps
        Write a triangle mesh of cylinders around each fiber instead
        (see ``io.tubes.tube_mesh``).
    """
    if tubes:
        vertices, faces, colors = _tubes.tube_mesh(aggregate, sides=sides, caps=caps)
        write_mesh(path, vertices, faces, colors=colors, binary=binary)
        return
    counts = aggregate.counts
    n = len(aggregate.points)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("radius", "<f4"), ("fiber", "<i4")]
    props = ["float x", "float y", "float z", "float radius", "int fiber"]
    if aggregate.colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        props += ["uchar red", "uchar green", "uchar blue"]
    vert = np.empty(n, dtype=fields)
    for i, axis in enumerate("xyz"):
        vert[axis] = aggregate.points[:, i]
    vert["radius"] = np.repeat(aggregate.radii, counts)
    vert["fiber"] = np.repeat(np.arange(len(counts), dtype=np.int32), counts)
    if aggregate.colors is not None:
        rgb = np.repeat(_rgb8(aggregate.colors), counts, axis=0)
        vert["red"], vert["green"], vert["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    seg = segment_pairs(counts, np.dtype("<i4"))
    edge = seg.view([("vertex1", "<i4"), ("vertex2", "<i4")]).reshape(-1)
    fmt = "binary_little_endian" if binary else "ascii"
    header = _header(
        fmt,
        f"fiberfill aggregate: {len(counts)} fibers",
        [("vertex", n, props), ("edge", len(edge), ["int vertex1", "int vertex2"])],
    )
    vfmt = "%.7g %.7g %.7g %.7g %d" + (" %d %d %d" if aggregate.colors is not None else "") + "\n"
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        _write_table(fh, vert, binary, vfmt)
        _write_table(fh, edge, binary, "%d %d\n")
    log.info("wrote %s: %d fibers", path, len(counts))


def write_mesh(
    path,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    colors: np.ndarray | None = None,
    binary: bool = True,
) -> None:
    """Write a triangle mesh: ``vertices (N, 3)``, ``faces (M, 3)``, ``colors (N, 3)`` in [0, 1]."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    props = ["float x", "float y", "float z"]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        props += ["uchar red", "uchar green", "uchar blue"]
    vert = np.empty(len(vertices), dtype=fields)
    for i, axis in enumerate("xyz"):
        vert[axis] = vertices[:, i]
    if colors is not None:
        rgb = _rgb8(colors)
        vert["red"], vert["green"], vert["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    face = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face["n"] = 3
    face["v"] = faces
    fmt = "binary_little_endian" if binary else "ascii"
    header = _header(
        fmt,
        "fiberfill tube mesh",
        [("vertex", len(vert), props), ("face", len(face), ["list uchar int vertex_indices"])],
    )
    vfmt = "%.7g %.7g %.7g" + (" %d %d %d" if colors is not None else "") + "\n"
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        _write_table(fh, vert, binary, vfmt)
        _write_table(fh, face, binary, "%d %d %d %d\n")
