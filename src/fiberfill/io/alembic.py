"""Alembic (``.abc``): one linear ``ICurves`` of all fibers, with Unreal's groom attributes.

The archive (Ogawa) holds ``/fibers``, an ``Xform`` whose scale is ``meters_per_unit`` (so
tools that read Alembic in metres, Blender and Houdini, see the fibers at their size), and
under it ``/fibers/curves``, an ``ICurves`` of type linear, non-periodic:

==========================  =========  ========  ===========================================
property                    type       scope     content
==========================  =========  ========  ===========================================
``P``, ``nVertices``        V3f, int32           points (float32) and ``Aggregate.counts``
``width``                   float      vertex    twice the fiber's radius (its diameter)
``groom_width``             float      vertex    the same diameters, for Unreal's importer
``groom_color``             C3f        uniform   the fiber's linear RGB (where it has one)
``groom_group_id``          int32      uniform   the fiber kind of a mixture (one Unreal
                                                 groom group per kind)
``groom_version_major``     int16      constant  1
``groom_version_minor``     int16      constant  5 (Unreal's "Alembic for Grooms" 1.5)
``fiberLength``             float      uniform   each fiber's length
``fiberKind``               int32      uniform   ``Aggregate.kinds`` (mixtures)
==========================  =========  ========  ===========================================

The ``groom_*`` entries and the fiberfill ones are arbitrary geometry parameters
(``.arbGeomParams``). ``groom_guide`` is not written: every fiber is a render strand and
none is a simulation guide, so Unreal makes its guides from the strands, as it does for
any groom without them. The parameters and measures are the curves' user properties
``fiberfillParams`` and ``fiberfillMeasures`` (JSON text), so ``read`` gives them back.

The arrays reach Alembic through imath's ``*ArrayFromBuffer`` in one call each. The
``alembic3d`` package (PyAlembic bindings: ``pip install alembic3d``) is imported only when
an Alembic file is written or read.
"""

from __future__ import annotations

import json
import logging

import numpy as np

from .._util import FiberfillError, atomic_path, json_text
from ..aggregate import Aggregate

__all__ = ["write", "read", "GROOM_VERSION"]

log = logging.getLogger(__name__)

#: Unreal's "Alembic for Grooms" schema version written (major, minor).
GROOM_VERSION = (1, 5)


def _alembic():
    try:
        import alembic3d
        import imath
    except ImportError:
        raise FiberfillError(
            "reading or writing Alembic needs the alembic3d package: pip install alembic3d"
        ) from None
    return alembic3d.Abc, alembic3d.AbcGeom, imath


def write(aggregate: Aggregate, path, *, meters_per_unit: float = 0.01) -> None:
    """Write ``aggregate`` as an Alembic archive with one linear ICurves.

    Parameters
    ----------
    aggregate : Aggregate
        ``points (V, 3)``, ``counts (F,)``, ``radii (F,)``, optional ``colors (F, 3)``
        and ``kinds (F,)``.
    path : path-like
        The ``.abc`` file.
    meters_per_unit : float
        Size of one shape unit in metres, written as the ``/fibers`` transform's scale
        (default 0.01: a 50-unit shape is 50 cm).

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("sphere"), 64, rng=1)
    >>> ff.write(agg, "fibers.abc", meters_per_unit=0.001)  # doctest: +SKIP
    """
    Abc, AbcGeom, imath = _alembic()
    if not (
        isinstance(meters_per_unit, int | float)
        and not isinstance(meters_per_unit, bool)
        and np.isfinite(meters_per_unit)
        and meters_per_unit > 0
    ):
        raise FiberfillError(f"meters_per_unit is {meters_per_unit!r}; it must be > 0")
    counts = aggregate.counts
    if len(counts) and counts.max() >= 2**31:
        raise FiberfillError("a fiber has more than 2^31 vertices; Alembic counts are 32-bit")
    pts = np.ascontiguousarray(aggregate.points, np.float32)
    widths = np.ascontiguousarray(np.repeat((2 * aggregate.radii).astype(np.float32), counts))
    vertex, uniform, constant = (
        AbcGeom.GeometryScope.kVertexScope,
        AbcGeom.GeometryScope.kUniformScope,
        AbcGeom.GeometryScope.kConstantScope,
    )

    with atomic_path(path) as tmp:
        archive = Abc.OArchive(str(tmp))
        xform = AbcGeom.OXform(archive.getTop(), "fibers")
        sample = AbcGeom.XformSample()
        s = float(meters_per_unit)
        sample.setScale(imath.V3d(s, s, s))
        xform.getSchema().set(sample)
        curves = AbcGeom.OCurves(xform, "curves")
        schema = curves.getSchema()
        width_sample = AbcGeom.OFloatGeomParamSample(imath.FloatArrayFromBuffer(widths), vertex)
        schema.set(
            AbcGeom.OCurvesSchemaSample(
                imath.V3fArrayFromBuffer(pts),
                imath.IntArrayFromBuffer(np.ascontiguousarray(counts, np.int32)),
                AbcGeom.CurveType.kLinear,
                AbcGeom.CurvePeriodicity.kNonPeriodic,
                width_sample,
                AbcGeom.OV2fGeomParamSample(),
                AbcGeom.ON3fGeomParamSample(),
                # No basis: polylines. Blender's importer reads the basis, not the type.
                AbcGeom.BasisType.kNoBasis,
            )
        )
        arb = schema.getArbGeomParams()
        params = [
            ("Int16", "groom_version_major", _shorts(imath, GROOM_VERSION[0]), constant),
            ("Int16", "groom_version_minor", _shorts(imath, GROOM_VERSION[1]), constant),
            ("Float", "groom_width", imath.FloatArrayFromBuffer(widths), vertex),
            ("Float", "fiberLength", _floats(imath, aggregate.lengths), uniform),
        ]
        if aggregate.colors is not None:
            colors = imath.V3fArrayFromBuffer(np.ascontiguousarray(aggregate.colors, np.float32))
            params.append(("C3f", "groom_color", imath.C3fArray(colors), uniform))
        if aggregate.kinds is not None:
            kinds = imath.IntArrayFromBuffer(np.ascontiguousarray(aggregate.kinds, np.int32))
            params += [("Int32", name, kinds, uniform) for name in ("groom_group_id", "fiberKind")]
        for kind, name, values, scope in params:
            _param(AbcGeom, arb, kind, name, values, scope)
        user = schema.getUserProperties()
        Abc.OStringProperty(user, "fiberfillParams").setValue(json_text(aggregate.params))
        Abc.OStringProperty(user, "fiberfillMeasures").setValue(json_text(aggregate.measures))
        # The archive is written when its last reference goes.
        del user, arb, schema, curves, xform, archive
    log.info("wrote %s: %d fibers", path, len(counts))


def _param(AbcGeom, arb, kind: str, name: str, values, scope) -> None:
    """Write one arbitrary geometry parameter ``name`` of imath array ``values``."""
    param = getattr(AbcGeom, f"O{kind}GeomParam")(arb, name, False, scope, 1)
    param.set(getattr(AbcGeom, f"O{kind}GeomParamSample")(values, scope))


def _floats(imath, values):
    return imath.FloatArrayFromBuffer(np.ascontiguousarray(values, np.float32))


def _shorts(imath, *values):
    out = imath.ShortArray(len(values))
    for i, v in enumerate(values):
        out[i] = int(v)
    return out


def _curves_objects(obj, AbcGeom, out):
    for i in range(obj.getNumChildren()):
        child = obj.getChild(i)
        if AbcGeom.ICurves.matches(child.getHeader()):
            out.append(AbcGeom.ICurves(child.getParent(), child.getName()))
        _curves_objects(child, AbcGeom, out)
    return out


def _per_curve(values: np.ndarray, scope: str, counts: np.ndarray, first: np.ndarray):
    """``(F, ...)`` values of a geometry parameter of scope vertex, uniform or constant."""
    if scope in ("kVertexScope", "kVaryingScope") and len(values) == counts.sum():
        return values[first]
    if scope == "kUniformScope" and len(values) == len(counts):
        return values
    if scope == "kConstantScope" and len(values) >= 1:
        return np.broadcast_to(values[:1], (len(counts),) + values.shape[1:])
    return None


def _geom_param(arb, name, AbcGeom, cls_name):
    if arb is None or not arb.valid() or arb.getPropertyHeader(name) is None:
        return None
    param = getattr(AbcGeom, cls_name)(arb, name)
    sample = param.getExpandedValue()
    return np.asarray(sample.getVals()), str(sample.getScope()).rsplit(".", 1)[-1]


def read(path) -> Aggregate:
    """Read the linear curves of an Alembic archive into one Aggregate.

    Every ``ICurves`` object is read (its first sample, in its own coordinates: parent
    transforms are not applied) and the curves are joined in archive order. Radii are half
    the ``width`` (or ``groom_width``) of each curve's first point; colours come from
    ``groom_color`` (per curve or per point); fiberfill's own parameters, measures, lengths
    and kinds come back where fiberfill wrote them.
    """
    Abc, AbcGeom, _ = _alembic()
    try:
        archive = Abc.IArchive(str(path))
    except Exception as exc:  # the bindings raise RuntimeError with Alembic's text
        raise FiberfillError(f"{str(path)!r} is not an Alembic archive: {exc}") from None
    objects = _curves_objects(archive.getTop(), AbcGeom, [])
    if not objects:
        raise FiberfillError(f"{str(path)!r} holds no curves (Alembic ICurves)")
    parts = {"points": [], "counts": [], "radii": [], "colors": [], "lengths": [], "kinds": []}
    params, measures = {}, {}
    for obj in objects:
        schema = obj.getSchema()
        sample = schema.getValue()
        points = np.asarray(sample.getPositions(), np.float64).reshape(-1, 3)
        counts = np.asarray(sample.getCurvesNumVertices(), np.int64)
        first = np.zeros(len(counts), np.int64)
        np.cumsum(counts[:-1], out=first[1:])
        arb = schema.getArbGeomParams()
        radii = None
        widths = schema.getWidthsParam()
        if widths.valid():
            w = widths.getExpandedValue()
            radii = _per_curve(
                np.asarray(w.getVals(), np.float64),
                str(w.getScope()).rsplit(".", 1)[-1],
                counts,
                first,
            )
        if radii is None:
            got = _geom_param(arb, "groom_width", AbcGeom, "IFloatGeomParam")
            radii = None if got is None else _per_curve(*got, counts, first)
        parts["radii"].append(np.zeros(len(counts)) if radii is None else radii / 2.0)
        # Read as V3f (the same float32 triples): imath's C3fArray has no buffer interface,
        # and going through it element by element takes seconds per 100,000 colours.
        got = _geom_param(arb, "groom_color", AbcGeom, "IV3fGeomParam")
        colors = None if got is None else _per_curve(got[0].reshape(-1, 3), got[1], counts, first)
        parts["colors"].append(colors)
        got = _geom_param(arb, "fiberLength", AbcGeom, "IFloatGeomParam")
        lengths = None if got is None else _per_curve(*got, counts, first)
        if lengths is None:
            seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            lengths = cum[first + counts - 1] - cum[first] if len(counts) else np.zeros(0)
        parts["lengths"].append(lengths)
        got = _geom_param(arb, "fiberKind", AbcGeom, "IInt32GeomParam")
        parts["kinds"].append(None if got is None else _per_curve(*got, counts, first))
        parts["points"].append(points)
        parts["counts"].append(counts)
        user = schema.getUserProperties()
        if user.valid() and len(objects) == 1:
            for key, target in (("fiberfillParams", params), ("fiberfillMeasures", measures)):
                if user.getPropertyHeader(key) is not None:
                    target.update(json.loads(Abc.IStringProperty(user, key).getValue()))
    n = [len(c) for c in parts["counts"]]
    colors = parts["colors"]
    if all(c is None for c in colors):
        colors = None
    else:
        colors = np.concatenate(
            [np.full((k, 3), 0.35) if c is None else c for c, k in zip(colors, n, strict=True)]
        )
    kinds = parts["kinds"]
    kinds = None if any(k is None for k in kinds) else np.concatenate(kinds)
    return Aggregate(
        points=np.concatenate(parts["points"]),
        counts=np.concatenate(parts["counts"]),
        radii=np.concatenate(parts["radii"]),
        lengths=np.concatenate(parts["lengths"]),
        colors=colors,
        kinds=kinds,
        params=params,
        measures=measures,
    )
