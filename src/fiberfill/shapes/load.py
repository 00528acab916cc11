"""Shapes from names and files: the built-ins, mesh and point-cloud files (with the
parsed-mesh cache), a command line's spec and a saved description."""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .._util import FiberfillError, check_finite, check_regular
from .analytic import Blob, Bowl, Box, Capsule, Ellipsoid, Sphere, Torus
from .base import MESH_SUFFIXES, Shape
from .surface import Mesh, PointCloud

log = logging.getLogger(__name__)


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
    "bowl": Bowl,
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
    if check_regular(path, "mesh file") == 0:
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
    elif fmt == "OBJ":  # a text format with no header
        why = "it is malformed or truncated (a face names a vertex it does not have?)"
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
            from .. import cache as _cache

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

    from .. import cache as _cache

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
_ANALYTIC = {c.__name__: c for c in (Sphere, Ellipsoid, Box, Torus, Capsule, Bowl, Blob)}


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
