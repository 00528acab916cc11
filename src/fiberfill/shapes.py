"""Shapes to fill: built-in analytic shapes and triangle meshes (paper §3.2).

Every shape answers ``sdf(points)``: the signed distance, negative inside, positive
outside (the paper's ``d(x)`` is ``-sdf(x)``), and ``bounds``: its axis-aligned box.
Analytic shapes are exact references for the grid in ``sdf.py``; a mesh's exact signed
distance takes the unsigned distance to its triangles and the sign from the generalised
winding number, which stays right on meshes with holes (the scanned bunny's base).
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._util import MAX_COORDINATE, FiberfillError, check_finite

log = logging.getLogger(__name__)

__all__ = [
    "Shape",
    "Sphere",
    "Ellipsoid",
    "Box",
    "Torus",
    "Capsule",
    "Blob",
    "Mesh",
    "PointCloud",
    "BUILTINS",
    "builtin",
    "load_mesh",
    "load_point_cloud",
    "shape_from_spec",
    "shape_from_description",
]

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")


class Shape:
    """A solid to fill. Subclasses give ``sdf`` and ``bounds``."""

    name: str = "shape"
    #: Whether ``sdf`` costs a few arithmetic operations a point (the fast measures then
    #: read it for every vertex; else they read the grid).
    cheap_sdf = True

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points (N, 3)``: ``(N,)``, negative inside."""
        raise NotImplementedError

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``, each ``(3,)``: the axis-aligned bounding box."""
        raise NotImplementedError

    @property
    def exact_volume(self) -> float | None:
        """The volume in closed form, or None where only a grid estimate exists."""
        return None

    def describe(self) -> dict:
        """What rebuilds the shape (``shape_from_description``), JSON-ready: its ``name``,
        its class as ``type``, and every parameter of an analytic shape (the dataclass
        fields). A shape of another class is described but not rebuilt."""
        out = {"name": self.name, "type": type(self).__name__}
        for f in dataclasses.fields(self) if dataclasses.is_dataclass(self) else ():
            if f.name != "name":
                out[f.name] = _plain(getattr(self, f.name))
        return out

    def digest(self) -> str:
        """SHA-256 of the shape's class and parameters: the grid cache key's part."""
        h = hashlib.sha256(type(self).__name__.encode())
        for f in dataclasses.fields(self) if dataclasses.is_dataclass(self) else ():
            value = getattr(self, f.name)
            h.update(f.name.encode())
            if isinstance(value, np.ndarray):
                h.update(np.ascontiguousarray(value, np.float64).tobytes())
            else:
                h.update(repr(value).encode())
        return h.hexdigest()


def _plain(value):
    """``value`` as JSON-ready lists and Python numbers (numpy arrays and tuples to lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _norm(v):
    return np.sqrt(np.einsum("...i,...i->...", v, v))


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


#: Points a libigl query takes at a time. libigl's bindings hold the GIL while they work, so
#: a caller's other threads (Blender's UI, the studio's server) wait for a whole call; in
#: chunks of this many points each wait is a few milliseconds. Each point's answer is its
#: own, so the chunking changes no result.
IGL_CHUNK = 4096

#: The size of every built-in shape: the largest side of its box, in shape units.
BUILTIN_SIZE = 50.0


def _spot() -> Mesh:
    """Keenan Crane's Spot (public domain; ``data/README.md``), scaled to 50 units: a real
    closed mesh that ships with the package."""
    from importlib.resources import as_file, files

    with as_file(files("fiberfill") / "data" / "spot.obj") as path:
        mesh = load_mesh(path, scale_to=BUILTIN_SIZE)
    # The built-in is this 50-unit mesh: no file of the user's, no scale of its own.
    mesh.name, mesh.source, mesh.builtin = "spot", None, "spot"
    mesh.source_sha256, mesh.scales = None, ()
    return mesh


BUILTINS: dict[str, Callable[[], Shape]] = {
    "blob": Blob,
    "sphere": Sphere,
    "ellipsoid": Ellipsoid,
    "box": Box,
    "torus": Torus,
    "capsule": Capsule,
    "spot": _spot,
}


def builtin(name: str) -> Shape:
    """The built-in shape called ``name``, about 50 units across (``BUILTINS``)."""
    try:
        make = BUILTINS[name.lower()]
    except KeyError:
        raise FiberfillError(
            f"unknown built-in shape {name!r}; known: {', '.join(BUILTINS)}"
        ) from None
    return make()


#: The sizes fiberfill works with: a shape's largest side, in units (a mesh or --scale-to).
#: Outside it the grid's float32 distances, the volume (side**3) and the winding number's
#: squared distances lose their meaning or overflow, so it is refused before any kernel.
SIZE_RANGE = (1e-6, 1e9)


def check_extent(what: str, lo: np.ndarray, hi: np.ndarray) -> None:
    """Refuse a bounding box ``lo, hi (3,)`` outside ``SIZE_RANGE`` or ``MAX_COORDINATE``."""
    with np.errstate(over="ignore", invalid="ignore"):
        reach = float(np.max(np.abs(np.concatenate([lo, hi]))))
        side = float(np.max(hi - lo))
    if not reach <= MAX_COORDINATE:
        raise FiberfillError(
            f"{what} has coordinates up to {reach:.3g}; fiberfill accepts coordinates up "
            f"to {MAX_COORDINATE:g}: rescale or recentre it in the file"
        )
    if not SIZE_RANGE[0] <= side <= SIZE_RANGE[1]:
        raise FiberfillError(
            f"{what} is {side:.3g} units across; fiberfill works with shapes "
            f"{SIZE_RANGE[0]:g} to {SIZE_RANGE[1]:g} units across: give --scale-to S"
        )


def _scaled_about_centre(points, bounds, size):
    """``points (N, 3)`` scaled about the centre of ``bounds`` so the largest side is ``size``."""
    if not (isinstance(size, int | float) and math.isfinite(size) and size > 0):
        raise FiberfillError(f"--scale-to is {size!r}; it must be a number > 0")
    if not SIZE_RANGE[0] <= size <= SIZE_RANGE[1]:
        raise FiberfillError(
            f"--scale-to is {size:g}; it must be between {SIZE_RANGE[0]:g} and {SIZE_RANGE[1]:g}"
        )
    lo, hi = bounds
    centre = 0.5 * (lo + hi)
    return centre + (points - centre) * (size / float((hi - lo).max()))


class Mesh(Shape):
    """A triangle mesh as a solid.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    name : str
    source : path-like, optional
        The file it came from (shown, and read again by ``shape_from_description`` where
        ``load_mesh`` read it whole: then ``source_sha256`` is set).

    Attributes
    ----------
    builtin : str or None
        The ``BUILTINS`` name of a shipped mesh.
    source_sha256 : str or None
        SHA-256 of the bytes of ``source`` that ``load_mesh`` parsed.
    scales : tuple of float
        The sizes ``scaled_to`` was given since, in order.
    """

    cheap_sdf = False

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, name: str = "mesh", source=None):
        vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise FiberfillError(f"mesh vertices have shape {vertices.shape}; need (V, 3)")
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise FiberfillError(
                f"mesh {name!r} has faces of shape {faces.shape}; need at least one triangle"
            )
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise FiberfillError(f"mesh {name!r} has face indices outside [0, {len(vertices)})")
        check_finite(f"mesh {name!r} vertex coordinates", vertices)
        # Drop unreferenced vertices: they must not stretch the bounding box.
        used, faces = np.unique(faces, return_inverse=True)
        if len(used) < 4:
            raise FiberfillError(
                f"mesh {name!r} has {len(used)} vertices in its triangles; a closed solid "
                "needs at least 4"
            )
        self.vertices = vertices[used]
        self.faces = faces.reshape(-1, 3).astype(np.int64)
        self.name = name
        self.source = source
        self.builtin = None  # the BUILTINS name of a shipped mesh
        self.source_sha256 = None
        self.scales: tuple[float, ...] = ()
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        if np.any(hi - lo <= 0):
            raise FiberfillError(
                f"mesh {name!r} is flat (bounding box {lo.tolist()} to {hi.tolist()}); "
                "it has no inside to fill"
            )
        check_extent(f"mesh {name!r}", lo, hi)
        self._bounds = (lo, hi)

    @property
    def bounds(self):
        return self._bounds

    def sdf(self, points: np.ndarray, chunk: int = IGL_CHUNK) -> np.ndarray:
        """Exact signed distance: distance to the triangles, sign from the winding number.

        Not ``igl.signed_distance(..., FAST_WINDING_NUMBER)``: that returns
        ``(1 - 2 w) * distance``, which is off the distance wherever the winding number ``w``
        is not exactly 0 or 1 (by up to 1.7 units near the scanned bunny's holes at size
        50; libigl issue #1060, PR #2348).
        """
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        tree, bvh = self._trees()
        out = np.empty(len(points))
        for s in range(0, len(points), chunk):
            p = points[s : s + chunk]
            d = np.sqrt(tree.squared_distance(self.vertices, self.faces, p)[0])
            w = bvh.winding_number(p)
            out[s : s + chunk] = np.where(w > 0.5, -d, d)
        return out

    def winding_number(self, points: np.ndarray) -> np.ndarray:
        """Generalised winding number of ``points (N, 3)``: about 1 inside, 0 outside
        (libigl's fast winding number, its hierarchy built once per mesh)."""
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        bvh = self._trees()[1]
        out = np.empty(len(points))
        for s in range(0, len(points), IGL_CHUNK):
            out[s : s + IGL_CHUNK] = bvh.winding_number(points[s : s + IGL_CHUNK])
        return out

    def __getstate__(self):
        # libigl's trees do not pickle (Dask ships shapes to workers); they are rebuilt.
        return {k: v for k, v in self.__dict__.items() if k != "_tree_cache"}

    def _trees(self):
        """libigl's distance tree and winding-number hierarchy, built once per mesh."""
        if getattr(self, "_tree_cache", None) is None:
            import igl

            tree = igl.AABB()
            tree.init(self.vertices, self.faces)
            bvh = igl.FastWindingNumberBVH()
            bvh.init(self.vertices, self.faces)
            self._tree_cache = (tree, bvh)
        return self._tree_cache

    def digest(self) -> str:
        """SHA-256 of the vertices (after any transform) and faces: the cache key's part."""
        h = hashlib.sha256(b"mesh")
        h.update(self.vertices.tobytes())
        h.update(self.faces.tobytes())
        return h.hexdigest()

    def scaled_to(self, size: float) -> Mesh:
        """A copy scaled about its bounding-box centre so that its largest side is ``size``."""
        vertices = _scaled_about_centre(self.vertices, self.bounds, size)
        out = Mesh(vertices, self.faces, self.name, self.source)
        out.builtin, out.source_sha256 = self.builtin, self.source_sha256
        out.scales = (*self.scales, float(size))
        return out

    def describe(self):
        """The mesh's origin (``builtin``, or ``source`` with ``source_sha256``), the
        ``scale_to`` sizes applied since, and ``digest``: what ``shape_from_description``
        needs to rebuild it exactly and to check that it did."""
        return {
            "name": self.name,
            "type": "Mesh",
            "builtin": self.builtin,
            "source": str(self.source) if self.source else None,
            "source_sha256": self.source_sha256,
            "scale_to": list(self.scales),
            "digest": self.digest(),
            "vertices": len(self.vertices),
            "faces": len(self.faces),
            "bounds": [self.bounds[0].tolist(), self.bounds[1].tolist()],
        }


class PointCloud(Shape):
    """Surface points with outward normals: the paper's own input (§3.2.1, "dense surface
    vertices and their normals"). Its signed distance is the paper's formula: the distance
    to the nearest point, negative when ``(x - p) . n_p < 0``.

    Parameters
    ----------
    points : (P, 3) float64
    normals : (P, 3) float64
        Outward normals; normalised here. Zero normals are rejected.
    name : str
    source : path-like, optional
        The file it came from (``source_sha256`` and ``scales`` as for :class:`Mesh`).
    """

    cheap_sdf = False

    def __init__(self, points: np.ndarray, normals: np.ndarray, name: str = "points", source=None):
        points = np.ascontiguousarray(points, dtype=np.float64)
        normals = np.ascontiguousarray(normals, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4:
            raise FiberfillError(
                f"point cloud {name!r} has points of shape {points.shape}; need (P, 3), P >= 4"
            )
        if normals.shape != points.shape:
            raise FiberfillError(
                f"point cloud {name!r} has normals of shape {normals.shape}; "
                f"need one per point, {points.shape}"
            )
        check_finite(f"point cloud {name!r} coordinates", points)
        check_finite(f"point cloud {name!r} normals", normals)
        with np.errstate(over="ignore"):
            length = np.linalg.norm(normals, axis=1)
        if not np.isfinite(length).all():
            raise FiberfillError(f"point cloud {name!r} has normals too long to normalise")
        if not (length > 0).all():
            raise FiberfillError(
                f"point cloud {name!r} has {int((length <= 0).sum())} zero normals; "
                "every point needs a nonzero normal"
            )
        self.points = points
        self.normals = normals / length[:, None]
        self.name = name
        self.source = source
        self.source_sha256 = None
        self.scales: tuple[float, ...] = ()
        lo, hi = points.min(axis=0), points.max(axis=0)
        if np.any(hi - lo <= 0):
            raise FiberfillError(
                f"point cloud {name!r} is flat (bounding box {lo.tolist()} to {hi.tolist()}); "
                "it has no inside to fill"
            )
        check_extent(f"point cloud {name!r}", lo, hi)
        self._bounds = (lo, hi)
        self._tree = None

    @property
    def bounds(self):
        return self._bounds

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """Index ``(N,)`` of the nearest surface point to each of ``points (N, 3)``."""
        from scipy.spatial import cKDTree

        if self._tree is None:
            self._tree = cKDTree(self.points)
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return self._tree.query(points, workers=-1)[1].astype(np.int64)

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """The paper's signed distance (nearest point and its normal) at ``points (N, 3)``."""
        from .kernels.sdf import nearest_vertex_sdf

        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        return nearest_vertex_sdf(points, self.points, self.normals, self.nearest(points))

    def digest(self) -> str:
        """SHA-256 of the points (after any transform) and normals."""
        h = hashlib.sha256(b"points")
        h.update(self.points.tobytes())
        h.update(self.normals.tobytes())
        return h.hexdigest()

    def scaled_to(self, size: float) -> PointCloud:
        """A copy scaled about its bounding-box centre so that its largest side is ``size``."""
        points = _scaled_about_centre(self.points, self.bounds, size)
        out = PointCloud(points, self.normals, self.name, self.source)
        out.source_sha256, out.scales = self.source_sha256, (*self.scales, float(size))
        return out

    def describe(self):
        """As :meth:`Mesh.describe`: ``source``, ``source_sha256``, ``scale_to``, ``digest``."""
        return {
            "name": self.name,
            "type": "PointCloud",
            "source": str(self.source) if self.source else None,
            "source_sha256": self.source_sha256,
            "scale_to": list(self.scales),
            "digest": self.digest(),
            "points": len(self.points),
            "bounds": [self.bounds[0].tolist(), self.bounds[1].tolist()],
        }


def _ply_normals(loaded) -> np.ndarray | None:
    """The ``nx ny nz`` vertex properties of a PLY trimesh loaded, or None."""
    raw = getattr(loaded, "metadata", {}).get("_ply_raw", {})
    data = raw.get("vertex", {}).get("data") if isinstance(raw, dict) else None
    names = ("nx", "ny", "nz")
    if isinstance(data, np.ndarray) and data.dtype.names:
        data = {k: data[k] for k in data.dtype.names}
    if isinstance(data, dict) and all(k in data for k in names):
        return np.column_stack([np.asarray(data[k], float).reshape(-1) for k in names])
    return None


def _check_path(path: Path) -> None:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FiberfillError(f"mesh file {str(path)!r} does not exist") from None
    except OSError as exc:
        raise FiberfillError(f"cannot read mesh file {str(path)!r}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FiberfillError(f"mesh file {str(path)!r} is a folder; name a mesh file in it")
    if not stat.S_ISREG(st.st_mode):
        raise FiberfillError(
            f"mesh file {str(path)!r} is not a regular file (a device, pipe or socket); "
            "fiberfill reads meshes from files"
        )
    if st.st_size == 0:
        raise FiberfillError(f"mesh file {str(path)!r} is empty")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise FiberfillError(
            f"mesh file {str(path)!r} has suffix {suffix!r}; supported: " + ", ".join(MESH_SUFFIXES)
        )


def _unreadable(what: str, path: Path, exc: Exception) -> FiberfillError:
    """One line for a file trimesh cannot parse, without its internals ("not enough values
    to unpack", "index 0 is out of bounds", a missing optional encoding detector)."""
    log.info("trimesh cannot read %s: %r", path, exc)
    fmt = path.suffix.lower().lstrip(".").upper()
    if isinstance(exc, ImportError):
        # trimesh guesses a text encoding (charset_normalizer) only for bytes that are
        # neither the binary form nor plain ASCII.
        why = "its bytes are neither the binary nor the text form of the format"
    elif isinstance(exc, MemoryError):
        why = "its header claims more data than fits in memory"
    else:
        why = "it is malformed or truncated (its header does not match its data)"
    return FiberfillError(f"cannot read {what} {str(path)!r}: not a valid {fmt} file: {why}")


def load_point_cloud(path: str | os.PathLike, *, scale_to: float | None = None) -> PointCloud:
    """Read a point cloud with normals (PLY with ``x y z nx ny nz`` vertices, no faces).

    Parameters
    ----------
    path : path-like
    scale_to : float, optional
        Rescale about the bounding-box centre so the largest side is this long.
    """
    path = Path(path)
    _check_path(path)
    data = _file_bytes(path)
    cloud = _read_point_cloud(path)
    cloud.source_sha256 = _sha256(data)
    return cloud.scaled_to(scale_to) if scale_to is not None else cloud


def _file_bytes(path: Path) -> bytes | None:
    """The file's bytes, or None where it cannot be read (the parser then says why)."""
    try:
        return path.read_bytes()
    except OSError:
        return None


def _sha256(data: bytes | None) -> str | None:
    return None if data is None else hashlib.sha256(data).hexdigest()


def _read_point_cloud(path: Path) -> PointCloud:
    """``load_point_cloud`` by trimesh, unscaled, with no digest."""
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types on a broken file
        raise _unreadable("point cloud", path, exc) from None
    normals = _ply_normals(loaded)
    points = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), float)
    if normals is None or len(normals) != len(points):
        raise FiberfillError(
            f"file {str(path)!r} has no triangles and no per-vertex normals; fiberfill needs "
            "a triangle mesh or a point cloud with normals (PLY with nx ny nz)"
        )
    return PointCloud(points, normals, name=path.stem, source=path)


#: Formats whose parsed arrays are cached by the file's bytes alone (a glTF may read other
#: files, so it is parsed every time).
CACHED_MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off")
#: Bumped when ``load_mesh`` turns trimesh's output into arrays differently (the cache key).
_MESH_READER = 1


def load_mesh(
    path: str | os.PathLike, *, scale_to: float | None = None, cache: bool = True
) -> Mesh | PointCloud:
    """Read a triangle mesh (OBJ, PLY, STL, OFF, GLB/glTF) as a solid.

    A PLY file with vertices and normals (``nx ny nz``) but no faces is read as a
    :class:`PointCloud`, whose signed distance is the paper's formula.

    Parameters
    ----------
    path : path-like
    scale_to : float, optional
        Rescale about the bounding-box centre so the largest side is this long.
    cache : bool
        Keep the parsed vertices and faces in the on-disk cache (``cache.store_mesh``),
        keyed by the file's bytes, and read them from there the next time: no trimesh
        import and no parsing, about a second for the bunny.

    The shape's ``source_sha256`` is the digest of the file's bytes and ``scales`` holds
    ``scale_to``: with them ``describe()`` rebuilds it (``shape_from_description``).
    """
    path = Path(path)
    _check_path(path)
    stamp = _stamp(path)
    data = _file_bytes(path)
    key = hit = None
    if cache and data is not None and path.suffix.lower() in CACHED_MESH_SUFFIXES:
        key, hit = _cached_mesh(path, data)
    if hit is not None:
        shape = Mesh(*hit, name=path.stem, source=path)
    else:
        shape = _parsed_mesh(path)
        if key is not None and isinstance(shape, Mesh) and _stamp(path) == stamp:
            # (Kept only if the file did not change between the hash and the parse.)
            from . import cache as _cache

            _cache.store_mesh(key, shape.vertices, shape.faces)
    shape.source_sha256 = _sha256(data)
    return shape.scaled_to(scale_to) if scale_to is not None else shape


def _stamp(path: Path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns, st.st_ino


def _cached_mesh(path: Path, data: bytes):
    """``(key, (vertices, faces) or None)`` of a mesh file's bytes ``data`` in the cache."""
    from importlib.metadata import PackageNotFoundError, version

    from . import cache as _cache

    try:
        reader = f"trimesh {version('trimesh')}, fiberfill reader {_MESH_READER}"
    except PackageNotFoundError:
        return None, None
    key = _cache.mesh_key(path, data, reader)
    return key, _cache.load_mesh(key)


def _parsed_mesh(path: Path) -> Mesh | PointCloud:
    """``load_mesh`` by trimesh, unscaled."""
    import trimesh

    # Geometry only: textures would need Pillow and say nothing about the solid.
    opts = (
        {"process": False, "skip_materials": True}
        if path.suffix.lower() == ".obj"
        else {"process": False}
    )
    try:
        loaded = trimesh.load(path, **opts)
        if isinstance(loaded, trimesh.PointCloud):
            return _read_point_cloud(path)
        if not isinstance(loaded, trimesh.Trimesh):
            loaded = trimesh.load(path, force="mesh", **opts)
    except FiberfillError:
        raise
    except Exception as exc:  # trimesh raises many types on a broken file
        raise _unreadable("mesh", path, exc) from None
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))))
    if faces.size == 0:
        if _ply_normals(loaded) is not None:
            return _read_point_cloud(path)
        raise FiberfillError(
            f"mesh file {str(path)!r} has no triangles; fiberfill needs a triangle mesh "
            "or a point cloud with normals (PLY with nx ny nz)"
        )
    return Mesh(np.asarray(loaded.vertices), faces, name=path.stem, source=path)


def shape_from_spec(
    spec: str | None, *, scale_to: float | None = None, cache: bool = True
) -> Shape:
    """``builtin:NAME``, a bare built-in name, or a mesh path; None is the blob. ``cache``
    as for :func:`load_mesh`."""
    if spec is None:
        return builtin("blob")
    if spec.startswith("builtin:"):
        shape = builtin(spec.split(":", 1)[1])
        if scale_to is not None:
            raise FiberfillError("--scale-to applies to meshes; built-in shapes have fixed sizes")
        return shape
    if spec.lower() in BUILTINS and not Path(spec).exists():
        return builtin(spec)
    return load_mesh(spec, scale_to=scale_to, cache=cache)


#: The analytic shapes by ``describe()["type"]``: rebuilt from their recorded fields.
_ANALYTIC = {c.__name__: c for c in (Sphere, Ellipsoid, Box, Torus, Capsule, Blob)}


def shape_from_description(desc: dict) -> Shape | None:
    """The shape an aggregate was filled in, rebuilt from ``Shape.describe()`` (saved in
    ``params["shape"]``): the one rebuild that stats, ``--with-shape``, ``--voxel-shape``
    and the render's ghost go through.

    An analytic shape comes back with its recorded parameters; a mesh or point cloud
    from its built-in name or its file (when the file's SHA-256 is the recorded one),
    scaled as recorded, and checked against the recorded geometry digest, so the shape
    returned is the one filled, to the bit. None when there is nothing to rebuild from:
    a mesh made in memory, a file no longer there, a class fiberfill does not know. A
    file that is there but changed or unreadable raises FiberfillError.

    Descriptions written before ``type`` was recorded are rebuilt as then: a built-in
    by name with the parameters it lists, a mesh file mapped onto the recorded bounds.
    """
    desc = desc if isinstance(desc, dict) else {}
    kind = desc.get("type")
    if kind is None:
        return _shape_from_old_description(desc)
    if kind in _ANALYTIC:
        return _analytic_from(_ANALYTIC[kind], desc)
    if kind in ("Mesh", "PointCloud"):
        return _surface_from(kind, desc)
    return None


def _analytic_from(cls, desc: dict) -> Shape:
    """``cls`` with the fields ``desc`` records (the others at their defaults)."""
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name not in desc:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = desc[f.name]
        if isinstance(default, np.ndarray):
            value = np.asarray(value, dtype=default.dtype)
        elif isinstance(default, tuple):
            value = tuple(value)
        kw[f.name] = value
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise FiberfillError(f"recorded {cls.__name__} parameters {desc!r}: {exc}") from None


def _surface_from(kind: str, desc: dict) -> Mesh | PointCloud | None:
    """A mesh or point cloud from its built-in or its file, scaled and checked."""
    what = "point cloud" if kind == "PointCloud" else "mesh"
    source = desc.get("source")
    if desc.get("builtin"):
        shape = builtin(str(desc["builtin"]))
    else:
        sha = desc.get("source_sha256")
        if not source or not sha or not Path(source).is_file():
            return None
        path = Path(source)
        if _sha256(_file_bytes(path)) != sha:
            raise FiberfillError(
                f"{what} file {source!r} has changed since the fill (its SHA-256 is not the "
                "recorded one); the shape filled is no longer there to read"
            )
        shape = load_point_cloud(path) if kind == "PointCloud" else load_mesh(path)
    for size in desc.get("scale_to") or ():
        shape = shape.scaled_to(float(size))
    if desc.get("digest") is not None and shape.digest() != desc["digest"]:
        raise FiberfillError(
            f"{what} {source or desc.get('builtin')!r} reads differently than when it was "
            "filled (its geometry digest differs: another trimesh or fiberfill version?)"
        )
    shape.name = desc.get("name", shape.name)
    return shape


def _shape_from_old_description(desc: dict) -> Shape | None:
    """A description without ``type`` (written by fiberfill before it recorded one)."""
    name = desc.get("builtin") or desc.get("name")
    source = desc.get("source")
    if desc.get("builtin"):
        return builtin(str(name))
    if not source and isinstance(name, str) and name.lower() in BUILTINS:
        make = BUILTINS[name.lower()]
        if make in _ANALYTIC.values():
            return _analytic_from(make, desc)
        return builtin(name)
    if not source or not Path(source).is_file():
        return None
    shape = load_mesh(source)
    bounds = desc.get("bounds")
    if bounds is None:
        return shape
    try:
        lo1, hi1 = (np.asarray(b, float).reshape(3) for b in bounds)
    except (TypeError, ValueError):
        raise FiberfillError(f"recorded shape bounds {bounds!r} are not two 3-vectors") from None
    check_finite("recorded shape bounds", np.stack([lo1, hi1]))
    lo0, hi0 = shape.bounds
    k = float((hi1 - lo1).max() / (hi0 - lo0).max())
    if isinstance(shape, PointCloud):
        moved = 0.5 * (lo1 + hi1) + (shape.points - 0.5 * (lo0 + hi0)) * k
        return PointCloud(moved, shape.normals, shape.name, shape.source)
    moved = 0.5 * (lo1 + hi1) + (shape.vertices - 0.5 * (lo0 + hi0)) * k
    return Mesh(moved, shape.faces, shape.name, shape.source)
