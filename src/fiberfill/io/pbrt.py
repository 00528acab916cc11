"""pbrt-v4 scene (``.pbrt``): each fiber a ``curve`` shape of cubic Bézier segments.

Each fiber polyline of ``n`` vertices becomes one ``Shape "curve"`` with ``3 (n - 1) + 1``
control points (``"string basis" "bezier"``, ``"integer degree" 3``, pbrt's rule for a
multi-segment Bézier curve), ``"string type" "cylinder"`` and ``width0 = width1`` the
fiber's diameter. ``smooth=True`` (the default) makes the Bézier segments the Catmull-Rom
spline through the fiber's vertices (C1, passes through every vertex); ``smooth=False``
places the inner control points at thirds of each segment, which is the polyline itself.

The file is a whole scene: a camera that frames the aggregate, a film, an environment
light and a diffuse material per fiber colour (fibers are grouped by colour, so a mixture
needs a handful of ``Material`` statements; past 256 distinct colours each fiber gets its
own). Numbers are fixed-point text written by a compiled formatter (``io._text``), 7
significant digits of the largest coordinate. ``scene=False`` writes
only the shapes, to ``Include`` from a scene of one's own.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from .._util import FiberfillError, atomic_path, check_finite
from ..aggregate import Aggregate
from ._text import decimals_for, format_rows

__all__ = ["write", "bezier_control_points"]

log = logging.getLogger(__name__)

_CHUNK = 1 << 12  # fibers formatted per block
_MAX_GROUPS = 256  # more distinct colours than this: one Material per fiber


def bezier_control_points(p: np.ndarray, *, smooth: bool = True) -> np.ndarray:
    """Cubic Bézier control points of polylines ``p (G, n, 3)``: ``(G, 3 (n - 1) + 1, 3)``.

    Segment ``i`` has control points ``p_i, b_i1, b_i2, p_(i+1)``. With ``smooth`` the
    inner ones are Catmull-Rom tangents, ``b_i1 = p_i + (p_(i+1) - p_(i-1)) / 6`` and
    ``b_i2 = p_(i+1) - (p_(i+2) - p_i) / 6``, end points repeated at the ends; without it,
    ``p_i + (p_(i+1) - p_i) / 3`` and ``p_i + 2 (p_(i+1) - p_i) / 3``.
    """
    g, n, _ = p.shape
    out = np.empty((g, 3 * (n - 1) + 1, 3))
    out[:, 0::3] = p
    a, b = p[:, :-1], p[:, 1:]
    if smooth:
        prev = np.concatenate([p[:, :1], p[:, :-2]], axis=1)
        nxt = np.concatenate([p[:, 2:], p[:, -1:]], axis=1)
        out[:, 1::3] = a + (b - prev) / 6.0
        out[:, 2::3] = b - (nxt - a) / 6.0
    else:
        out[:, 1::3] = a + (b - a) / 3.0
        out[:, 2::3] = a + 2.0 * (b - a) / 3.0
    return out


def _material(rgb) -> bytes:
    return b'  Material "diffuse" "rgb reflectance" [ %.6g %.6g %.6g ]\n' % tuple(map(float, rgb))


def _write_curves(raw, aggregate, fibers_in, widths, rgb, smooth, p_dec, w_dec) -> None:
    """Shape lines of ``fibers_in`` (sorted by count), each in its own Material block
    where ``rgb (F, 3)`` is given."""
    counts, offsets = aggregate.counts, aggregate.offsets
    sorted_counts = counts[fibers_in]
    cuts = np.flatnonzero(np.diff(sorted_counts)) + 1
    shape = (
        b'  Shape "curve" "string type" [ "cylinder" ] "string basis" [ "bezier" ] '
        b'"integer degree" [ 3 ] "float width0" [ '
    )
    for same in np.split(fibers_in, cuts):
        if len(same) == 0:
            continue
        n = int(counts[same[0]])
        for c0 in range(0, len(same), _CHUNK):
            fibers = same[c0 : c0 + _CHUNK]
            idx = offsets[fibers][:, None] + np.arange(n)[None, :]
            cp = bezier_control_points(aggregate.points[idx], smooth=smooth)
            m = cp.shape[1]
            w = widths[fibers][:, None]
            cols = [w, w, cp.reshape(len(fibers), -1)]
            dec = [w_dec, w_dec] + [p_dec] * (3 * m)
            head = [shape]
            tail = b" ]\n"
            if rgb is not None:
                cols.insert(0, rgb[fibers])
                dec = [4, 4, 4] + dec
                head = [b'AttributeBegin\n  Material "diffuse" "rgb reflectance" [ ', b" ", b" "]
                head.append(b" ]\n" + shape)
                tail = b" ]\nAttributeEnd\n"
            literals = [
                *head,
                b' ] "float width1" [ ',
                b' ]\n    "point3 P" [ ',
                *([b" "] * (3 * m - 1)),
                tail,
            ]
            raw.write(format_rows(np.concatenate(cols, axis=1), literals, dec))


def _camera(aggregate: Aggregate, fov: float, resolution):
    """The preview's and Mitsuba's framing camera (front view, y up), as pbrt's ``LookAt``
    and its ``fov``, which pbrt gives for the image's shorter side."""
    from ..camera import framing_camera

    points = aggregate.points if len(aggregate.points) else np.array([[0.0, 0, 0], [1, 1, 1]])
    width, height = int(resolution[0]), int(resolution[1])
    cam = framing_camera(points, view="front", up="y", width=width, height=height, fov=fov)
    short_fov = fov
    if width < height:  # pbrt's fov spans the width then
        short_fov = math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * width / height))
    return np.asarray(cam.origin), np.asarray(cam.target), np.asarray(cam.up), short_fov


def write(
    aggregate: Aggregate,
    path,
    *,
    smooth: bool = True,
    scene: bool = True,
    resolution: tuple[int, int] = (640, 640),
    spp: int = 64,
    fov: float = 30.0,
    color=(0.8, 0.75, 0.7),
) -> None:
    """Write ``aggregate`` as a pbrt-v4 scene of ``curve`` shapes.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    path : path-like
        The ``.pbrt`` file.
    smooth : bool
        Catmull-Rom Bézier segments through the vertices (default) or the exact polyline.
    scene : bool
        A complete scene (camera, film, light, materials) or only the shapes.
    resolution, spp, fov
        Film size in pixels, samples per pixel, vertical field of view in degrees.
    color : (3,) float
        Fiber reflectance where the aggregate has no colours.
    """
    if len(resolution) != 2 or min(resolution) < 1:
        raise FiberfillError(f"resolution is {resolution!r}; it must be two positive integers")
    counts = aggregate.counts
    widths = 2.0 * aggregate.radii
    if aggregate.colors is not None:
        palette, group = np.unique(aggregate.colors, axis=0, return_inverse=True)
        group = group.ravel()
    else:
        palette, group = np.asarray([color], np.float32), np.zeros(len(counts), np.int64)
    check_finite("fiber points", aggregate.points)
    # Fixed-point text: 7 significant digits of the largest coordinate and the thinnest width.
    p_dec = decimals_for(aggregate.points, 7)
    positive = widths[widths > 0]
    w_dec = decimals_for(positive.min(keepdims=True), 7) if len(positive) else 0
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(f"# fiberfill aggregate: {len(counts)} fibers, pbrt-v4 curves\n")
        if scene:
            eye, look, up, pbrt_fov = _camera(aggregate, fov, resolution)
            # pbrt looks along +z with x to the left (a left-handed frame): the image's
            # x axis is flipped against the other renderers'; Scale -1 1 1 mirrors it back.
            fh.write("Scale -1 1 1\n")
            fh.write(
                "LookAt {} {} {}\n       {} {} {}\n       {} {} {}\n".format(
                    *(f"{x:.6g}" for x in (*eye, *look, *up))
                )
            )
            fh.write(f'Camera "perspective" "float fov" [ {pbrt_fov:.7g} ]\n')
            fh.write(f'Sampler "zsobol" "integer pixelsamples" [ {int(spp)} ]\n')
            fh.write('Integrator "volpath" "integer maxdepth" [ 8 ]\n')
            fh.write(
                f'Film "rgb" "integer xresolution" [ {int(resolution[0])} ] '
                f'"integer yresolution" [ {int(resolution[1])} ] '
                '"string filename" [ "fibers.exr" ]\n'
            )
            fh.write("WorldBegin\n")
            fh.write('LightSource "infinite" "rgb L" [ 1 1 1 ]\n')
        fh.flush()
        raw = fh.buffer
        # Fibers sorted by colour, then vertex count: each block is one table of numbers.
        order = np.lexsort((counts, group))
        if len(palette) <= _MAX_GROUPS:
            cuts = np.flatnonzero(np.diff(group[order])) + 1
            for members in np.split(order, cuts):
                if len(members) == 0:
                    continue
                raw.write(b"AttributeBegin\n")
                raw.write(_material(palette[group[members[0]]]))
                _write_curves(raw, aggregate, members, widths, None, smooth, p_dec, w_dec)
                raw.write(b"AttributeEnd\n")
        else:
            # Many colours (one per fiber): each fiber its own attribute block.
            rgb = palette[group].astype(np.float64)
            _write_curves(raw, aggregate, order, widths, rgb, smooth, p_dec, w_dec)
    log.info("wrote %s: %d fibers", path, len(counts))
