"""fiberfill's native format: a numpy ``.npz`` that reloads exactly.

Arrays: ``points (V, 3) float64``, ``counts (F,) int64``, ``radii (F,)``, ``lengths (F,)``,
optional ``colors (F, 3) float32``, ``kinds (F,) int32``, ``convergence (R,)``; and JSON
strings ``params`` and ``measures``. ``format_version`` is 1.
"""

from __future__ import annotations

import json
import math
import zipfile

import numpy as np

from .._util import FiberfillError, atomic_path
from ..aggregate import Aggregate

FORMAT_VERSION = 1


def _json(value) -> str:
    """Strict JSON: a NaN or infinity is stored as null, so every JSON reader can load it."""

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(value), allow_nan=False)


def write(aggregate: Aggregate, path, *, compress: bool = False) -> None:
    arrays = {
        "format_version": np.array(FORMAT_VERSION),
        "points": aggregate.points,
        "counts": aggregate.counts,
        "radii": aggregate.radii,
        "lengths": aggregate.lengths,
        "params": np.array(_json(aggregate.params)),
        "measures": np.array(_json(aggregate.measures)),
    }
    for key in ("colors", "kinds", "convergence"):
        value = getattr(aggregate, key)
        if value is not None:
            arrays[key] = value
    save = np.savez_compressed if compress else np.savez
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        save(fh, **arrays)


def read(path) -> Aggregate:
    try:
        with np.load(path, allow_pickle=False) as data:
            if "points" not in data or "counts" not in data:
                raise FiberfillError(f"{str(path)!r} is not a fiberfill aggregate (no points)")
            version = int(data["format_version"]) if "format_version" in data else 0
            if version > FORMAT_VERSION:
                raise FiberfillError(
                    f"{str(path)!r} has format version {version}; this fiberfill reads up to "
                    f"{FORMAT_VERSION}: upgrade fiberfill"
                )
            opt = {k: data[k] for k in ("colors", "kinds", "convergence") if k in data}
            return Aggregate(
                points=data["points"],
                counts=data["counts"],
                radii=data["radii"],
                lengths=data["lengths"],
                params=json.loads(str(data["params"])),
                measures=json.loads(str(data["measures"])),
                **opt,
            )
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        if isinstance(exc, FiberfillError):
            raise
        raise FiberfillError(f"cannot read aggregate {str(path)!r}: {exc}") from None
