"""Writers and readers of aggregates, one module per format, chosen by suffix.

``WRITERS`` maps a lower-case suffix to ``write(aggregate, path, **options)``. Every
writer writes to a temporary file beside the target and renames it when done
(``_util.atomic_path``), so a failed write leaves nothing behind. io never imports the
pipeline: it reads an Aggregate and nothing else.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from .._util import FiberfillError
from ..aggregate import Aggregate
from . import mitsuba, npz, obj

__all__ = ["WRITERS", "READERS", "write", "read", "suffix_of"]

Writer = Callable[..., None]

WRITERS: dict[str, Writer] = {
    ".npz": npz.write,
    ".obj": obj.write,
    ".xml": mitsuba.write,
}

READERS: dict[str, Callable[[Path], Aggregate]] = {
    ".npz": npz.read,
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
    writer(aggregate, path, **options)
    return path


def read(path: str | os.PathLike) -> Aggregate:
    """Read an aggregate saved by fiberfill (``.npz``)."""
    path = Path(path)
    reader = READERS.get(suffix_of(path))
    if reader is None:
        raise FiberfillError(
            f"cannot read {str(path)!r}: fiberfill reads {', '.join(sorted(READERS))} aggregates"
        )
    if not path.is_file():
        raise FiberfillError(f"aggregate file {str(path)!r} does not exist")
    return reader(path)
