"""Developing a look's render: exposure, the backdrop, the denoiser and the ghost.

The path tracer gives linear RGB with the fibers' coverage (alpha) and, for the denoiser,
each pixel's albedo and normal (Mitsuba's ``aov`` integrator). These functions turn that
into the picture: the exposure that puts the aggregate's median at mid-grey without
clipping its highlights, a backdrop that stands apart from it, Intel Open Image Denoise
(``pyoidn``) guided by the albedo and normal, and the shape's ghost laid over as an
edge-lit veil (no path-traced speckles).
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = [
    "CLIP_SHARE",
    "GHOST_OPACITY",
    "TARGET_MEDIAN",
    "auto_exposure",
    "backdrop_for",
    "denoise",
    "ghost_color",
    "ghost_over",
    "luminance",
]

log = logging.getLogger(__name__)

#: The aggregate's median luminance after auto-exposure, linear (sRGB 0.48: grey 123).
TARGET_MEDIAN = 0.2
#: The most of the aggregate's pixels whose brightest channel auto-exposure lets clip.
CLIP_SHARE = 0.005
#: The ghost's opacity where it faces the camera and at its silhouette (edge-lit).
GHOST_OPACITY = (0.08, 0.25)
#: The backdrops: dark behind an aggregate brighter than ``_DARK_BELOW``, else light.
DARK_BACKDROP = (0.009, 0.010, 0.012)
LIGHT_BACKDROP = (0.60, 0.60, 0.62)
_DARK_BELOW = 0.08
_LUM = np.array([0.2126, 0.7152, 0.0722], np.float32)


def luminance(rgb: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear ``rgb (..., 3)``: ``(...)``."""
    return np.asarray(rgb, np.float32)[..., :3] @ _LUM


def _fiber_colour(rgb, alpha, coverage):
    """The fibers' own colour ``(n, 3)`` at the pixels they cover by more than half."""
    keep = coverage > 0.5
    return rgb[keep] / np.maximum(alpha[keep], 1e-3)[:, None]


def auto_exposure(rgb: np.ndarray, alpha: np.ndarray, coverage: np.ndarray) -> float:
    """The exposure that takes the aggregate's median luminance to ``TARGET_MEDIAN``,
    lowered where that would clip more than ``CLIP_SHARE`` of its pixels.

    Parameters
    ----------
    rgb : (H, W, 3) float
        Linear RGB, premultiplied by ``alpha`` (a look's render before its backdrop).
    alpha : (H, W) float
        The render's alpha (1 wherever there is geometry: the fibers, a floor).
    coverage : (H, W) float
        The fibers' own coverage (alpha of the fibers alone).

    Returns
    -------
    float
        1 where the fibers cover fewer than 16 pixels.
    """
    colour = _fiber_colour(rgb, alpha, coverage)
    if len(colour) < 16:
        return 1.0
    median = float(np.median(colour @ _LUM))
    if not median > 0:
        return 1.0
    k = TARGET_MEDIAN / median
    peak = float(np.percentile(colour.max(axis=1), 100.0 * (1.0 - CLIP_SHARE)))
    if peak * k > 0.98:
        k = 0.98 / peak
    return k


def backdrop_for(rgb: np.ndarray, alpha: np.ndarray, coverage: np.ndarray) -> tuple:
    """The backdrop behind an exposed render: ``DARK_BACKDROP`` behind an aggregate whose
    median luminance is at least ``_DARK_BELOW`` (sRGB 0.31), else ``LIGHT_BACKDROP``."""
    colour = _fiber_colour(rgb, alpha, coverage)
    median = float(np.median(colour @ _LUM)) if len(colour) else 1.0
    return DARK_BACKDROP if median >= _DARK_BELOW else LIGHT_BACKDROP


_SAID = []


def _say_once(message: str) -> None:
    if not _SAID:
        _SAID.append(message)
        log.warning(message)


def denoise(rgb: np.ndarray, albedo: np.ndarray, normal: np.ndarray) -> np.ndarray | None:
    """Intel Open Image Denoise (``pyoidn``) of a linear HDR render, guided by its
    albedo and normal; None, said once in one line, where pyoidn is missing or fails.

    Parameters
    ----------
    rgb, albedo, normal : (H, W, 3) float
        Linear RGB (any exposure), albedo in [0, 1], normals in [-1, 1].

    Returns
    -------
    (H, W, 3) float32 or None
    """
    try:
        import pyoidn
    except ImportError:
        _say_once("denoiser pyoidn is not installed (pip install pyoidn, or "
                  "fiberfill[render]): writing the plain render")  # fmt: skip
        return None
    f32 = np.float32
    try:
        return pyoidn.denoise(
            np.ascontiguousarray(np.maximum(rgb, 0), f32),
            np.ascontiguousarray(np.clip(albedo, 0, 1), f32),
            np.ascontiguousarray(np.clip(normal, -1, 1), f32),
            hdr=True,
        )
    except Exception as exc:  # the native library's errors come as anything
        _say_once(f"denoiser failed ({str(exc).splitlines()[0][:100]}): writing the plain render")
        return None


def ghost_color(backdrop) -> tuple:
    """The ghost's linear RGB: a light veil over a dark backdrop, a dark one over a light
    backdrop."""
    light = float(luminance(np.asarray(backdrop, np.float32))) < 0.2
    return (0.75, 0.8, 0.9) if light else (0.02, 0.022, 0.028)


def ghost_over(
    rgb: np.ndarray, ghost_alpha: np.ndarray, ghost_normal: np.ndarray, forward, backdrop
) -> np.ndarray:
    """The shape's ghost laid over a developed render, as a veil edge-lit like glass.

    Its opacity runs from ``GHOST_OPACITY[0]`` where the surface faces the camera to
    ``GHOST_OPACITY[1]`` at its silhouette; its colour (``ghost_color``) is light over a
    dark backdrop and dark over a light one, so it shows on either.

    Parameters
    ----------
    rgb : (H, W, 3) float
        The developed render, linear.
    ghost_alpha : (H, W) float
        The ghost mesh's coverage.
    ghost_normal : (H, W, 3) float
        Its shading normal, world space (the coverage-weighted average of a pixel).
    forward : (3,) float
        The camera's viewing direction.
    backdrop : (3,) float
        The backdrop's linear RGB.
    """
    n = np.asarray(ghost_normal, np.float32)
    length = np.linalg.norm(n, axis=-1)
    facing = np.abs(n @ np.asarray(forward, np.float32)) / np.maximum(length, 1e-6)
    edge = (1.0 - np.clip(facing, 0.0, 1.0)) ** 2
    lo, hi = GHOST_OPACITY
    opacity = np.clip(ghost_alpha, 0.0, 1.0) * (lo + (hi - lo) * edge)
    colour = np.array(ghost_color(backdrop), np.float32)
    return rgb * (1.0 - opacity[..., None]) + colour * opacity[..., None]
