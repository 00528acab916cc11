"""Shapes to fill: built-in analytic shapes and triangle meshes (paper §3.2).

Every shape answers ``sdf(points)``: the signed distance, negative inside, positive
outside (the paper's ``d(x)`` is ``-sdf(x)``), and ``bounds``: its axis-aligned box.
Analytic shapes are exact references for the grid in ``sdf.py``; a mesh's exact signed
distance takes the unsigned distance to its triangles and the sign from the generalised
winding number, which stays right on meshes with holes (the scanned bunny's base).
"""

from .analytic import Blob, Bowl, Box, Capsule, Ellipsoid, Sphere, Torus
from .base import MESH_SUFFIXES, SIZE_RANGE, Shape, check_extent
from .load import (
    BUILTIN_SIZE,
    BUILTINS,
    CACHED_MESH_SUFFIXES,
    builtin,
    load_mesh,
    load_point_cloud,
    shape_from_description,
    shape_from_spec,
)
from .surface import IGL_CHUNK, Mesh, PointCloud

__all__ = [
    "MESH_SUFFIXES",
    "SIZE_RANGE",
    "IGL_CHUNK",
    "BUILTIN_SIZE",
    "CACHED_MESH_SUFFIXES",
    "check_extent",
    "Shape",
    "Sphere",
    "Ellipsoid",
    "Box",
    "Torus",
    "Bowl",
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
