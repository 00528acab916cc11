"""Shapes from data: a triangle mesh (exact distance, winding-number sign) and an
oriented point cloud (the paper's own input, its nearest-vertex distance)."""

from __future__ import annotations

import atexit
import hashlib
import weakref

import numpy as np

from .. import _threads
from .._util import FiberfillError, check_finite
from .base import Shape, _scaled_about_centre, check_extent

#: Points a libigl query takes at a time. libigl's bindings hold the GIL while they work, so
#: a caller's other threads (Blender's UI, the studio's server) wait for a whole call; in
#: chunks of this many points each wait is a few milliseconds. Each point's answer is its
#: own, so the chunking changes no result.
IGL_CHUNK = 4096

#: Meshes holding libigl's trees. Trees still alive when the interpreter tears down igl's
#: module make nanobind print "leaked instances" lines (a studio stopped by Ctrl-C held
#: its meshes to the end): they are dropped at exit, before that teardown.
_WITH_TREES: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def release_trees() -> None:
    """Drop every mesh's libigl trees (rebuilt if a mesh is asked for a distance again)."""
    for mesh in list(_WITH_TREES):
        mesh._tree_cache = None
    _WITH_TREES.clear()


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
            _threads.poll()  # a superseded studio fill stops here (stop_when)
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
            _threads.poll()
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
            _WITH_TREES.add(self)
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
        from ..kernels.sdf import nearest_vertex_sdf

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
