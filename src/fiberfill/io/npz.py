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

from .._util import (
    MAX_COORDINATE,
    MAX_RADIUS,
    FiberfillError,
    atomic_path,
    available_memory,
    json_text,
)
from ..aggregate import Aggregate

FORMAT_VERSION = 1


def write(aggregate: Aggregate, path, *, compress: bool = False, measured=None) -> None:
    """Write ``aggregate`` to ``path`` (``compress``: deflate every member).

    ``measured``: a callable run after the arrays are written and before the JSON members
    are: the fit measures may still be computed beside the writing of the vertices
    (the command line's ``fill``), and ``aggregate.measures`` is read only after it returns.
    """
    arrays = {
        "format_version": np.array(FORMAT_VERSION),
        "points": aggregate.points,
        "counts": aggregate.counts,
        "radii": aggregate.radii,
        "lengths": aggregate.lengths,
    }
    for key in ("colors", "kinds", "convergence"):
        value = getattr(aggregate, key)
        if value is not None:
            arrays[key] = value
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    # numpy's savez member by member, so that the JSON members can wait for the measures.
    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", method, allowZip64=True) as zf:
        for key, value in arrays.items():
            _member(zf, key, value)
        if measured is not None:
            measured()
        # Strict JSON: a NaN or infinity is stored as null, so every JSON reader loads it.
        _member(zf, "params", np.array(json_text(aggregate.params)))
        _member(zf, "measures", np.array(json_text(aggregate.measures)))


def _member(zf: zipfile.ZipFile, key: str, value) -> None:
    """One ``.npy`` member, as ``np.savez`` writes it."""
    with zf.open(key + ".npy", "w", force_zip64=True) as fh:
        np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=False)


#: Arrays of an aggregate: name -> (shape in terms of V and F, dtype kinds accepted).
_ARRAYS = {
    "points": (("V", 3), "fiu"),
    "counts": (("F",), "iu"),
    "radii": (("F",), "fiu"),
    "lengths": (("F",), "fiu"),
    "colors": (("F", 3), "fiu"),
    "kinds": (("F",), "iu"),
    "convergence": (("R",), "fiu"),
}
_REQUIRED = ("points", "counts", "radii", "lengths")
#: The largest JSON member (params, measures) and convergence record read.
MAX_JSON_BYTES = 64 << 20
MAX_CONVERGENCE = 1 << 20


def _not_ours(path, why: str) -> FiberfillError:
    return FiberfillError(f"{str(path)!r} is not a fiberfill aggregate: {why}")


def _header(zf: zipfile.ZipFile, info: zipfile.ZipInfo):
    """``(shape, dtype, header_bytes)`` of an .npy member, read without its data."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"npy version {version}")
        return shape, dtype, fh.tell()


def _check_layout(path, zf: zipfile.ZipFile) -> dict:
    """Every member's shape and dtype from its header and the zip directory, checked against
    the counts before any array is read (a crafted file cannot make the read large)."""
    members = {}
    for info in zf.infolist():
        name = info.filename
        if not name.endswith(".npy"):
            continue
        key = name[:-4]
        if key in members:
            raise _not_ours(path, f"member {name!r} appears twice")
        members[key] = info
    missing = [k for k in _REQUIRED if k not in members]
    if missing:
        raise _not_ours(path, f"no {', '.join(missing)} array")
    headers = {}
    for key, info in members.items():
        if key not in _ARRAYS and key not in ("format_version", "params", "measures"):
            continue
        try:
            shape, dtype, head = _header(zf, info)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, NotImplementedError) as exc:
            raise _not_ours(path, f"member {key!r} is not a numpy array ({exc})") from None
        if dtype.hasobject:
            raise _not_ours(path, f"member {key!r} holds Python objects; it is never unpickled")
        nbytes = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
        if info.file_size != head + nbytes:
            raise _not_ours(
                path,
                f"member {key!r} declares {info.file_size} bytes in the zip directory, but "
                f"its header says {head + nbytes}",
            )
        headers[key] = (shape, dtype, nbytes)
    for key in ("params", "measures"):
        if key in headers:
            shape, dtype, nbytes = headers[key]
            if shape != () or dtype.kind != "U" or nbytes > MAX_JSON_BYTES:
                raise _not_ours(path, f"{key} is not one JSON string of at most 64 MiB")
    if "format_version" in headers:
        shape, dtype, _ = headers["format_version"]
        if shape != () or dtype.kind not in "iu":
            raise _not_ours(path, f"format_version is a {dtype} array of shape {shape}")
    shape, dtype, _ = headers["counts"]
    if len(shape) != 1:
        raise _not_ours(path, f"counts has shape {shape}; it must be (F,)")
    F = shape[0]
    pshape = headers["points"][0]
    if len(pshape) != 2 or pshape[1] != 3 or pshape[0] < 2 * F:
        raise _not_ours(path, f"points has shape {pshape}; {F} fibers need (V >= {2 * F}, 3)")
    for key, (want, _) in _ARRAYS.items():
        if key in headers and key not in ("points", "convergence"):
            shape = headers[key][0]
            need = tuple(F if d == "F" else d for d in want)
            if shape != need:
                raise _not_ours(path, f"{key} has shape {shape}; {F} fibers need {need}")
    budget = available_memory()
    total = sum(nbytes for _, _, nbytes in headers.values())
    if budget is not None and total > budget // 2:
        raise FiberfillError(
            f"aggregate {str(path)!r} needs {total / 2**30:.3g} GiB to read, more than half "
            f"the {budget / 2**30:.3g} GiB of memory available"
        )
    return headers


def _check_arrays(path, arrays: dict) -> None:
    counts = arrays["counts"]
    F = len(counts)
    if F and counts.min() < 2:
        raise _not_ours(path, "a fiber has fewer than 2 vertices")
    dims = {"V": int(counts.sum()), "F": F, "R": None}
    for key, a in arrays.items():
        want, kinds = _ARRAYS[key]
        if a.dtype.kind not in kinds:
            raise _not_ours(path, f"{key} has dtype {a.dtype}")
        shape = tuple(dims.get(d, d) if isinstance(d, str) else d for d in want)
        if key == "convergence":
            if a.ndim != 1 or len(a) > MAX_CONVERGENCE:
                raise _not_ours(path, f"convergence has shape {a.shape}")
        elif a.shape != shape:
            raise _not_ours(path, f"{key} has shape {a.shape}; {F} fibers need {shape}")
    # Ranges from each array's min and max: two passes, no temporaries (a NaN makes both
    # NaN, an infinity shows in one), so a large aggregate reads nearly as fast as before.
    lo, hi = {}, {}
    for key, a in arrays.items():
        if a.size:
            lo[key], hi[key] = float(a.min()), float(a.max())
            if not (math.isfinite(lo[key]) and math.isfinite(hi[key])):
                raise _not_ours(path, f"{key} holds NaN or infinite values")
    for key in ("radii", "lengths", "kinds", "colors"):
        if lo.get(key, 0.0) < 0:
            raise _not_ours(path, f"{key} has negative values")
    if hi.get("radii", 0.0) > MAX_RADIUS:
        raise _not_ours(path, f"radii exceed {MAX_RADIUS:g}")
    if max(-lo.get("points", 0.0), hi.get("points", 0.0)) > MAX_COORDINATE:
        raise _not_ours(path, f"points have coordinates beyond {MAX_COORDINATE:g}")
    if hi.get("colors", 0.0) > 1:
        raise _not_ours(path, "colors are outside [0, 1]")


_MEASURE_TYPES = (int, float, str, bool, type(None))


def _is_measure(value, nested: bool = True) -> bool:
    """A measure is a JSON scalar, a list of numbers (``grid_shape``), or a list of flat
    measure tables (``parts``: the measures of each part of a ``--part-recipes`` fill)."""
    if isinstance(value, list):
        if nested and value and all(isinstance(v, dict) for v in value):
            return all(_is_measure(x, False) for v in value for x in v.values())
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    return isinstance(value, _MEASURE_TYPES)


def _json_member(path, data, key):
    if key not in data:
        return {}
    try:
        value = json.loads(str(data[key]))
    except (ValueError, RecursionError):
        raise _not_ours(path, f"{key} is not valid JSON") from None
    if not isinstance(value, dict):
        raise _not_ours(path, f"{key} is a JSON {type(value).__name__}, not an object")
    return value


def read(path) -> Aggregate:
    """Read an aggregate saved by :func:`write`, checked fully once, here.

    The zip directory and each array's header are checked against the fiber counts before
    any array is read (so a crafted file cannot make the read large); then the arrays'
    shapes, dtypes and values (finite points, radii and lengths >= 0, colours in [0, 1]),
    and ``params`` and ``measures`` (JSON objects; measures numbers or strings, or tables
    of them per part).
    Nothing is ever unpickled. Any failure is one :class:`FiberfillError`.
    """
    try:
        if not zipfile.is_zipfile(path):
            raise _not_ours(path, "it is not an .npz (zip) archive")
        with zipfile.ZipFile(path) as zf:
            _check_layout(path, zf)
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"]) if "format_version" in data else 0
            if version > FORMAT_VERSION:
                raise FiberfillError(
                    f"{str(path)!r} has format version {version}; this fiberfill reads up to "
                    f"{FORMAT_VERSION}: upgrade fiberfill"
                )
            arrays = {k: data[k] for k in _ARRAYS if k in data}
            _check_arrays(path, arrays)
            params = _json_member(path, data, "params")
            measures = _json_member(path, data, "measures")
        bad = sorted(k for k, v in measures.items() if not _is_measure(v))
        if bad:
            raise _not_ours(
                path, f"measures {', '.join(bad)} are not numbers, strings or lists of numbers"
            )
        shape = params.get("shape")
        if shape is not None and not isinstance(shape, dict):
            raise _not_ours(path, "params' shape is not an object")
        opt = {k: arrays[k] for k in ("colors", "kinds", "convergence") if k in arrays}
        return Aggregate(
            points=arrays["points"],
            counts=arrays["counts"],
            radii=arrays["radii"],
            lengths=arrays["lengths"],
            params=params,
            measures=measures,
            **opt,
        )
    except FiberfillError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise FiberfillError(f"cannot read aggregate {str(path)!r}: {exc}") from None


def read_measures(path) -> dict:
    """The measures of an aggregate saved by :func:`write`, without reading its arrays
    (a batch job's record: reading the whole file back cost a tenth of a small job).

    The zip directory and the members' headers are checked as :func:`read` checks them.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            _check_layout(path, zf)
        with np.load(path, allow_pickle=False) as data:
            measures = _json_member(path, data, "measures")
    except FiberfillError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise FiberfillError(f"cannot read aggregate {str(path)!r}: {exc}") from None
    bad = sorted(k for k, v in measures.items() if not _is_measure(v))
    if bad:
        raise _not_ours(path, f"measures {', '.join(bad)} are not numbers, strings or lists")
    return measures
