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
from dataclasses import dataclass
from pathlib import Path

from .._util import FiberfillError, check_regular
from ..aggregate import Aggregate
from . import alembic, gltf, hair, mitsuba, npz, obj, pbrt, ply, usd, voxels

__all__ = [
    "Format",
    "RECORDS",
    "WRITERS",
    "READERS",
    "TUBE_SUFFIXES",
    "VOXEL_SUFFIXES",
    "FORMATS",
    "write",
    "read",
    "suffix_of",
    "format_of",
    "side_file_names",
]

Writer = Callable[..., None]


@dataclass(frozen=True)
class Format:
    """One file format: the one record its registry, help texts and the studio's export list
    are made from.

    Attributes
    ----------
    suffixes : tuple of str
        Lower-case, with the dot; the first names the format.
    what : str
        One line for help texts.
    write : callable
        ``write(aggregate, path, **options)``, atomic (``_util.atomic_path``).
    read : callable or None
        ``read(path) -> Aggregate`` where fiberfill reads the format back.
    side_files : tuple of str
        Files written beside ``NAME.suffix``, ``{stem}`` for NAME (Mitsuba's curves).
    options : tuple of str
        The export settings (``fiberfill.settings``) it takes beyond none: ``tubes``,
        ``units`` (metres per unit), ``usd`` (up axis, the shape prim), ``voxel``.
    """

    suffixes: tuple[str, ...]
    what: str
    write: Writer
    read: Callable[[Path], Aggregate] | None = None
    side_files: tuple[str, ...] = ()
    options: tuple[str, ...] = ()


RECORDS: tuple[Format, ...] = (
    Format((".npz",), "fiberfill's own aggregate (reloads exactly)", npz.write, npz.read),
    Format((".obj",), "Wavefront OBJ polylines (or --tubes mesh)", obj.write, options=("tubes",)),
    Format(
        (".ply",), "PLY vertex + edge elements (or --tubes mesh)", ply.write, options=("tubes",)
    ),  # fmt: skip
    Format(
        (".usda",), "USD text: one linear BasisCurves prim", usd.write, options=("usd", "units")
    ),  # fmt: skip
    Format(
        (".usdc",),
        "USD binary crate: one linear BasisCurves prim",
        usd.write,
        options=("usd", "units"),
    ),  # fmt: skip
    Format((".usd",), "USD (binary crate)", usd.write, options=("usd", "units")),
    Format((".hair",), "Cem Yuksel's binary HAIR format", hair.write, hair.read),
    Format((".pbrt",), "pbrt-v4 scene of Bezier curve shapes", pbrt.write),
    Format(
        (".glb",), "binary glTF 2.0 lines (or --tubes mesh)", gltf.write, options=("tubes", "units")
    ),  # fmt: skip
    Format(
        (".gltf",),
        "glTF 2.0 lines, buffer embedded (or --tubes mesh)",
        gltf.write,
        options=("tubes", "units"),
    ),  # fmt: skip
    Format(
        (".xml",),
        "Mitsuba 3 scene (+ NAME_curves.txt linear curves)",
        mitsuba.write,
        side_files=("{stem}_curves.txt",),
    ),  # fmt: skip
    Format(
        (".abc",),
        "Alembic: one linear ICurves with Unreal's groom attributes",
        alembic.write,
        alembic.read,
        options=("units",),
    ),  # fmt: skip
    Format(
        (".npy",),
        "voxel image, numpy [x, y, z] uint8 (+ NAME.json: voxel size, origin)",
        voxels.write_npy,
        side_files=("{stem}.json",),
        options=("voxel",),
    ),  # fmt: skip
    Format(
        (".tif", ".tiff"),
        "voxel image, 3D TIFF for porespy/PuMA/ImageJ (+ NAME.json)",
        voxels.write_tif,
        side_files=("{stem}.json",),
        options=("voxel",),
    ),  # fmt: skip
)

_BY_SUFFIX = {suffix: f for f in RECORDS for suffix in f.suffixes}

#: Suffix -> ``write(aggregate, path, **options)``.
WRITERS: dict[str, Writer] = {s: f.write for s, f in _BY_SUFFIX.items()}
#: Suffix -> ``read(path)``, for the formats fiberfill reads back.
READERS: dict[str, Callable[[Path], Aggregate]] = {
    s: f.read for s, f in _BY_SUFFIX.items() if f.read is not None
}
#: One line per suffix, for help texts and the studio's export list.
FORMATS: dict[str, str] = {
    s: f.what if s == f.suffixes[0] else f"as {f.suffixes[0]}" for s, f in _BY_SUFFIX.items()
}
#: Suffixes whose writers take ``tubes=True, sides=, caps=`` (a triangle mesh of cylinders).
TUBE_SUFFIXES = frozenset(s for s, f in _BY_SUFFIX.items() if "tubes" in f.options)
#: Suffixes whose writers take ``voxel_size=, shape=`` (a solid voxel image).
VOXEL_SUFFIXES = frozenset(s for s, f in _BY_SUFFIX.items() if "voxel" in f.options)


def format_of(path: str | os.PathLike) -> Format | None:
    """The record of the format ``path``'s suffix names (None for an unknown suffix)."""
    return _BY_SUFFIX.get(Path(path).suffix.lower())


def side_file_names(path: str | os.PathLike) -> list[Path]:
    """The files the format of ``path`` writes beside it in its plain form."""
    path = Path(path)
    record = _BY_SUFFIX.get(path.suffix.lower())
    if record is None:
        return []
    return [path.with_name(name.format(stem=path.stem)) for name in record.side_files]


def suffix_of(path: str | os.PathLike) -> str:
    return Path(path).suffix.lower()


def write(aggregate: Aggregate, path: str | os.PathLike, **options) -> Path:
    """Write ``aggregate`` to ``path`` in the format its suffix names.

    ``measured`` (an option of every format): called before ``aggregate.measures`` is read,
    by the writer itself where it takes it (the npz: after the fibers), else first."""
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
    measured = options.pop("measured", None)
    # A writer that takes **options checks them itself (Mitsuba: SceneOptions).
    open_ended = any(p.kind is p.VAR_KEYWORD for p in accepted.values())
    unknown = [] if open_ended else sorted(k for k in options if k not in accepted)
    if unknown:
        takes = sorted(k for k, p in accepted.items() if p.kind is p.KEYWORD_ONLY)
        raise FiberfillError(
            f"{suffix} output takes no option {', '.join(map(repr, unknown))}; "
            f"it takes: {', '.join(takes) or 'none'}"
        )
    if measured is not None and "measured" in accepted:
        options["measured"] = measured
    elif measured is not None:
        measured()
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
    check_regular(path, "aggregate file")  # a link to /dev/zero, a FIFO: not "missing"
    return reader(path)
