"""A fast preview: the fibers as depth-cued ink lines, in numpy, no renderer needed.

Each segment is sampled twice per pixel of its projected length and splatted bilinearly
into a density image; the picture is ``exp(-ink * density)``, so overlapping fibers darken
like ink on paper and the result does not depend on drawing order. Near fibers carry
more ink than far ones (the depth cue).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from .._util import FiberfillError, atomic_path
from ..aggregate import Aggregate
from ..camera import Camera, framing_camera

__all__ = ["preview", "preview_image", "save_png"]

log = logging.getLogger(__name__)


def _splat(uv, weight, width, height):
    """Bilinear splat of samples ``uv (S, 2)`` with ``weight (S,)``: ``(H, W)`` density."""
    u, v = uv[:, 0] - 0.5, uv[:, 1] - 0.5
    i0, j0 = np.floor(u), np.floor(v)
    fu, fv = u - i0, v - j0
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    out = np.zeros(width * height)
    for di, dj, w in (
        (0, 0, (1 - fu) * (1 - fv)),
        (1, 0, fu * (1 - fv)),
        (0, 1, (1 - fu) * fv),
        (1, 1, fu * fv),
    ):
        i, j = i0 + di, j0 + dj
        ok = (i >= 0) & (i < width) & (j >= 0) & (j < height)
        out += np.bincount((j * width + i)[ok], (weight * w)[ok], minlength=width * height)
    return out.reshape(height, width)


def preview_image(
    aggregate: Aggregate,
    *,
    camera: Camera | None = None,
    view: str | tuple[float, float, float] = "front",
    up: str = "y",
    width: int = 800,
    height: int = 600,
    ink: float = 1.5,
    depth_cue: float = 0.7,
    color: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """Draw ``aggregate`` as depth-cued lines on white.

    Parameters
    ----------
    aggregate : Aggregate
    camera : Camera, optional
        Default: ``framing_camera(aggregate.points, view=view, up=up, width, height)``.
    view, up, width, height
        See ``framing_camera``; ignored when ``camera`` is given.
    ink : float
        Darkness of one line (optical density per pixel); > 0.
    depth_cue : float
        In [0, 1): the farthest fibers carry ``1 - depth_cue`` of the nearest ones' ink.
    color : (3,) float, optional
        Linear RGB of all fibers; default: the aggregate's colours, or near-black.

    Returns
    -------
    (H, W, 3) uint8
        sRGB image.
    """
    if not (np.isfinite(ink) and ink > 0):
        raise FiberfillError(f"ink is {ink!r}; it must be a number > 0")
    if not 0 <= depth_cue < 1:
        raise FiberfillError(f"depth cue is {depth_cue!r}; it must be in [0, 1)")
    if camera is None:
        camera = framing_camera(aggregate.points, view=view, up=up, width=width, height=height)
    w, h = camera.width, camera.height
    uv, depth = camera.project(aggregate.points)
    seg = aggregate.segments()
    a, b = uv[seg[:, 0]], uv[seg[:, 1]]
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    seg, a, b = seg[ok], a[ok], b[ok]
    length = np.linalg.norm(b - a, axis=1)
    n = np.clip(np.ceil(2.0 * length), 1, 4 * (w + h)).astype(np.int64)
    # Sample k of segment s sits at t = (k + 0.5) / n_s and carries length_s / n_s.
    s_idx = np.repeat(np.arange(len(seg)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(len(s_idx)) - start + 0.5) / n[s_idx]
    pts = a[s_idx] + (b - a)[s_idx] * t[:, None]
    d = depth[seg[:, 0]][s_idx]
    d_lo, d_hi = float(depth.min()), float(depth.max())
    cue = 1.0 - depth_cue * (d - d_lo) / max(d_hi - d_lo, 1e-12)
    weight = ink * cue * np.maximum(length, 0.5)[s_idx] / n[s_idx]

    # Fiber colour: white fibers still show (absorb 0.2), black ones absorb fully.
    if color is not None:
        absorb = np.broadcast_to(1.0 - 0.8 * np.clip(np.asarray(color, float), 0, 1), (3,))
        dens = _splat(pts, weight, w, h)
        rgb = np.exp(-dens[..., None] * absorb)
    elif aggregate.colors is not None:
        fiber_of_vertex = np.repeat(np.arange(aggregate.n_fibers), aggregate.counts)
        absorb = 1.0 - 0.8 * np.clip(aggregate.colors[fiber_of_vertex[seg[:, 0]]], 0, 1)
        rgb = np.stack(
            [np.exp(-_splat(pts, weight * absorb[s_idx, c], w, h)) for c in range(3)], axis=-1
        )
    else:
        dens = _splat(pts, weight, w, h)
        rgb = np.exp(-dens[..., None] * np.array([0.92, 0.95, 1.0]))
    return _to_srgb8(rgb)


def _to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB ``(H, W, 3)`` in [0, 1] to sRGB uint8."""
    x = np.clip(rgb, 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(255.0 * s).astype(np.uint8)


IMAGE_SUFFIXES = ("png", "jpg", "jpeg")


def check_image_path(path: str | os.PathLike, what: str = "image") -> str:
    """Refuse an image path before any work: a suffix other than .png, .jpg or .jpeg, or a
    folder that does not exist. Returns the suffix, lower case, without the dot."""
    suffix = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    if suffix not in IMAGE_SUFFIXES:
        raise FiberfillError(f"{what} {os.fspath(path)!r} must end in .png, .jpg or .jpeg")
    folder = os.path.dirname(os.fspath(path))
    if folder and not os.path.isdir(folder):
        raise FiberfillError(f"output folder {folder!r} does not exist; create it first")
    return suffix


def save_png(image: np.ndarray, path: str | os.PathLike) -> None:
    """Write ``image (H, W, 3) uint8`` to ``path`` (PNG or JPEG by suffix), atomically."""
    try:
        from PIL import Image
    except ImportError:
        raise FiberfillError(
            "writing images needs Pillow: pip install pillow (or fiberfill[render])"
        ) from None
    suffix = check_image_path(path)
    with atomic_path(path) as tmp:
        im = Image.fromarray(np.ascontiguousarray(image, np.uint8))
        if suffix == "png":
            im.save(tmp, format="PNG", optimize=True)
        else:
            im.save(tmp, format="JPEG", quality=90)


def preview(aggregate: Aggregate, path: str | os.PathLike, **options) -> np.ndarray:
    """Draw ``aggregate`` with ``preview_image(**options)`` and write it to ``path``.

    Examples
    --------
    >>> import fiberfill as ff
    >>> from fiberfill.render import preview
    >>> agg = ff.fill(ff.builtin("sphere"), 64, rng=1)
    >>> preview(agg, "sphere.png", width=320, height=240).shape  # doctest: +SKIP
    (240, 320, 3)
    """
    image = preview_image(aggregate, **options)
    save_png(image, path)
    log.info("wrote preview %s (%dx%d)", path, image.shape[1], image.shape[0])
    return image
