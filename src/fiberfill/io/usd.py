"""USD (``.usda``, ``.usdc``, ``.usd``): one linear ``BasisCurves`` prim of all fibers.

The stage holds ``/Fibers`` (an ``Xform``, the default prim, kind ``component``) with
``/Fibers/Curves``, a ``UsdGeomBasisCurves`` of type ``linear``: ``curveVertexCounts``
from ``Aggregate.counts``, ``points`` as float32, per-vertex ``widths`` (twice the fiber's
radius), ``displayColor`` per fiber (``uniform``) where the aggregate has colours, and
each fiber's length as the ``uniform`` primvar ``fiberLength``. The stage's ``upAxis`` and
``metersPerUnit`` are set. The parameters and measures are stored in the ``/Fibers`` prim's
custom data, dictionary ``fiberfill``: ``paramsJson`` and ``measuresJson`` (JSON text,
lossless) and ``params`` and ``measures``, nested dictionaries of their scalar entries that
any USD viewer's metadata panel shows. Optionally the shape's triangle mesh is a second
prim, ``/Fibers/Shape``.

Arrays go to USD through ``Vt.*Array.FromNumpy`` in one call each, so a million fibers
take seconds. usd-core (``pip install usd-core``) is imported only when a USD file is
written.
"""

from __future__ import annotations

import logging
import math
import re
import shutil

import numpy as np

from .._util import FiberfillError, atomic_path, json_text
from ..aggregate import Aggregate

__all__ = ["write", "validate", "surface_mesh"]

log = logging.getLogger(__name__)


def _pxr():
    try:
        from pxr import Gf, Kind, Sdf, Usd, UsdGeom, Vt
    except ImportError:
        raise FiberfillError(
            "writing USD needs the usd-core package: pip install usd-core"
        ) from None
    return Gf, Kind, Sdf, Usd, UsdGeom, Vt


def _scalar_dict(d: dict) -> dict:
    """The entries of ``d`` that USD custom data can hold as they are (nested dicts kept)."""
    out = {}
    for key, value in d.items():
        key = str(key)
        if isinstance(value, bool):
            out[key] = value
        elif isinstance(value, int | np.integer):
            out[key] = int(value) if abs(int(value)) < 2**31 else float(value)
        elif isinstance(value, float | np.floating):
            if math.isfinite(value):
                out[key] = float(value)
        elif isinstance(value, str):
            out[key] = value
        elif isinstance(value, dict):
            sub = _scalar_dict(value)
            if sub:
                out[key] = sub
    return out


def surface_mesh(shape, *, resolution: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 3)`` vertices and ``(M, 3)`` triangles of ``shape``'s surface.

    A mesh shape (anything with ``vertices`` and ``faces``) or a ``(vertices, faces)`` pair
    is returned as it is; an analytic shape (anything with ``sdf(points)`` and ``bounds``)
    is meshed by marching cubes on a grid of ``resolution`` cells on its longest side.
    """
    if isinstance(shape, tuple | list) and len(shape) == 2:
        vertices, faces = shape
    elif hasattr(shape, "vertices") and hasattr(shape, "faces"):
        vertices, faces = shape.vertices, shape.faces
    elif hasattr(shape, "sdf") and hasattr(shape, "bounds"):
        import igl

        lo, hi = (np.asarray(b, np.float64) for b in shape.bounds)
        step = float((hi - lo).max()) / resolution
        lo, hi = lo - 2 * step, hi + 2 * step
        n = np.maximum(np.ceil((hi - lo) / step).astype(int) + 1, 2)
        axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
        z, y, x = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        grid = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
        values = np.asarray(shape.sdf(grid), np.float64)
        vertices, faces, _ = igl.marching_cubes(values, grid, int(n[0]), int(n[1]), int(n[2]), 0.0)
    else:
        raise FiberfillError(
            f"shape is a {type(shape).__name__}; the USD shape prim needs a fiberfill shape "
            "or a (vertices, faces) pair"
        )
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise FiberfillError(
            f"shape faces index vertices 0..{int(faces.max())} but the mesh has "
            f"{len(vertices)} vertices"
        )
    return vertices, faces


def write(
    aggregate: Aggregate,
    path,
    *,
    up_axis: str = "Y",
    meters_per_unit: float = 0.01,
    shape=None,
    width_scale: float = 2.0,
) -> None:
    """Write ``aggregate`` as a USD stage with one linear BasisCurves prim.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``.
    path : path-like
        ``.usda`` (text), ``.usdc`` or ``.usd`` (binary crate).
    up_axis : {"Y", "Z"}
        The stage's up axis (fiberfill's shapes keep the mesh's own axes).
    meters_per_unit : float
        Size of one shape unit in metres (default 0.01: a 50-unit shape is 50 cm).
    shape : Shape or (vertices (N, 3), faces (M, 3)), optional
        The filled shape, written as a second prim, ``/Fibers/Shape`` (a grey ``Mesh``
        with display opacity 0.3); analytic shapes are meshed first (``surface_mesh``).
    width_scale : float
        ``widths = width_scale * radius``; 2 makes USD's width the fiber's diameter.

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("sphere"), 64, rng=1)
    >>> ff.write(agg, "fibers.usdc")  # doctest: +SKIP
    """
    Gf, Kind, Sdf, Usd, UsdGeom, Vt = _pxr()
    up_axis = str(up_axis).upper()
    if up_axis not in ("Y", "Z"):
        raise FiberfillError(f"up_axis is {up_axis!r}; USD allows 'Y' or 'Z'")
    if not (isinstance(meters_per_unit, int | float) and meters_per_unit > 0):
        raise FiberfillError(f"meters_per_unit is {meters_per_unit!r}; it must be > 0")
    mesh = None if shape is None else surface_mesh(shape)

    pts = np.ascontiguousarray(aggregate.points, np.float32)
    counts = aggregate.counts
    if len(counts) and counts.max() >= 2**31:
        raise FiberfillError("a fiber has more than 2^31 vertices; USD counts are 32-bit")
    widths_f = (width_scale * aggregate.radii).astype(np.float32)
    widths = np.repeat(widths_f, counts)

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, float(meters_per_unit))
    root = UsdGeom.Xform.Define(stage, "/Fibers")
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)

    curves = UsdGeom.BasisCurves.Define(stage, "/Fibers/Curves")
    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
    curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
    curves.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
    curves.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    curves.CreateWidthsAttr(Vt.FloatArray.FromNumpy(widths))
    curves.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    if len(pts):
        pad = float(widths_f.max()) / 2 if len(widths_f) else 0.0
        lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
        curves.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())]))
    api = UsdGeom.PrimvarsAPI(curves.GetPrim())
    if aggregate.colors is not None:
        color = curves.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
        color.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(aggregate.colors, np.float32)))
    length = api.CreatePrimvar("fiberLength", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.uniform)
    length.Set(Vt.FloatArray.FromNumpy(aggregate.lengths.astype(np.float32)))
    if aggregate.kinds is not None:
        kind = api.CreatePrimvar("fiberKind", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform)
        kind.Set(Vt.IntArray.FromNumpy(aggregate.kinds.astype(np.int32)))

    if mesh is not None:
        _shape_prim(stage, mesh)

    # One customData dictionary, "fiberfill" (a ":" in a key would nest it).
    info = {
        "fibers": int(len(counts)),
        "paramsJson": json_text(aggregate.params),
        "measuresJson": json_text(aggregate.measures),
    }
    for key in ("params", "measures"):
        scalars = _scalar_dict(getattr(aggregate, key))
        if scalars:
            info[key] = scalars
    root.GetPrim().SetCustomDataByKey("fiberfill", info)
    stage.GetRootLayer().documentation = (
        f"fiberfill aggregate: {len(counts)} fibers, {len(pts)} vertices"
    )

    _export(stage, path)
    log.info("wrote %s: %d fibers", path, len(counts))


def _shape_prim(stage, mesh) -> None:
    """The shape as a see-through grey mesh prim, /Fibers/Shape."""
    Gf, _, _, _, UsdGeom, Vt = _pxr()
    vertices, faces = mesh
    prim = UsdGeom.Mesh.Define(stage, "/Fibers/Shape")
    prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(vertices.astype(np.float32)))
    prim.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    prim.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.astype(np.int32).ravel()))
    prim.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    # See-through grey, so the fibers inside stay visible in a viewport.
    prim.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([(0.6, 0.6, 0.6)]))
    prim.CreateDisplayOpacityPrimvar(UsdGeom.Tokens.constant).Set(Vt.FloatArray([0.3]))
    if len(vertices):
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        prim.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo.tolist()), Gf.Vec3f(*hi.tolist())]))


def _export(stage, path) -> None:
    """Save the stage to ``path`` atomically; a failure is one line that says why."""
    from pxr import Tf

    with atomic_path(path) as tmp:
        try:
            ok = stage.GetRootLayer().Export(str(tmp))
        except Tf.ErrorException as exc:
            # pxr's error is many lines of C++ context; the quoted part says what failed.
            said = re.search(r" : '([^']*)'", str(exc))
            log.info("USD export of %s failed: %s", path, exc)
            ok, why = False, said.group(1) if said else "an error"
        else:
            why = "the layer could not be saved"
        if not ok:
            free = shutil.disk_usage(tmp.parent).free
            hint = " (the disk is full)" if free < 1 << 20 else ""
            raise FiberfillError(
                f"cannot write {str(path)!r}: USD reports {why[:160]!r}{hint}; "
                "check the folder is writable and has space"
            )


def validate(path) -> list[str]:
    """Run every registered ``UsdValidation`` validator on the stage at ``path``.

    Returns
    -------
    list of str
        One message per error (an empty list when the stage is valid); warnings are
        logged. usd-core 26 ships
        no ``usdchecker``; this is its library equivalent.
    """
    _pxr()
    from pxr import Usd, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    stage = Usd.Stage.Open(str(path))
    messages = []
    for error in context.Validate(stage):
        if error.HasNoError():
            continue
        if error.GetType() == UsdValidation.ValidationErrorType.Error:
            messages.append(error.GetErrorAsString())
        else:
            log.warning("USD validation: %s", error.GetErrorAsString())
    return messages
