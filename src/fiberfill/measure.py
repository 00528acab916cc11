"""How well an aggregate fits its shape (SPEC §7), by the shape's exact signed distance.

The fit reads a grid; these measures read the exact distance (analytic, or the mesh's
triangles with the winding-number sign), so grid error shows up here rather than hiding.
"""

from __future__ import annotations

import numpy as np

from .shapes import Shape

__all__ = ["fit_measures", "uniformity"]

#: Above this many vertices, the exact measures use a random sample of whole fibers.
MAX_EXACT_VERTICES = 262_144


def uniformity(
    shape: Shape, points: np.ndarray, rng: np.random.Generator, *, cells: int = 12
) -> dict:
    """How evenly ``points (N, 3)`` occupy the shape's interior.

    Returns
    -------
    dict with
        ``uniformity_cv``: coefficient of variation of vertex counts over the voxels of a
        coarse grid (``cells`` along the longest side) that lie wholly inside the shape;
        ``uniformity_cv_poisson``: what uniformly random points would give (1/sqrt(mean));
        ``depth_ks``: Kolmogorov–Smirnov distance between the depths ``-sdf`` of the points
        inside and those of uniform interior points (0: same depth distribution).
    """
    from scipy.stats import ks_2samp

    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    h = float((hi - lo).max()) / cells
    dims = np.maximum(1, np.ceil((hi - lo) / h).astype(int))
    idx = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1).reshape(-1, 3)
    centers = lo + (idx + 0.5) * h
    interior = shape.sdf(centers) < -0.5 * np.sqrt(3) * h
    out = {"uniformity_cv": None, "uniformity_cv_poisson": None, "depth_ks": None}
    if interior.sum() >= 2 and len(points):
        cell = np.floor((points - lo) / h).astype(np.int64)
        ok = np.all((cell >= 0) & (cell < dims), axis=1)
        flat = np.ravel_multi_index(cell[ok].T, dims)
        hist = np.bincount(flat, minlength=int(np.prod(dims)))
        inner = hist[np.ravel_multi_index(idx[interior].T, dims)]
        mean = inner.mean()
        if mean > 0:
            out["uniformity_cv"] = float(inner.std() / mean)
            out["uniformity_cv_poisson"] = float(1.0 / np.sqrt(mean))
    depth = -shape.sdf(points)
    depth = depth[depth >= 0]
    n_ref = min(20000, max(1000, len(depth)))
    ref = []
    got = 0
    while got < n_ref:
        cand = rng.uniform(lo, hi, (4 * n_ref, 3))
        d = -shape.sdf(cand)
        d = d[d >= 0][: n_ref - got]
        ref.append(d)
        got += len(d)
        if got == 0:
            break
    if len(depth) and got:
        out["depth_ks"] = float(ks_2samp(depth, np.concatenate(ref)).statistic)
    return out


def fit_measures(
    shape: Shape,
    points: np.ndarray,
    counts: np.ndarray,
    lengths: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    max_vertices: int = MAX_EXACT_VERTICES,
) -> dict:
    """Vertex and fiber containment, worst protrusion and uniformity, by exact distance.

    Parameters
    ----------
    shape : Shape
    points : (V, 3) float64
    counts : (F,) int64
    lengths : (F,) float64
    rng : Generator, optional
        Picks the sample of fibers when there are more than ``max_vertices`` vertices, and
        the uniform reference points of the uniformity figures.

    Returns
    -------
    dict of floats (JSON-serialisable); ``measured_fibers`` says how many fibers were read.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    counts = np.asarray(counts, np.int64)
    nf = len(counts)
    if nf == 0:
        return {"vertex_containment": None, "fiber_containment": None, "measured_fibers": 0}
    offsets = np.zeros(nf + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    fibers = np.arange(nf)
    if len(points) > max_vertices:
        take = max(1, int(nf * max_vertices / len(points)))
        fibers = np.sort(rng.choice(nf, take, replace=False))
        sel = np.concatenate([np.arange(offsets[f], offsets[f + 1]) for f in fibers])
        pts = points[sel]
        sub_counts = counts[fibers]
    else:
        pts, sub_counts = points, counts
    d = shape.sdf(pts)
    sub_off = np.zeros(len(sub_counts) + 1, np.int64)
    np.cumsum(sub_counts, out=sub_off[1:])
    worst_per_fiber = np.maximum.reduceat(d, sub_off[:-1])
    worst = float(d.max())
    out = {
        "vertex_containment": float(np.mean(d <= 0)),
        "fiber_containment": float(np.mean(worst_per_fiber <= 0)),
        "worst_protrusion": max(0.0, worst),
        "worst_protrusion_rel": max(0.0, worst) / float(np.mean(lengths)),
        "measured_fibers": int(len(sub_counts)),
    }
    out.update(uniformity(shape, pts, rng))
    return out
