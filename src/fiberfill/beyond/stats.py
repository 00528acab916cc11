"""Numbers that describe an aggregate as a fibrous material (beyond the paper).

``stats(agg)`` measures the orientation tensor of the segments, the crimp as it came out
(bend per joint and twist, each kind against its preset's ranges), the fiber lengths,
the contacts between fibers (coordination number), the local fill fraction on a coarse
grid, the depth of the fibers below the surface, and the porosity of the shape.

The parts that need the shape (fill fraction, depth, porosity) rebuild it from the
aggregate's parameters (``saved_shape``) unless it is given; where it cannot be found
they are None and ``shape_note`` says why.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from .._util import FiberfillError, as_rng
from ..aggregate import Aggregate, segment_pairs
from ..kernels import material as _mk
from ..shapes import Shape
from .flex import deformation
from .orientation import axes_stats
from .voxel import ShapeTest

__all__ = [
    "stats",
    "depth_profile",
    "saved_shape",
    "contact_pairs",
    "orientation_tensor",
    "joint_angles",
]

log = logging.getLogger(__name__)

#: Angles this close (degrees) to a range's ends count as inside it (float round-off).
ANGLE_TOL = 1e-3
#: Joints that bend less than this (degrees) have no bending plane, so no twist.
MIN_BEND_FOR_TWIST = 0.05


def saved_shape(agg: Aggregate) -> Shape:
    """The shape ``agg`` was filled in, rebuilt from ``agg.params["shape"]``
    (``shapes.shape_from_description``: an analytic shape with its recorded parameters,
    or the recorded built-in mesh or file, scaled as recorded and checked against the
    recorded digest). Raises FiberfillError when it cannot be rebuilt.
    """
    from ..shapes import shape_from_description

    desc = agg.params.get("shape") or {}
    try:
        shape = shape_from_description(desc)
    except (FiberfillError, OSError) as exc:
        raise FiberfillError(
            f"the aggregate's mesh {desc.get('source')!r} cannot be loaded again: {exc}"
        ) from None
    if shape is None:
        raise FiberfillError(
            f"the aggregate's shape {desc.get('name')!r} is neither a built-in shape nor a "
            "mesh file it can find again"
        )
    return shape


def orientation_tensor(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Second-order orientation tensor ``A = sum w t t^T / sum w`` of the segments.

    Parameters
    ----------
    points : (V, 3) float64
    segments : (S, 2) int
        Vertex index pairs.

    Returns
    -------
    (3, 3) float64
        Symmetric, trace 1; ``diag(1, 0, 0)`` for fibers all along x, ``I / 3`` for
        uniform random directions. Weights ``w`` are the segment lengths.
    """
    d = points[segments[:, 1]] - points[segments[:, 0]]
    w = np.linalg.norm(d, axis=1)
    ok = w > 0
    t = d[ok] / w[ok, None]
    return (t * w[ok, None]).T @ t / w[ok].sum()


def joint_angles(points: np.ndarray, counts: np.ndarray) -> dict:
    """The crimp as measured: bend per joint, twist per pair of joints, straightness.

    Parameters
    ----------
    points : (V, 3) float64
    counts : (F,) int64

    Returns
    -------
    dict of arrays
        ``bend (J,)`` degrees, the turn between consecutive segments (``|theta|``);
        ``bend_fiber (J,)`` its fiber; ``twist (K,)`` degrees in ``(-180, 180]``, the
        signed turn of the bending plane about the segment shared by two joints (``phi``;
        ``phi + 180`` where the two bends have opposite signs), only where both joints
        bend by at least ``MIN_BEND_FOR_TWIST``; ``twist_fiber (K,)``;
        ``straightness (F,)``, end-to-end distance over contour length.
    """
    counts = np.asarray(counts, np.int64)
    seg = segment_pairs(counts, np.int64)
    fib = np.repeat(np.arange(len(counts)), counts - 1)
    d = points[seg[:, 1]] - points[seg[:, 0]]
    seg_len = np.linalg.norm(d, axis=1)
    t = d / np.where(seg_len > 0, seg_len, 1.0)[:, None]
    same = fib[1:] == fib[:-1]  # joint between segment k and k + 1
    j = np.flatnonzero(same)
    cosang = np.clip(np.einsum("ij,ij->i", t[j], t[j + 1]), -1.0, 1.0)
    bend = np.degrees(np.arccos(cosang))
    b = np.cross(t[j], t[j + 1])
    bn = np.linalg.norm(b, axis=1)
    # Consecutive joints k, k + 1 of one fiber share segment k + 1.
    pair = np.flatnonzero((j[1:] == j[:-1] + 1) & (fib[j[1:]] == fib[j[:-1]]))
    flat = math.sin(math.radians(MIN_BEND_FOR_TWIST))
    pair = pair[(bn[pair] >= flat) & (bn[pair + 1] >= flat)]
    b0, b1 = b[pair] / bn[pair, None], b[pair + 1] / bn[pair + 1, None]
    axis = t[j[pair] + 1]
    twist = np.degrees(
        np.arctan2(np.einsum("ij,ij->i", np.cross(b0, b1), axis), np.einsum("ij,ij->i", b0, b1))
    )
    offsets = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    contour = np.bincount(fib, weights=seg_len, minlength=len(counts))
    e2e = np.linalg.norm(points[offsets[1:] - 1] - points[offsets[:-1]], axis=1)
    return {
        "bend": bend,
        "bend_fiber": fib[j],
        "twist": twist,
        "twist_fiber": fib[j[pair]],
        "straightness": e2e / np.where(contour > 0, contour, 1.0),
        "contour": contour,
    }


def _bend_range(theta_min, theta_max):
    """The range of ``|theta|`` that a bend drawn in ``[theta_min, theta_max]`` has."""
    a, b = abs(theta_min), abs(theta_max)
    if theta_min <= 0 <= theta_max:
        return 0.0, max(a, b)
    return min(a, b), max(a, b)


def _fold(values, lo, hi, period):
    """``values`` shifted by whole periods into the window of width ``period`` centred on
    ``[lo, hi]``."""
    c = 0.5 * (lo + hi)
    return c + np.mod(values - c + 0.5 * period, period) - 0.5 * period


def _summary(x) -> dict:
    x = np.asarray(x, float)
    if len(x) == 0:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {
        "n": int(len(x)),
        "mean": float(x.mean()),
        "std": float(x.std()),
        "min": float(x.min()),
        "max": float(x.max()),
    }


def _crimp_stats(agg: Aggregate, angles: dict) -> list[dict]:
    kinds = agg.params.get("kinds") or [{}]
    kind_of = agg.kinds if agg.kinds is not None else np.zeros(agg.n_fibers, np.int32)
    out = []
    for k, desc in enumerate(kinds):
        mine = kind_of == k
        if not mine.any():
            continue
        bend = angles["bend"][mine[angles["bend_fiber"]]]
        twist = angles["twist"][mine[angles["twist_fiber"]]]
        entry = {
            "kind": desc.get("name", f"kind {k}"),
            "fibers": int(mine.sum()),
            "bend_deg": _summary(bend),
            "twist_deg": _summary(twist),
            "straightness": _summary(angles["straightness"][mine]),
        }
        c = desc.get("crimp")
        if c:
            blo, bhi = _bend_range(c["theta_min"], c["theta_max"])
            # Where bends of both signs are drawn, a bend of the other sign reads as a
            # twist 180 degrees on: the twist is known modulo 180 only.
            period = 180.0 if c["theta_min"] < 0 < c["theta_max"] else 360.0
            folded = _fold(twist, c["phi_min"], c["phi_max"], period)
            entry.update(
                preset=c.get("name") or None,
                bend_range_deg=[blo, bhi],
                bend_in_range=float(np.mean((bend >= blo - ANGLE_TOL) & (bend <= bhi + ANGLE_TOL)))
                if len(bend)
                else None,
                twist_range_deg=[c["phi_min"], c["phi_max"]],
                twist_period_deg=period,
                twist_deg=_summary(folded),
                twist_in_range=float(
                    np.mean(
                        (folded >= c["phi_min"] - ANGLE_TOL) & (folded <= c["phi_max"] + ANGLE_TOL)
                    )
                )
                if len(folded)
                else None,
            )
        out.append(entry)
    return out


def _histogram(x, bins=24) -> dict:
    """Counts of ``x (N,)`` in ``bins`` equal bins over its range. Values all equal (to
    a millionth: fibers of one length differ in their last bits) get a range 10 % wide
    around them and an odd number of bins, so that they fall in the middle one: one bar,
    not two either side of the middle edge."""
    x = np.asarray(x, float)
    lo, hi = float(x.min()), float(x.max())
    if hi - lo <= 1e-6 * max(abs(hi), 1e-300):
        lo, hi = lo - 0.05 * abs(lo) - 1e-12, hi + 0.05 * abs(hi) + 1e-12
        bins += 1 - bins % 2
    counts, edges = np.histogram(x, bins=bins, range=(lo, hi))
    return {"edges": edges.tolist(), "counts": counts.tolist()}


def _segment_hash_params(points, seg, radii_seg, gap, max_cells=1 << 24):
    lo = points.min(axis=0) - 1e-9
    hi = points.max(axis=0) + 1e-9
    s_max = float(np.linalg.norm(points[seg[:, 1]] - points[seg[:, 0]], axis=1).max())
    cell = s_max + 2.0 * float(radii_seg.max()) + gap
    ext = hi - lo
    cell = max(cell, float(np.prod(ext) / max_cells) ** (1 / 3), 1e-12)
    dims = np.maximum(1, np.ceil(ext / cell).astype(np.int64))
    return lo, cell, dims


def contact_pairs(agg: Aggregate, gap: float) -> np.ndarray:
    """Pairs of fibers that touch: some segment of each within ``r_f + r_g + gap``.

    Parameters
    ----------
    agg : Aggregate
    gap : float
        Surface-to-surface distance at or below which two fibers count as touching.

    Returns
    -------
    (P, 2) int64
        Unique fiber index pairs ``f < g``.

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.Aggregate([[0, 0, 0], [1, 0, 0], [0.5, -1, 0.05], [0.5, 1, 0.05]],
    ...                    [2, 2], 0.03, [1, 2])
    >>> contact_pairs(agg, 0.0).tolist()
    [[0, 1]]
    """
    if not (math.isfinite(gap) and gap >= 0):
        raise FiberfillError(f"contact gap is {gap!r}; it must be a finite number >= 0")
    seg = segment_pairs(agg.counts, np.int64)
    if agg.n_fibers < 2 or len(seg) == 0:
        return np.empty((0, 2), np.int64)
    fib = np.repeat(np.arange(agg.n_fibers, dtype=np.int64), agg.counts - 1)
    rs = agg.radii[fib]
    lo, cell, dims = _segment_hash_params(agg.points, seg, rs, gap)
    seg_off = np.zeros(agg.n_fibers + 1, np.int64)
    np.cumsum(agg.counts - 1, out=seg_off[1:])
    return _mk.contact_pairs(agg.points, seg[:, 0].copy(), seg_off, fib, rs, float(gap), lo,
                             cell, dims)  # fmt: skip


def solid_share(agg: Aggregate, query: np.ndarray) -> np.ndarray:
    """``(Q,)`` bool: which of ``query (Q, 3)`` lie inside a fiber (its capsules)."""
    seg = segment_pairs(agg.counts, np.int64)
    fib = np.repeat(np.arange(agg.n_fibers, dtype=np.int64), agg.counts - 1)
    rs = agg.radii[fib]
    lo, cell, dims = _segment_hash_params(agg.points, seg, rs, 0.0)
    starts = seg[:, 0].copy()
    order, first = _mk.segment_hash(agg.points, starts, lo, cell, dims)
    return _mk.points_in_fibers(
        np.ascontiguousarray(query, np.float64), agg.points, starts, rs, lo, cell, dims, order,
        first,
    )  # fmt: skip


def _uniform_inside(test: ShapeTest, count, rng):
    lo, hi = (np.asarray(b, float) for b in test.shape.bounds)
    got, parts, tried = 0, [], 0
    while got < count:
        cand = rng.uniform(lo, hi, (max(1024, 2 * (count - got)), 3))
        tried += len(cand)
        keep = cand[test.inside(cand)]
        parts.append(keep)
        got += len(keep)
        if got == 0 and tried > 1_000_000:
            raise FiberfillError("the shape has no inside: no probe point landed in it")
    pts = np.concatenate(parts)[:count]
    return pts, float(np.prod(hi - lo)) * got / tried


def _fill_grid(agg, test: ShapeTest, cells):
    """Fiber volume per cell of a grid over the shape, over the cell volume."""
    lo, hi = (np.asarray(b, float) for b in test.shape.bounds)
    h = float((hi - lo).max()) / cells
    dims = np.maximum(1, np.ceil((hi - lo) / h).astype(int))
    seg = segment_pairs(agg.counts, np.int64)
    fib = np.repeat(np.arange(agg.n_fibers), agg.counts - 1)
    a, b = agg.points[seg[:, 0]], agg.points[seg[:, 1]]
    slen = np.linalg.norm(b - a, axis=1)
    # Split segments longer than a quarter cell so their volume lands where it lies.
    m = np.maximum(1, np.ceil(slen / (0.25 * h)).astype(np.int64))
    rep = np.repeat(np.arange(len(seg)), m)
    k = np.arange(len(rep)) - np.repeat(np.cumsum(m) - m, m)
    frac = (k + 0.5) / m[rep]
    mids = a[rep] + (b[rep] - a[rep]) * frac[:, None]
    vol = (np.pi * agg.radii[fib] ** 2 * slen / m)[rep]
    cell = np.floor((mids - lo) / h).astype(np.int64)
    ok = np.all((cell >= 0) & (cell < dims), axis=1)
    grid = (
        np.bincount(
            np.ravel_multi_index(cell[ok].T, dims), weights=vol[ok], minlength=int(np.prod(dims))
        ).reshape(dims)
        / h**3
    )
    idx = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1).reshape(-1, 3)
    sd = test.sdf(lo + (idx + 0.5) * h).reshape(dims)
    wholly = sd < -0.5 * math.sqrt(3) * h
    inner = grid[wholly]
    z = dims[2] // 2
    image = np.where(sd[:, :, z] < 0, grid[:, :, z], np.nan)
    out = {
        "cell": h,
        "dims": dims.tolist(),
        "cells_inside": int(wholly.sum()),
        "mean": float(inner.mean()) if len(inner) else None,
        "std": float(inner.std()) if len(inner) else None,
        "cv": float(inner.std() / inner.mean()) if len(inner) and inner.mean() > 0 else None,
        "slice_axis": "z",
        "slice_z": float(lo[2] + (z + 0.5) * h),
        "slice_origin": lo[:2].tolist(),
        "slice": [[None if not math.isfinite(v) else float(v) for v in row] for row in image],
    }
    return out


def _depth_stats(agg, test: ShapeTest, rng, ref_points, max_vertices=200_000):
    """Depth ``-sdf`` of the vertices and middle vertices, against uniform interior points."""
    pts = agg.points
    if len(pts) > max_vertices:
        pts = pts[rng.choice(len(pts), max_vertices, replace=False)]
    mids = agg.points[agg.offsets[:-1] + agg.counts // 2]
    if len(mids) > max_vertices:
        mids = mids[rng.choice(len(mids), max_vertices, replace=False)]
    depth = -test.sdf(pts)
    mid_depth = -test.sdf(mids)
    ref = -test.sdf(ref_points)
    top = float(max(ref.max(), depth.max(), 1e-12))
    bins = 24
    edges = np.linspace(0.0, top, bins + 1)
    ref_h = np.histogram(ref, edges)[0] / max(len(ref), 1)
    vert_h = np.histogram(np.clip(depth, 0, None), edges)[0] / max(len(depth), 1)
    mid_h = np.histogram(np.clip(mid_depth, 0, None), edges)[0] / max(len(mid_depth), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel_v = np.where(ref_h > 0, vert_h / ref_h, np.nan)
        rel_m = np.where(ref_h > 0, mid_h / ref_h, np.nan)
    out = {
        "vertices_mean": float(depth.mean()),
        "vertices_quantiles": np.quantile(depth, [0.1, 0.5, 0.9]).tolist(),
        "uniform_mean": float(ref.mean()),
        "uniform_quantiles": np.quantile(ref, [0.1, 0.5, 0.9]).tolist(),
        "edges": edges.tolist(),
        "uniform_share": ref_h.tolist(),
        "vertices_share": vert_h.tolist(),
        "centres_share": mid_h.tolist(),
        "vertices_relative": [None if not math.isfinite(v) else float(v) for v in rel_v],
        "centres_relative": [None if not math.isfinite(v) else float(v) for v in rel_m],
    }
    field = agg.params.get("density_field")
    if field and field.get("kind") == "profile":
        from .density import DepthProfile

        prof = DepthProfile.from_dict(field)
        centres = 0.5 * (edges[1:] + edges[:-1])
        asked = prof.weights(centres)
        norm = float(np.sum(asked * ref_h))
        asked = asked / norm if norm > 0 else asked
        out["asked_relative"] = asked.tolist()
        # The fit pushes fibers whose middle vertex lies less than about half a length
        # deep further in (a fiber cannot be centred on the surface and lie inside), so
        # the profile is compared below half the mean length, on bins holding at least
        # 1 % of the volume (the thin deepest bins are noise).
        half = 0.5 * float(np.mean(agg.lengths))
        big = (ref_h >= 0.01) & np.isfinite(rel_m) & (edges[:-1] >= half)
        out["profile_compared_from_depth"] = half
        out["centres_profile_error"] = (
            float(np.max(np.abs(rel_m[big] - asked[big]))) if big.any() else None
        )
    return out


def depth_profile(
    agg: Aggregate,
    *,
    shape: Shape | None = None,
    probes: int = 100_000,
    rng: np.random.Generator | int | None = 0,
) -> dict:
    """The fibers' density by depth against a uniform fill, and against the asked profile.

    Parameters
    ----------
    agg : Aggregate
        Where it was filled with a ``DepthProfile``, the result has ``asked_relative`` and
        ``centres_profile_error`` too.
    shape : Shape, optional
        Default ``saved_shape(agg)``.
    probes : int
        Uniform points in the shape for the reference depths.
    rng : Generator, int or None

    Returns
    -------
    dict
        As ``stats(agg)["depth"]``: bin ``edges (25,)``, ``uniform_share (24,)``,
        ``vertices_relative`` and ``centres_relative (24,)`` (density over a uniform
        fill's, mean 1 over the volume), ``asked_relative (24,)``.
    """
    gen = as_rng(rng)
    shape = saved_shape(agg) if shape is None else shape
    test = ShapeTest.of(agg, shape)
    ref, _ = _uniform_inside(test, probes, gen)
    return _depth_stats(agg, test, gen, ref)


#: The most fill-grid cells on the longest side (``stats(cells=)``; 256^3 cells in all).
MAX_CELLS = 256
#: The most random probes of the porosity (``stats(probes=)``; 240 MB of points).
MAX_PROBES = 10_000_000
#: The local fill grid's cells on the longest side, the porosity's random points and their
#: seed (a fixed one: the same aggregate gives the same statistics).
DEFAULT_CELLS, DEFAULT_PROBES, DEFAULT_SEED = 16, 200_000, 0


def stats(
    agg: Aggregate,
    *,
    shape: Shape | None = None,
    contact_gap: float | None = None,
    cells: int = DEFAULT_CELLS,
    probes: int = DEFAULT_PROBES,
    rng: np.random.Generator | int | None = DEFAULT_SEED,
) -> dict:
    """Describe ``agg`` as a fibrous material.

    Parameters
    ----------
    agg : Aggregate
    shape : Shape, optional
        The shape it fills; default ``saved_shape(agg)``. Without one, the shape's parts
        (``fill_grid``, ``depth``, ``porosity``) are None.
    contact_gap : float, optional
        Surface-to-surface distance at or below which two fibers touch; default a tenth
        of the mean radius plus the fill's own ``--gap``.
    cells : int
        Cells of the local fill-fraction grid along the shape's longest side.
    probes : int
        Random points in the shape for the porosity (its standard error is
        ``sqrt(p (1 - p) / probes)``).
    rng : Generator, int or None

    Returns
    -------
    dict (JSON-serialisable)
        ``orientation`` (``tensor`` (3, 3), ``eigenvalues`` (3,) descending,
        ``eigenvectors`` (3, 3) as rows), ``axes`` (``axes_stats``: the fibers' axes
        against the ``--orientation`` asked), ``crimp`` (one entry per kind), ``length``,
        ``contacts`` (``coordination_number``: mean number of fibers each fiber touches),
        ``deformation`` (``--flex``'s largest and mean bend change, the largest beyond
        its allowance, largest stretch and mean elastic energy, as the fill measured them;
        None for rigid fibers),
        ``fill_grid``, ``depth``, ``porosity``, ``seconds``.

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg = ff.fill(ff.builtin("sphere"), 64, rng=1, measures="none")
    >>> s = ff.stats(agg, probes=5000)
    >>> round(sum(s["orientation"]["eigenvalues"]), 6)
    1.0
    """
    if not (isinstance(cells, int) and 2 <= cells <= MAX_CELLS):
        raise FiberfillError(f"cells is {cells!r}; it must be a whole number from 2 to {MAX_CELLS}")
    if not (isinstance(probes, int) and 100 <= probes <= MAX_PROBES):
        raise FiberfillError(
            f"probes is {probes!r}; it must be a whole number from 100 to {MAX_PROBES}"
        )
    if agg.n_fibers == 0:
        raise FiberfillError("the aggregate has no fibers; there is nothing to describe")
    gen = as_rng(rng)
    t0 = time.perf_counter()
    seconds = {}
    seg = agg.segments()
    tens = orientation_tensor(agg.points, seg)
    w, v = np.linalg.eigh(tens)
    order = np.argsort(w)[::-1]
    out = {
        "fibers": agg.n_fibers,
        "segments": int(len(seg)),
        "orientation": {
            "tensor": tens.tolist(),
            "eigenvalues": w[order].tolist(),
            "eigenvectors": v[:, order].T.tolist(),
        },
        "axes": axes_stats(agg),
    }
    t = time.perf_counter()
    angles = joint_angles(agg.points, agg.counts)
    out["crimp"] = _crimp_stats(agg, angles)
    contour = angles["contour"]
    out["length"] = _summary(contour) | {
        "quantiles": np.quantile(contour, [0.1, 0.5, 0.9]).tolist(),
        "histogram": _histogram(contour),
    }
    seconds["crimp"] = time.perf_counter() - t

    t = time.perf_counter()
    out["contacts"] = _contact_stats(agg, contact_gap)
    seconds["contacts"] = time.perf_counter() - t
    out["deformation"] = deformation(agg.measures)

    out.update(fill_grid=None, depth=None, porosity=None, shape_note=None)
    if shape is None:
        try:
            shape = saved_shape(agg)
        except FiberfillError as exc:
            out["shape_note"] = str(exc)
            log.warning("stats without the shape: %s", exc, extra={"in_result": True})
    if shape is not None:
        t = time.perf_counter()
        test = ShapeTest.of(agg, shape)
        probe_pts, box_volume_est = _uniform_inside(test, probes, gen)
        out["porosity"] = _porosity(agg, shape, test, probe_pts, box_volume_est)
        seconds["porosity"] = time.perf_counter() - t
        t = time.perf_counter()
        out["fill_grid"] = _fill_grid(agg, test, cells)
        seconds["fill_grid"] = time.perf_counter() - t
        t = time.perf_counter()
        out["depth"] = _depth_stats(agg, test, gen, probe_pts[:100_000])
        seconds["depth"] = time.perf_counter() - t
    seconds["total"] = time.perf_counter() - t0
    out["seconds"] = seconds
    return out


def _contact_stats(agg, contact_gap) -> dict:
    """Touching pairs and the coordination number; the gap defaults to a tenth of the mean
    radius plus the fill's own ``--gap``."""
    if contact_gap is None:
        own = (agg.params.get("contact") or {}).get("gap", 0.0) or 0.0
        contact_gap = 0.1 * float(agg.radii.mean()) + float(own)
    pairs = contact_pairs(agg, float(contact_gap))
    per = np.bincount(pairs.ravel(), minlength=agg.n_fibers)
    return {
        "gap": float(contact_gap),
        "pairs": int(len(pairs)),
        "coordination_number": float(per.mean()),
        "per_fiber": _summary(per),
        "histogram": np.bincount(per).tolist(),
    }


def _porosity(agg, shape, test, probe_pts, box_volume_est) -> dict:
    """The porosity probed at random points inside, and the nominal one from the fibers'
    volume."""
    volume = shape.exact_volume or box_volume_est
    solid = solid_share(agg, probe_pts)
    p = float(solid.mean())
    nominal = float(np.sum(agg.lengths * np.pi * agg.radii**2)) / volume
    return {
        "shape_volume": float(volume),
        "volume_fraction_nominal": nominal,
        "porosity_nominal": 1.0 - nominal,
        "solid_fraction_probed": p,
        "porosity": 1.0 - p,
        "stderr": math.sqrt(max(p * (1 - p), 1e-300) / len(probe_pts)),
        "probes": int(len(probe_pts)),
    }
