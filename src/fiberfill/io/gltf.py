"""glTF 2.0 (``.glb`` binary, ``.gltf`` with the buffer embedded): lines for web viewers.

The fibers are one mesh with one primitive of mode ``LINES`` (1): ``POSITION`` (float32,
with its min and max), ``COLOR_0`` (float32 RGB per vertex, the fiber's colour) where the
aggregate has colours, and ``uint32`` indices, two per segment. One primitive keeps the
JSON small for a million fibers; ``strips=True`` writes one ``LINE_STRIP`` (3) primitive
per fiber instead, the literal form, for tools that want a strip per fiber (its JSON
grows with the fiber count). ``tubes=True`` writes a ``TRIANGLES`` (4) primitive of
thin cylinders (``io.tubes``). glTF's unit is the metre and its up axis +Y: the node is
scaled by ``meters_per_unit``. Parameters and measures are in the scene's ``extras``.
"""

from __future__ import annotations

import base64
import json
import logging
import struct

import numpy as np

from .._util import FiberfillError, atomic_path, json_safe
from ..aggregate import Aggregate, segment_pairs
from . import tubes as _tubes

__all__ = ["write"]

log = logging.getLogger(__name__)

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UNSIGNED_INT = 5126, 5125
_LINES, _LINE_STRIP, _TRIANGLES = 1, 3, 4
_URI_MARK = "@@fiberfill-buffer@@"
_B64_BLOCK = 3 << 20


class _Buffer:
    """One binary buffer with a bufferView per array (4-byte aligned)."""

    def __init__(self):
        self.chunks, self.views, self.accessors, self.size = [], [], [], 0

    def add(self, array: np.ndarray, target: int | None) -> int:
        data = np.ascontiguousarray(array).ravel().view(np.uint8)  # written as is, no copy
        view = {"buffer": 0, "byteOffset": self.size, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.chunks.append(data)
        self.size += len(data)
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        return len(self.views) - 1

    def accessor(
        self, view: int, array: np.ndarray, kind: str, *, start=0, count=None, bounds=False
    ):
        """An accessor of rows ``start : start + count`` of ``array`` (all rows by default)."""
        part = array[start:] if count is None else array[start : start + count]
        acc = {
            "bufferView": view,
            "byteOffset": int(start * array[:1].nbytes),
            "componentType": _FLOAT if array.dtype == np.float32 else _UNSIGNED_INT,
            "count": len(part),
            "type": kind,
        }
        if bounds:
            width = array.shape[1]
            acc["min"] = part.min(axis=0).tolist() if len(part) else [0.0] * width
            acc["max"] = part.max(axis=0).tolist() if len(part) else [0.0] * width
        self.accessors.append(acc)
        return len(self.accessors) - 1


def write(
    aggregate: Aggregate,
    path,
    *,
    strips: bool = False,
    tubes: bool = False,
    sides: int = 6,
    caps: bool = True,
    meters_per_unit: float = 0.01,
) -> None:
    """Write ``aggregate`` as glTF lines (or tubes); the suffix picks ``.glb`` or ``.gltf``.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, optional ``colors (F, 3)``.
    path : path-like
        ``.glb`` (one binary file) or ``.gltf`` (JSON with the buffer as a data URI).
    strips : bool
        One ``LINE_STRIP`` primitive per fiber instead of one ``LINES`` primitive.
    tubes, sides, caps
        A triangle mesh of cylinders instead of lines (see ``io.tubes.tube_mesh``).
    meters_per_unit : float
        The node's scale: glTF units are metres.
    """
    if not (isinstance(meters_per_unit, int | float) and meters_per_unit > 0):
        raise FiberfillError(f"meters_per_unit is {meters_per_unit!r}; it must be > 0")
    if strips and tubes:
        raise FiberfillError("glTF: give strips or tubes, not both")
    buf = _Buffer()
    primitives = []
    pos, col, idx, mode = _geometry(aggregate, strips, tubes, sides, caps)
    if len(pos) >= 2**32:
        raise FiberfillError(f"glTF indices are 32-bit: {len(pos)} vertices is too many")
    pos_view = buf.add(pos, _ARRAY_BUFFER)
    col_view = None if col is None else buf.add(col, _ARRAY_BUFFER)
    if strips:
        offsets, counts = aggregate.offsets, aggregate.counts
        for f in range(len(counts)):
            attrs = {
                "POSITION": buf.accessor(
                    pos_view, pos, "VEC3", start=offsets[f], count=counts[f], bounds=True
                )
            }
            if col_view is not None:
                attrs["COLOR_0"] = buf.accessor(
                    col_view, col, "VEC3", start=offsets[f], count=counts[f]
                )
            primitives.append({"attributes": attrs, "mode": mode})
    else:
        attrs = {"POSITION": buf.accessor(pos_view, pos, "VEC3", bounds=True)}
        if col_view is not None:
            attrs["COLOR_0"] = buf.accessor(col_view, col, "VEC3")
        prim = {"attributes": attrs, "mode": mode}
        if idx is not None:
            prim["indices"] = buf.accessor(buf.add(idx, _ELEMENT_ARRAY_BUFFER), idx, "SCALAR")
        primitives.append(prim)
    if buf.size >= 2**32 - 2**20:
        raise FiberfillError(
            f"glTF buffers are limited to 4 GiB; these fibers need {buf.size / 2**30:.1f} GiB: "
            "write .usdc, .ply or .hair instead"
        )
    s = float(meters_per_unit)
    doc = {
        "asset": {"version": "2.0", "generator": "fiberfill"},
        "scene": 0,
        "scenes": [
            {
                "nodes": [0],
                "extras": json_safe(
                    {"fiberfill": {"params": aggregate.params, "measures": aggregate.measures}}
                ),
            }
        ],
        "nodes": [{"name": "fibers", "mesh": 0, "scale": [s, s, s]}],
        "meshes": [{"name": "fibers", "primitives": primitives}],
        "accessors": buf.accessors,
        "bufferViews": buf.views,
        "buffers": [{"byteLength": buf.size}],
    }
    _save(path, doc, buf)
    log.info("wrote %s: %d fibers", path, aggregate.n_fibers)


def _geometry(aggregate, strips, tubes, sides, caps):
    """``(positions, colours or None, indices or None, mode)`` of the fibers: a tube mesh,
    line strips, or line segments."""
    if tubes:
        vertices, faces, colors = _tubes.tube_mesh(aggregate, sides=sides, caps=caps)
        pos = np.ascontiguousarray(vertices, np.float32)
        col = None if colors is None else np.ascontiguousarray(colors, np.float32)
        idx = np.ascontiguousarray(faces, np.uint32).ravel()
        mode = _TRIANGLES
    else:
        pos = np.ascontiguousarray(aggregate.points, np.float32)
        col = None
        if aggregate.colors is not None:
            col = np.repeat(aggregate.colors.astype(np.float32), aggregate.counts, axis=0)
        idx = None if strips else segment_pairs(aggregate.counts, np.uint32).ravel()
        mode = _LINE_STRIP if strips else _LINES
    return pos, col, idx, mode


def _save(path, doc, buf) -> None:
    """Write ``doc`` and the buffer as .glb (binary chunks) or .gltf (the buffer as a base64
    data URI), atomically."""
    binary = str(path).lower().endswith(".glb")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        if binary:
            text = json.dumps(doc, separators=(",", ":"), allow_nan=False).encode("utf-8")
            text += b" " * ((-len(text)) % 4)
            total = 12 + 8 + len(text) + 8 + buf.size
            fh.write(struct.pack("<4sII", b"glTF", 2, total))
            fh.write(struct.pack("<I4s", len(text), b"JSON"))
            fh.write(text)
            fh.write(struct.pack("<I4s", buf.size, b"BIN\0"))
            for chunk in buf.chunks:
                fh.write(chunk)
        else:
            # The buffer as a base64 data URI, streamed in blocks of 3 MiB (no 1 GB copies).
            doc["buffers"][0]["uri"] = _URI_MARK
            text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
            head, tail = text.split(_URI_MARK)
            fh.write(head.encode("utf-8") + b"data:application/octet-stream;base64,")
            carry = b""
            for chunk in buf.chunks:
                view = memoryview(chunk).cast("B")
                for s in range(0, len(view), _B64_BLOCK):
                    block = carry + bytes(view[s : s + _B64_BLOCK])
                    cut = len(block) - len(block) % 3
                    fh.write(base64.b64encode(block[:cut]))
                    carry = block[cut:]
            fh.write(base64.b64encode(carry) + tail.encode("utf-8"))
