"""The viewer's two binary messages, read by ``viewer/static/viewer.js``: a fill's fibers and a
shape's ghost. The studio sends them over its websocket and HTTP, the notebook widget over
its comm; neither needs a web framework to build them (numpy only, igl for a ghost).
"""

from __future__ import annotations

import json
import struct

import numpy as np

__all__ = ["geometry_message", "depth_message", "ghost_message"]


def geometry_message(
    agg, depth: np.ndarray | None, bounds, *, quantised: bool = False, **header
) -> bytes:
    """One binary message: a JSON header, then float32/int32 arrays, 4-byte aligned.

    Parameters
    ----------
    agg : Aggregate
    depth : (V,) float or None
        Signed distance of each vertex to the surface (< 0 inside), for colour by depth;
        None leaves it out (the header says ``"depth": false``; it can follow alone).
    bounds : ((3,) float, (3,) float)
        The shape's box: the view frames it.
    quantised : bool
        Points as uint16 steps across their own box (the header's ``"quantised": [lo,
        hi]``; a step is 1/65535 of the box, under a thousandth of a unit for a 50-unit
        shape): half the bytes, for display only (the studio's websocket, the notebook's
        comm). Otherwise float32.
    **header
        More header entries (the studio's fill id, command line, ...).

    Returns
    -------
    bytes
        ``[header length u32] header JSON`` (padded to 4 bytes), then points (V, 3) f32,
        counts (F,) i32, kinds (F,) i32, radii (F,) f32, depth (V,) f32 (if given).
    """
    kinds_meta = [
        {"name": k["name"], "color": k["color"], "radius": k["radius"]} for k in agg.params["kinds"]
    ]
    lo, hi = (np.asarray(b, float).tolist() for b in bounds)
    head = {
        "type": "geometry",
        "fibers": int(agg.n_fibers),
        "vertices": int(len(agg.points)),
        "kinds": kinds_meta,
        "bounds": [lo, hi],
        "seed": agg.params.get("seed"),
        "depth": depth is not None,
    } | header
    points = np.asarray(agg.points)
    if quantised:  # (V, 3) uint16 across the points' box, padded to 4 bytes
        points, plo, phi = _quantised(points)
        head["quantised"] = [plo.tolist(), phi.tolist()]
    text = json.dumps(head).encode()
    text += b" " * (-(len(text) + 4) % 4)
    kinds = agg.kinds if agg.kinds is not None else np.zeros(agg.n_fibers, np.int32)
    # One buffer, each array converted straight into its place, then one copy into the
    # bytes asked for (100k fibers are 52 MB).
    arrays = [(points, np.float32), (agg.counts, np.int32), (kinds, np.int32),
              (agg.radii, np.float32)]  # fmt: skip
    arrays += [] if depth is None else [(depth, np.float32)]
    out = np.empty(4 + len(text) + 4 * sum(np.size(a) for a, _ in arrays), np.uint8)
    out[:4] = np.frombuffer(struct.pack("<I", len(text)), np.uint8)
    out[4 : 4 + len(text)] = np.frombuffer(text, np.uint8)
    at = 4 + len(text)
    for arr, dtype in arrays:
        n = np.size(arr)
        out[at : at + 4 * n].view(dtype)[:] = np.ravel(arr)
        at += 4 * n
    return out.tobytes()


def _quantised(points: np.ndarray):
    """``points (V, 3)`` as uint16 steps across their box, flat and padded to 4 bytes (seen
    as float32 for the message's buffer), and the box ``lo, hi (3,)``. Column by column:
    numpy's reductions and broadcasts over rows of 3 are ten times slower (6 ms against
    0.6 ms for 2048 fibers)."""
    plo = np.array([points[:, k].min() if len(points) else 0.0 for k in range(3)])
    phi = np.array([points[:, k].max() if len(points) else 1.0 for k in range(3)])
    scale = 65535.0 / np.maximum(phi - plo, 1e-30)
    q = np.zeros(3 * len(points) + len(points) % 2, np.uint16)
    grid = q[: 3 * len(points)].reshape(-1, 3)
    for k in range(3):
        column = points[:, k] - plo[k]
        column *= scale[k]
        grid[:, k] = np.rint(column, out=column)
    return q.view(np.float32), plo, phi


def depth_message(depth: np.ndarray, **header) -> bytes:
    """A fill's depth on its own, after its geometry message: ``[header length u32]``
    header JSON (``"type": "depth"`` and ``header``'s entries, padded to 4 bytes), then
    depth (V,) f32 (signed distance to the surface, < 0 inside)."""
    text = json.dumps({"type": "depth", "vertices": int(len(depth))} | header).encode()
    text += b" " * (-(len(text) + 4) % 4)
    return struct.pack("<I", len(text)) + text + np.ascontiguousarray(depth, "<f4").tobytes()


def ghost_message(shape) -> bytes:
    """The shape as triangles: ``[nv u32][nf u32] vertices f32 (V,3) faces u32 (F,3)``; a
    mesh's own, marching cubes of an analytic shape's distance, none for a point cloud."""
    from ..shapes import Mesh

    if isinstance(shape, Mesh):
        v, f = shape.vertices, shape.faces
    elif shape is None or hasattr(shape, "vertices"):
        return struct.pack("<II", 0, 0)
    else:
        import igl

        lo, hi = (np.asarray(b, float) for b in shape.bounds)
        pad = 0.05 * (hi - lo).max()
        n = 48
        axes = [np.linspace(lo[i] - pad, hi[i] + pad, n) for i in range(3)]
        gz, gy, gx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        v, f, _ = igl.marching_cubes(np.asarray(shape.sdf(pts), float), pts, n, n, n, 0.0)
    v = np.ascontiguousarray(v, np.float32)
    f = np.ascontiguousarray(f, np.uint32)
    return struct.pack("<II", len(v), len(f)) + v.tobytes() + f.tobytes()
