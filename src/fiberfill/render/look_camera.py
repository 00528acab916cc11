"""The camera of a look: what is drawn framed from the look's view (or the side that shows
it largest), the frame's centre on the aggregate, the zoom, the focus, the floor."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .._util import MAX_COORDINATE, FiberfillError
from ..aggregate import Aggregate
from ..camera import _UP, Camera, check_image_size, framing_camera

__all__ = [
    "FIT_KEEP",
    "FIT_MARGINS",
    "LOOK_VIEWS",
    "floor_height",
    "focus_distance",
    "look_camera",
    "turned",
]

#: The framing's margin of each ``fit``: a fraction of the image half-size left empty.
FIT_MARGINS = {"tight": 0.03, "loose": 0.25}
#: The share of the fibers' vertices each ``fit`` frames, across and up the image: a
#: tight fit lets the farthest 0.25 % on each side (stray fiber ends) cross the edge.
FIT_KEEP = {"tight": 0.995, "loose": 1.0}
#: Each look's own direction from the aggregate to the camera (y up), which ``view="auto"``
#: turns about the up axis.
LOOK_VIEWS = {"studio": (0.35, 0.25, 1.0), "floor": (0.3, 0.55, 1.0),
              "macro": (0.25, 0.15, 1.0), "flat": (0.0, 0.0, 1.0)}  # fmt: skip


def _up_vector(up) -> np.ndarray:
    if isinstance(up, str):
        if up.lower() not in _UP:
            raise FiberfillError(f"up axis is {up!r}; use x, y or z")
        return np.array(_UP[up.lower()])
    v = np.asarray(up, float)
    return v / np.linalg.norm(v)


def floor_height(aggregate: Aggregate, up="y") -> float:
    """Height along ``up`` of the floor the aggregate rests on: its lowest point.

    The lowest of the fibers' vertices (less their radius) and of the shape's recorded
    bounds, so that no fiber pokes through the floor.
    """
    u = _up_vector(up)
    pts = np.asarray(aggregate.points, float)
    h = float(np.min(pts @ u)) - float(np.max(aggregate.radii, initial=0.0))
    bounds = (aggregate.params or {}).get("shape", {}).get("bounds")
    if bounds is not None:
        lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        corners = np.array([[(lo, hi)[(i >> k) & 1][k] for k in range(3)] for i in range(8)])
        h = min(h, float(np.min(corners @ u)))
    return h


def look_camera(
    aggregate: Aggregate,
    settings,
    *,
    width: int = 800,
    height: int = 600,
    up="y",
    origin=None,
    target=None,
    also=None,
) -> Camera:
    """The camera of a look: framing what is drawn from the look's view, or where told.

    The aggregate and the ghost (when drawn) fit in the frame with the look's margin; the
    frame's centre is moved onto the aggregate where the middle of its box is empty (a
    ring, a cup seen from the side); the zoom then moves the camera closer along the line
    of sight (macro).

    Parameters
    ----------
    aggregate : Aggregate
    settings : Look
    width, height : int
        Image size in pixels.
    up : str or (3,) float
        The world axis shown upwards.
    origin, target : (3,) float, optional
        Camera position and the point it looks at; default: the look's framing (target:
        the centre of the aggregate's framing).
    also : (N, 3) float, optional
        More points to frame with the fibers: the ghost mesh's vertices, a turntable's
        turned copies of the fibers.

    Returns
    -------
    Camera
    """
    check_image_size(width, height)
    pts = np.asarray(aggregate.points, float)
    view = settings.view
    if isinstance(view, str) and view == "auto":
        view = _auto_view(pts, settings, up, width, height)
    drawn = _trimmed(pts, view, up, FIT_KEEP[settings.fit])
    if also is not None:
        drawn = np.concatenate([drawn, _trimmed(also, view, up, FIT_KEEP[settings.fit])])
    base = framing_camera(
        drawn,
        view=view,
        up=up,
        width=width,
        height=height,
        fov=settings.fov,
        margin=settings.framing_margin,
    )
    if target is None:
        half = base.height / (2.0 * base.pixels_per_unit_at_target)
        tgt = np.asarray(base.target, float) + settings.lift * half * np.asarray(base.up, float)
        tgt = tgt + _onto_aggregate(pts, replace(base, target=tuple(tgt)))
    else:
        tgt = np.asarray(target, float)
    if origin is None:
        back = np.subtract(base.origin, base.target)
        eye = tgt + back / settings.zoom
    else:
        eye = np.asarray(origin, float)
    for what, v in (("camera target", tgt), ("camera position", eye)):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise FiberfillError(f"{what} is {v.tolist()!r}; give three finite numbers")
        # Beyond it, the framing's offset is lost to rounding (position == target).
        if not np.abs(v).max() <= MAX_COORDINATE:
            raise FiberfillError(
                f"{what} is {v.tolist()!r}; give coordinates of at most {MAX_COORDINATE:g}"
            )
    d = tgt - eye
    if not np.linalg.norm(d) > 1e-9:
        raise FiberfillError("camera position and target are the same point; move one")
    up_v = _up_vector(up)
    if abs(float(np.dot(up_v, d))) > 0.99 * np.linalg.norm(d):
        up_v = np.asarray(base.up, float)
        if abs(float(np.dot(up_v, d))) > 0.99 * np.linalg.norm(d):
            up_v = np.roll(up_v, 1)
    return Camera(
        origin=tuple(float(x) for x in eye),
        target=tuple(float(x) for x in tgt),
        up=tuple(float(x) for x in up_v),
        fov=settings.fov,
        width=int(width),
        height=int(height),
    )


def turned(v, axis, angle: float) -> np.ndarray:
    """``v (..., 3)`` turned by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    v, u = np.asarray(v, float), np.asarray(axis, float)
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(u, v) * s + np.multiply.outer(v @ u, u) * (1 - c)


def _auto_view(points: np.ndarray, settings, up, width: int, height: int) -> np.ndarray:
    """The look's direction turned by the multiple of 45 degrees about ``up`` that covers
    the most cells of a 64 x 48 map of the framed, projected points (``Look.view``)."""
    pts = points[:: max(1, len(points) // 5000)]
    own = np.asarray(LOOK_VIEWS[settings.name], float)
    u = _up_vector(up)
    if not np.allclose(u, (0.0, 1.0, 0.0)):  # the look's direction is y-up: carry it over
        side = np.cross(u, np.roll(u, 1))
        side /= np.linalg.norm(side)
        own = own[0] * side + own[1] * u + own[2] * np.cross(side, u)
    best, best_cover, own_cover = own, -1.0, 0.0
    for k in range(8):
        d = turned(own, u, k * math.pi / 4)
        cam = framing_camera(pts, view=d, up=up, width=width, height=height,
                             fov=settings.fov, margin=settings.framing_margin)  # fmt: skip
        uv, depth = cam.project(pts)
        ok = depth > 0
        col = np.clip((uv[ok, 0] / width * 64).astype(int), 0, 63)
        row = np.clip((uv[ok, 1] / height * 48).astype(int), 0, 47)
        cover = len(np.unique(row * 64 + col)) / (64 * 48)
        if k == 0:
            own_cover = cover
        if cover > best_cover:
            best, best_cover = d, cover
    return best if best_cover > 1.15 * own_cover else own


def _trimmed(points: np.ndarray, view, up, keep: float) -> np.ndarray:
    """The points inside the central ``keep`` of their spread across and up the image
    seen from ``view`` (all of them for ``keep = 1``)."""
    if keep >= 1.0 or len(points) < 100:
        return points
    right, cam_up, _ = framing_camera(points[:: max(1, len(points) // 2000)], view=view,
                                      up=up).basis()  # fmt: skip
    tail = 50.0 * (1.0 - keep)
    inside = np.ones(len(points), bool)
    for axis in (right, cam_up):
        x = points @ axis
        lo, hi = np.percentile(x, (tail, 100.0 - tail))
        inside &= (x >= lo) & (x <= hi)
    return points[inside]


def _onto_aggregate(points: np.ndarray, camera: Camera) -> np.ndarray:
    """The world shift, in the image plane at the target, that puts the frame's centre on
    the fibers: zero where the centre's cell of a coarse 32 x 24 map of the projected
    vertices holds some, else towards the nearest cell that does."""
    uv, depth = camera.project(points[:: max(1, len(points) // 50_000)])
    ok = depth > 0
    if not ok.any():
        return np.zeros(3)
    nx, ny = 32, 24
    col = np.clip((uv[ok, 0] / camera.width * nx).astype(int), 0, nx - 1)
    row = np.clip((uv[ok, 1] / camera.height * ny).astype(int), 0, ny - 1)
    occupied = np.zeros((ny, nx), int)
    np.add.at(occupied, (row, col), 1)
    full = occupied >= max(2, int(0.2 * np.median(occupied[occupied > 0])))
    cy, cx = (ny - 1) / 2.0, (nx - 1) / 2.0
    near = full[int(cy) : int(cy) + 2, int(cx) : int(cx) + 2]
    if near.any():
        return np.zeros(3)
    rows, cols = np.nonzero(full)
    k = int(np.argmin((rows - cy) ** 2 + (cols - cx) ** 2))
    dx = (cols[k] - cx) / nx * camera.width / camera.pixels_per_unit_at_target
    dy = (rows[k] - cy) / ny * camera.height / camera.pixels_per_unit_at_target
    right, up, _ = camera.basis()
    return dx * right - dy * up


def focus_distance(aggregate: Aggregate, camera: Camera) -> float:
    """Distance to the fibers nearest the camera around the image centre.

    The 10th percentile of the depth of the vertices that project into the central fifth
    of the image; the target's distance where none does.
    """
    uv, depth = camera.project(aggregate.points)
    cx, cy = 0.5 * camera.width, 0.5 * camera.height
    r = 0.1 * min(camera.width, camera.height)
    near = (np.abs(uv[:, 0] - cx) < 2 * r) & (np.abs(uv[:, 1] - cy) < r) & (depth > 0)
    if near.sum() < 8:
        return float(np.linalg.norm(np.subtract(camera.target, camera.origin)))
    return float(np.percentile(depth[near], 10))
