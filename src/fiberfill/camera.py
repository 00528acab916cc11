"""A pinhole camera that frames an aggregate, shared by the preview, the Mitsuba render
and the scenes written for Mitsuba and pbrt.

All use the same camera and the same projection, so a preview, a render and a pbrt scene
of one aggregate line up pixel for pixel, and the tests can check where fibers must appear.
It sits below both ``io`` and ``render``, so neither imports the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._util import FiberfillError

__all__ = ["Camera", "VIEWS", "view_direction", "framing_camera", "check_image_size"]

#: Named views: the direction from the target towards the camera, world y up.
VIEWS: dict[str, tuple[float, float, float]] = {
    "front": (0.0, 0.0, 1.0),
    "back": (0.0, 0.0, -1.0),
    "left": (-1.0, 0.0, 0.0),
    "right": (1.0, 0.0, 0.0),
    "top": (0.0, 1.0, 0.0),
    "bottom": (0.0, -1.0, 0.0),
    "iso": (1.0, 0.7, 1.0),
}

_UP = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Camera:
    """A perspective pinhole camera.

    Parameters
    ----------
    origin, target, up : (3,) tuple of float
        Eye position, the point looked at, and the world direction that is up in the image.
    fov : float
        Vertical field of view in degrees.
    width, height : int
        Image size in pixels.
    """

    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float
    width: int
    height: int

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(right, up, forward)``, each ``(3,)``, orthonormal, in world space."""
        forward = np.subtract(self.target, self.origin).astype(float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        return right, np.cross(right, forward), forward

    @property
    def pixels_per_unit_at_target(self) -> float:
        """Image pixels per world unit at the target's distance."""
        dist = float(np.linalg.norm(np.subtract(self.target, self.origin)))
        return self.height / (2.0 * dist * math.tan(math.radians(self.fov) / 2.0))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates and depth of world points.

        Parameters
        ----------
        points : (N, 3) float

        Returns
        -------
        uv : (N, 2) float64
            ``(column, row)`` in pixels, ``(0, 0)`` the top-left corner of the image.
        depth : (N,) float64
            Distance along the viewing direction; points behind the camera are ``<= 0``.
        """
        right, up, forward = self.basis()
        q = np.asarray(points, float).reshape(-1, 3) - np.asarray(self.origin, float)
        depth = q @ forward
        f = 0.5 * self.height / math.tan(math.radians(self.fov) / 2.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(depth > 0, f / depth, np.nan)
        uv = np.empty((len(q), 2))
        uv[:, 0] = 0.5 * self.width + (q @ right) * inv
        uv[:, 1] = 0.5 * self.height - (q @ up) * inv
        return uv, depth


def view_direction(view: str | tuple[float, float, float]) -> np.ndarray:
    """The unit direction from the target to the camera for a named or ``"x,y,z"`` view.

    Examples
    --------
    >>> view_direction("front").tolist()
    [0.0, 0.0, 1.0]
    """
    if isinstance(view, str):
        key = view.strip().lower()
        if key in VIEWS:
            d = np.array(VIEWS[key])
        else:
            try:
                d = np.array([float(t) for t in key.replace(" ", "").split(",")])
            except ValueError:
                d = np.zeros(0)
            if d.shape != (3,):
                raise FiberfillError(
                    f"view is {view!r}; use one of {', '.join(VIEWS)} or a direction 'x,y,z'"
                )
    else:
        d = np.asarray(view, float).ravel()
    n = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if not (math.isfinite(n) and n > 0):
        raise FiberfillError(f"view direction {view!r} must be a finite, non-zero 3-vector")
    return d / n


def framing_camera(
    points: np.ndarray,
    *,
    view: str | tuple[float, float, float] = "front",
    up: str | tuple[float, float, float] = "y",
    width: int = 800,
    height: int = 600,
    fov: float = 30.0,
    margin: float = 0.06,
) -> Camera:
    """The camera that looks at ``points`` from ``view`` and fits them in the image.

    Parameters
    ----------
    points : (N, 3) float
        What must be in view (fiber vertices, a ghost mesh's vertices).
    view : str or (3,) float
        A name from ``VIEWS`` or a direction from the object towards the camera.
    up : str or (3,) float
        ``"x"``, ``"y"`` (default), ``"z"`` or a vector: the world direction shown upwards.
        When the view is (nearly) along it, another axis is used.
    width, height : int
        Image size in pixels.
    fov : float
        Vertical field of view in degrees.
    margin : float
        Empty border on each side, as a fraction of the image's half-size.

    Returns
    -------
    Camera
    """
    check_image_size(width, height)
    if not 1.0 <= fov <= 150.0:
        raise FiberfillError(f"field of view is {fov} degrees; it must be in [1, 150]")
    pts = np.asarray(points, float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise FiberfillError("nothing to frame: the aggregate has no finite points")
    back = view_direction(view)
    if isinstance(up, str):
        if up.lower() not in _UP:
            raise FiberfillError(f"up axis is {up!r}; use x, y or z")
        up_v = np.array(_UP[up.lower()])
    else:
        up_v = np.asarray(up, float)
    if abs(float(np.dot(up_v, back))) > 0.99 * np.linalg.norm(up_v):
        # Looking along the up axis: show the next axis (z for y-up, y for z-up) upwards.
        up_v = np.roll(up_v, 1) * -np.sign(float(np.dot(up_v, back)))
    forward = -back
    right = np.cross(forward, up_v)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)

    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    x, y = (pts - c) @ right, (pts - c) @ cam_up
    c = c + right * 0.5 * (x.max() + x.min()) + cam_up * 0.5 * (y.max() + y.min())
    q = pts - c
    x, y, z = q @ right, q @ cam_up, q @ back
    tan_y = math.tan(math.radians(fov) / 2.0) * (1.0 - margin)
    tan_x = tan_y * width / height
    extent = max(float(np.linalg.norm(hi - lo)), 1e-9)
    # Every point must satisfy |x| <= (D - z) tan_x and |y| <= (D - z) tan_y.
    dist = float(np.max(z + np.maximum(np.abs(x) / tan_x, np.abs(y) / tan_y)))
    dist = max(dist, float(z.max()) + 1e-3 * extent)
    origin = c + back * dist
    return Camera(
        origin=tuple(float(v) for v in origin),
        target=tuple(float(v) for v in c),
        up=tuple(float(v) for v in cam_up),
        fov=float(fov),
        width=int(width),
        height=int(height),
    )


def check_image_size(width, height) -> None:
    """Raise unless ``width`` and ``height`` are whole numbers in [8, 8192]."""
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 8 <= v <= 8192:
            raise FiberfillError(
                f"image {name} is {v!r}; it must be a whole number of pixels in [8, 8192]"
            )
