"""Writers and readers of aggregates, one module per format, chosen by suffix.

``WRITERS`` maps a lower-case suffix to ``write(aggregate, path, **options)``. Every
writer writes to a temporary file beside the target and renames it when done
(``_util.atomic_path``), so a failed write leaves nothing behind. io never imports the
pipeline: it reads an Aggregate and nothing else.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Callable
from pathlib import Path

from .._util import FiberfillError
from ..aggregate import Aggregate
from . import alembic, gltf, hair, mitsuba, npz, obj, pbrt, ply, usd, voxels

__all__ = ["WRITERS", "READERS", "TUBE_SUFFIXES", "FORMATS", "write", "read", "suffix_of"]

Writer = Callable[..., None]

WRITERS: dict[str, Writer] = {
    ".npz": npz.write,
    ".obj": obj.write,
    ".xml": mitsuba.write,
    ".ply": ply.write,
    ".usda": usd.write,
    ".usdc": usd.write,
    ".usd": usd.write,
    ".hair": hair.write,
    ".pbrt": pbrt.write,
    ".glb": gltf.write,
    ".gltf": gltf.write,
    ".abc": alembic.write,
    ".npy": voxels.write_npy,
    ".tif": voxels.write_tif,
    ".tiff": voxels.write_tif,
}

#: Suffixes whose writers take ``tubes=True, sides=, caps=`` (a triangle mesh of cylinders).
TUBE_SUFFIXES = frozenset({".obj", ".ply", ".glb", ".gltf"})

#: One line per format, for help texts.
FORMATS: dict[str, str] = {
    ".npz": "fiberfill's own aggregate (reloads exactly)",
    ".obj": "Wavefront OBJ polylines (or --tubes mesh)",
    ".ply": "PLY vertex + edge elements (or --tubes mesh)",
    ".usda": "USD text: one linear BasisCurves prim",
    ".usdc": "USD binary crate: one linear BasisCurves prim",
    ".usd": "USD (binary crate)",
    ".hair": "Cem Yuksel's binary HAIR format",
    ".pbrt": "pbrt-v4 scene of Bezier curve shapes",
    ".glb": "binary glTF 2.0 lines (or --tubes mesh)",
    ".gltf": "glTF 2.0 lines, buffer embedded (or --tubes mesh)",
    ".xml": "Mitsuba 3 scene (+ NAME_curves.txt linear curves)",
    ".abc": "Alembic: one linear ICurves with Unreal's groom attributes",
    ".npy": "voxel image, numpy [x, y, z] uint8 (+ NAME.json: voxel size, origin)",
    ".tif": "voxel image, 3D TIFF for porespy/PuMA/ImageJ (+ NAME.json)",
    ".tiff": "voxel image, 3D TIFF (as .tif)",
}

#: Suffixes whose writers take ``voxel_size=, shape=`` (a solid voxel image).
VOXEL_SUFFIXES = frozenset({".npy", ".tif", ".tiff"})

READERS: dict[str, Callable[[Path], Aggregate]] = {
    ".npz": npz.read,
    ".hair": hair.read,
    ".abc": alembic.read,
}


def suffix_of(path: str | os.PathLike) -> str:
    return Path(path).suffix.lower()


def write(aggregate: Aggregate, path: str | os.PathLike, **options) -> Path:
    """Write ``aggregate`` to ``path`` in the format its suffix names."""
    path = Path(path)
    suffix = suffix_of(path)
    writer = WRITERS.get(suffix)
    if writer is None:
        raise FiberfillError(
            f"output {str(path)!r} has suffix {suffix or '(none)'!r}; "
            f"known formats: {', '.join(sorted(WRITERS))}"
        )
    if not (path.parent if str(path.parent) else Path(".")).is_dir():
        raise FiberfillError(f"output folder {str(path.parent)!r} does not exist; create it first")
    accepted = inspect.signature(writer).parameters
    # A writer that takes **options checks them itself (Mitsuba: SceneOptions).
    open_ended = any(p.kind is p.VAR_KEYWORD for p in accepted.values())
    unknown = [] if open_ended else sorted(k for k in options if k not in accepted)
    if unknown:
        takes = sorted(k for k, p in accepted.items() if p.kind is p.KEYWORD_ONLY)
        raise FiberfillError(
            f"{suffix} output takes no option {', '.join(map(repr, unknown))}; "
            f"it takes: {', '.join(takes) or 'none'}"
        )
    writer(aggregate, path, **options)
    return path


def read(path: str | os.PathLike) -> Aggregate:
    """Read an aggregate saved by fiberfill (``.npz``), a HAIR file or an Alembic archive."""
    path = Path(path)
    reader = READERS.get(suffix_of(path))
    if reader is None:
        raise FiberfillError(
            f"cannot read {str(path)!r}: fiberfill reads {', '.join(sorted(READERS))} aggregates"
        )
    if not path.is_file():
        raise FiberfillError(f"aggregate file {str(path)!r} does not exist")
    return reader(path)
