"""The built-in analytic shapes: exact signed distances, the references of the grid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._util import FiberfillError
from .base import Shape, _norm


@dataclass(frozen=True)
class Sphere(Shape):
    radius: float = 25.0
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "sphere"

    def sdf(self, points):
        return _norm(np.asarray(points) - self.center) - self.radius

    @property
    def bounds(self):
        c = np.asarray(self.center, float)
        return c - self.radius, c + self.radius

    @property
    def exact_volume(self):
        return 4.0 / 3.0 * math.pi * self.radius**3


@dataclass(frozen=True)
class Ellipsoid(Shape):
    """Axis-aligned ellipsoid. Its distance is the standard first-order estimate
    ``k0 (k0 - 1) / k1`` (exact sign, exact on the surface, close to the true distance
    near it); use Sphere, Box, Torus or Capsule where an exact distance is needed."""

    radii: tuple[float, float, float] = (25.0, 18.0, 14.0)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "ellipsoid"

    def sdf(self, points):
        p = np.asarray(points) - self.center
        r = np.asarray(self.radii, float)
        k0 = _norm(p / r)
        k1 = _norm(p / (r * r))
        with np.errstate(invalid="ignore", divide="ignore"):
            d = k0 * (k0 - 1.0) / k1
        return np.where(k1 > 0, d, -float(r.min()))

    @property
    def bounds(self):
        c, r = np.asarray(self.center, float), np.asarray(self.radii, float)
        return c - r, c + r

    @property
    def exact_volume(self):
        a, b, c = self.radii
        return 4.0 / 3.0 * math.pi * a * b * c


@dataclass(frozen=True)
class Box(Shape):
    half: tuple[float, float, float] = (25.0, 18.0, 14.0)
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "box"

    def sdf(self, points):
        q = np.abs(np.asarray(points) - self.center) - np.asarray(self.half, float)
        outside = _norm(np.maximum(q, 0.0))
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside

    @property
    def bounds(self):
        c, h = np.asarray(self.center, float), np.asarray(self.half, float)
        return c - h, c + h

    @property
    def exact_volume(self):
        return 8.0 * float(np.prod(self.half))


@dataclass(frozen=True)
class Torus(Shape):
    """Torus about the z axis: ``major``, radius of the tube's centre circle; ``minor``, of
    the tube."""

    major: float = 18.0
    minor: float = 7.0
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "torus"

    def __post_init__(self):
        if not 0 < self.minor < self.major:
            raise FiberfillError(
                f"torus radii are major={self.major}, minor={self.minor}; need 0 < minor < major"
            )

    def sdf(self, points):
        p = np.asarray(points) - self.center
        q = np.sqrt(p[..., 0] ** 2 + p[..., 1] ** 2) - self.major
        return np.sqrt(q * q + p[..., 2] ** 2) - self.minor

    @property
    def bounds(self):
        c = np.asarray(self.center, float)
        e = np.array([self.major + self.minor] * 2 + [self.minor])
        return c - e, c + e

    @property
    def exact_volume(self):
        return 2.0 * math.pi**2 * self.major * self.minor**2


@dataclass(frozen=True)
class Capsule(Shape):
    a: tuple[float, float, float] = (-15.0, 0.0, 0.0)
    b: tuple[float, float, float] = (15.0, 0.0, 0.0)
    radius: float = 10.0
    name: str = "capsule"

    def sdf(self, points):
        p = np.asarray(points)
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        ba = b - a
        t = np.clip(((p - a) @ ba) / (ba @ ba), 0.0, 1.0)
        return _norm(p - a - t[..., None] * ba) - self.radius

    @property
    def bounds(self):
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        return np.minimum(a, b) - self.radius, np.maximum(a, b) + self.radius

    @property
    def exact_volume(self):
        h = float(np.linalg.norm(np.subtract(self.b, self.a)))
        return math.pi * self.radius**2 * (h + 4.0 / 3.0 * self.radius)


@dataclass(frozen=True)
class Bowl(Shape):
    """The closed inside of a bowl: a ball of ``radius`` about ``center`` below the plane
    ``y = rim`` (the rim at the centre's height: a hemisphere, open to +y, which is up).
    Its distance is exact: inside, to the nearer of the sphere and the plane; outside, to
    the spherical cap, the flat top or the rim's circle."""

    radius: float = 25.0
    center: tuple[float, float, float] = (0.0, 10.0, 0.0)
    rim: float = 10.0
    name: str = "bowl"

    def __post_init__(self):
        if not abs(self.rim - self.center[1]) < self.radius:
            raise FiberfillError(
                f"bowl rim at y = {self.rim:g} misses its sphere (centre y = "
                f"{self.center[1]:g}, radius {self.radius:g})"
            )

    def sdf(self, points):
        p = np.asarray(points, float) - self.center
        h = self.rim - self.center[1]  # the rim plane, relative to the centre
        r = _norm(p)
        ring = math.sqrt(self.radius**2 - h * h)  # the rim circle's radius
        flat = np.hypot(p[..., 0], p[..., 2])
        to_rim = np.hypot(flat - ring, p[..., 1] - h)
        sphere, plane = r - self.radius, p[..., 1] - h
        inside = np.maximum(sphere, plane)
        # Outside: the cap where the radial projection lies below the rim, the flat top
        # where the projection up or down onto the plane lies within the rim, else the rim.
        with np.errstate(invalid="ignore", divide="ignore"):
            cap_y = np.where(r > 0, p[..., 1] * self.radius / r, -self.radius)
        out = np.where((sphere > 0) & (cap_y <= h), sphere, to_rim)
        out = np.where((plane > 0) & (flat <= ring), np.maximum(plane, sphere), out)
        return np.where((sphere <= 0) & (plane <= 0), inside, out)

    @property
    def bounds(self):
        c = np.asarray(self.center, float)
        lo = c - self.radius
        hi = c + self.radius
        hi[1] = self.rim
        return lo, hi

    @property
    def exact_volume(self):
        h = self.rim - self.center[1] + self.radius  # the cap's depth
        return math.pi * h * h * (3 * self.radius - h) / 3.0


def _blob_spheres():
    # A fixed, hand-checked layout: a core and lumps around it, like a dust clump.
    centers = np.array(
        [
            [0.0, 0.0, 0.0],
            [11.0, 3.0, 2.0],
            [-10.0, 4.0, -3.0],
            [3.0, -9.0, 4.0],
            [-4.0, 8.0, 7.0],
            [6.0, 5.0, -8.0],
            [-7.0, -6.0, -6.0],
            [15.0, -4.0, -3.0],
        ]
    )
    radii = np.array([13.0, 9.0, 9.5, 8.0, 7.5, 7.0, 8.0, 6.0])
    return centers, radii


@dataclass(frozen=True)
class Blob(Shape):
    """A smooth union of spheres that looks like a dust clump (the default shape).

    Its sign is exact; its magnitude is the smooth minimum of the spheres' distances,
    which is within ``smoothness / 4`` of the true distance.
    """

    cheap_sdf = False  # a smooth minimum over 16 spheres

    centers: np.ndarray = field(default_factory=lambda: _blob_spheres()[0])
    radii: np.ndarray = field(default_factory=lambda: _blob_spheres()[1])
    smoothness: float = 4.0
    name: str = "blob"

    def sdf(self, points):
        p = np.asarray(points, float)
        d = _norm(p[..., None, :] - self.centers) - self.radii
        # Polynomial smooth minimum, folded over the spheres.
        k = self.smoothness
        out = d[..., 0]
        for i in range(1, d.shape[-1]):
            h = np.clip(0.5 + 0.5 * (d[..., i] - out) / k, 0.0, 1.0)
            out = d[..., i] * (1 - h) + out * h - k * h * (1 - h)
        return out

    @property
    def bounds(self):
        lo = (self.centers - self.radii[:, None]).min(axis=0)
        hi = (self.centers + self.radii[:, None]).max(axis=0)
        return lo, hi

    def describe(self):
        return super().describe() | {"spheres": len(self.radii)}
