"""How well an aggregate fits its shape (SPEC §7), by the shape's exact signed distance.

The fit reads a grid; these measures read the exact distance (analytic, or the mesh's
triangles with the winding-number sign), so grid error shows up here rather than hiding.
Beside containment and uniformity, ``surface_coverage`` asks whether the aggregate draws
the shape's outline: the point of the paper's fit is that fibers stop just inside the
surface, which whole-pose rejection sampling does not do.

Levels (``MEASURE_LEVELS``): ``"full"`` reads up to ``MAX_EXACT_VERTICES`` vertices and
``FULL_SAMPLES`` reference and surface points; ``"fast"`` (the default of a fill) reads
every vertex by the exact distance where that is cheap (analytic shapes) and by the
fill's grid where it is not (meshes: the exact distance of 65k points costs some hundred
times the fill), the reference depths by the grid, ``FAST_VERTICES`` vertices for the
uniformity and the depths, and ``FAST_SAMPLES`` surface points, so that measuring costs
about what the fill does; it records the error of each figure it estimates
(``grid_error``, ``depth_ks_noise``, ``surface_coverage_se``).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ._util import FiberfillError
from .aggregate import fiber_offsets, vertex_index
from .kernels import fit as _kernels
from .shapes import Mesh, PointCloud, Shape

__all__ = [
    "MEASURE_LEVELS",
    "fit_measures",
    "ks_distance",
    "surface_coverage",
    "surface_points",
    "uniformity",
    "verdicts",
]

log = logging.getLogger(__name__)

MEASURE_LEVELS = ("fast", "full", "none")

#: Above this many vertices, the full measures use a random sample of whole fibers.
MAX_EXACT_VERTICES = 262_144
#: Uniform reference points (depth distribution) and surface points (coverage), full.
FULL_SAMPLES = 20_000
#: The same, fast: the depth KS distance is then within about ±0.03, the coverage ±0.01.
FAST_SAMPLES = 2_000
#: A surface point is covered when a fiber vertex lies within this share of the
#: bounding box's largest side.
COVERAGE_DISTANCE = 0.02
#: A trilinear read of a grid of exact distances is off by at most about half a cell
#: diagonal (the distance is 1-Lipschitz): the error the fast measures state for meshes.
GRID_ERROR_CELLS = 0.87
#: Points in each coverage ball that read how much of it lies inside (the reference).
BALL_SAMPLES = 32
#: Vertices the fast level's uniformity and depth distribution read (a random subset),
#: and uniform reference points of its depths: the depth KS distance is then within about
#: ±0.017 (``depth_ks_noise``).
FAST_VERTICES = 32_768
FAST_REFERENCE = 8_192
#: Cells of the coarse grid of the uniformity CV along the longest side.
UNIFORMITY_CELLS = 12
#: Why fast measures without a grid ran at the full level (``measures_level_reason``).
_NO_GRID = "no grid was given, and the fast level reads the fill's signed distance grid"


def _shell_points(shape: Shape, count: int, rng: np.random.Generator, grid=None) -> np.ndarray:
    """Points on the zero set of an analytic ``sdf``: uniform in a thin shell around it,
    then moved along the gradient onto it (shell volume is area x thickness, so the
    points are uniform by area up to the shell's curvature error). A grid, where given,
    screens the candidates so that the exact distance reads only those near the shell."""
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    extent = float((hi - lo).max())
    eps = 2e-3 * extent
    lo, hi = lo - 2 * eps, hi + 2 * eps
    out, got, tries = [], 0, 0
    batch = 1 << 16 if grid is not None else 1 << 18
    while got < count and tries < 800:
        cand = rng.uniform(lo, hi, (batch, 3))
        if grid is not None:
            cand = cand[np.abs(grid.sample(cand)) < eps + grid.h]
        near = cand[np.abs(shape.sdf(cand)) < eps]
        out.append(near[: count - got])
        got += len(out[-1])
        tries += 1
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    h = 1e-4 * extent
    for _ in range(3):
        d = shape.sdf(pts)
        grad = np.stack(
            [(shape.sdf(pts + h * e) - shape.sdf(pts - h * e)) / (2 * h) for e in np.eye(3)], -1
        )
        norm = np.linalg.norm(grad, axis=1, keepdims=True)
        pts = pts - d[:, None] * grad / np.maximum(norm, 1e-12)
    return pts


def surface_points(shape: Shape, count: int, rng: np.random.Generator, grid=None) -> np.ndarray:
    """``(count, 3)`` points uniform by area on the shape's surface (a mesh's triangles,
    a point cloud's own points, an analytic shape's zero set, found faster with its
    ``grid``)."""
    if isinstance(shape, Mesh):
        cdf = getattr(shape, "_area_cdf", None)
        if cdf is None:  # once per mesh: the triangles' cumulative area
            v = shape.vertices
            a = v[shape.faces[:, 1]] - v[shape.faces[:, 0]]
            b = v[shape.faces[:, 2]] - v[shape.faces[:, 0]]
            area = np.sqrt((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]) ** 2
                           + (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]) ** 2
                           + (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) ** 2)  # fmt: skip
            cdf = shape._area_cdf = np.cumsum(area) / area.sum()
        face = np.minimum(np.searchsorted(cdf, rng.random(count), side="right"), len(cdf) - 1)
        u, v = rng.random(count), rng.random(count)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        t = shape.vertices[shape.faces[face]]
        return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    if isinstance(shape, PointCloud):
        return shape.points[rng.choice(len(shape.points), count, replace=count > len(shape.points))]
    return _shell_points(shape, count, rng, grid)


def surface_coverage(
    shape: Shape,
    points: np.ndarray,
    surface: np.ndarray,
    *,
    distance: float | None = None,
    grid=None,
    near: np.ndarray | None = None,
) -> float:
    """Share of ``surface (S, 3)`` points with a vertex of ``points (V, 3)`` within
    ``distance`` (default ``coverage_distance(shape)``): how much of the shape's outline
    the aggregate draws. A ``grid`` drops the vertices farther than ``distance`` from the
    surface first (their ``|sdf|`` says so, to within a cell; ``near (V,) bool``: those
    with ``|sdf| <= distance + grid.h``, when already read)."""
    if distance is None:
        distance = coverage_distance(shape)
    if grid is not None and len(points):
        if near is None:
            near = np.abs(grid.sample(points)) <= distance + grid.h
        points = points[near]
    if not len(points) or not len(surface):
        return 0.0
    points = np.ascontiguousarray(points, np.float64)
    surface = np.ascontiguousarray(surface, np.float64)
    return float(np.mean(_kernels.covered(points, surface, float(distance))))


def _ball_points(n: int) -> np.ndarray:
    """``(n, 3)`` points spread evenly through the unit ball (a Fibonacci spiral of
    directions at radii by the cube root of evenly spaced volume shares): fixed, so the
    reference coverage costs one grid read a point."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = math.pi * (3 - math.sqrt(5)) * np.arange(n)
    ring = np.sqrt(1 - z**2)
    dirs = np.stack([ring * np.cos(phi), ring * np.sin(phi), z], axis=1)
    radii = ((np.arange(n) * 0.618034 + 0.5 / n) % 1.0) ** (1 / 3)
    return dirs * radii[:, None]


def coverage_distance(shape: Shape) -> float:
    """The surface coverage's distance: ``COVERAGE_DISTANCE`` times the largest side of the
    shape's box."""
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    return COVERAGE_DISTANCE * float((hi - lo).max())


def _uniform_coverage(shape, count, surface, rng, grid=None):
    """The expected coverage of ``count`` uniformly random interior points: the reference.

    A surface point ``s`` is missed by all of them with probability ``(1 - a(s) / V)^count``,
    ``a(s)`` the volume of the ball of the coverage distance about ``s`` that lies inside
    and ``V`` the shape's volume; ``a(s)`` is read at ``BALL_SAMPLES`` fixed points in the
    ball (by the grid, cheap). Without a grid, ``count`` (at most ``MAX_EXACT_VERTICES``)
    uniform points are drawn and counted.
    """
    distance = coverage_distance(shape)
    if grid is None:
        uniform, _ = _uniform_interior(shape, min(count, MAX_EXACT_VERTICES), rng)
        return surface_coverage(shape, uniform, surface, distance=distance)
    n = BALL_SAMPLES
    offsets = distance * _ball_points(n)  # the same points in every ball: a quadrature
    inside = grid.sample((surface[:, None, :] + offsets[None]).reshape(-1, 3)) < 0
    ball = inside.reshape(len(surface), n).mean(axis=1) * (4 / 3) * math.pi * distance**3
    volume = shape.exact_volume or grid.inside_volume()
    return float(np.mean(1.0 - (1.0 - np.minimum(ball / volume, 1.0)) ** count))


def _uniform_interior(shape, count, rng, grid=None):
    """``(count, 3)`` uniform points inside (by the grid's sign where given: cheap) and
    their signed distances ``(count,)``."""
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    sdf = shape.sdf if grid is None else grid.sample
    out, dist, got, tries = [], [], 0, 0
    while got < count and tries < 100:
        cand = rng.uniform(lo, hi, (max(1024, 2 * (count - got)), 3))
        d = sdf(cand)
        inside = np.flatnonzero(d < 0)[: count - got]
        out.append(cand[inside])
        dist.append(d[inside])
        got += len(inside)
        tries += 1
    if not out:
        return np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(out), np.concatenate(dist)


def ks_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov–Smirnov distance: the largest gap between the empirical
    distribution functions of ``a (N,)`` and ``b (M,)`` (``scipy.stats.ks_2samp``'s
    statistic, without its p-value)."""
    a, b = np.sort(a), np.sort(b)
    both = np.concatenate([a, b])
    fa = np.searchsorted(a, both, side="right") / len(a)
    fb = np.searchsorted(b, both, side="right") / len(b)
    return float(np.abs(fa - fb).max())


def uniformity(
    shape: Shape,
    points: np.ndarray,
    rng: np.random.Generator,
    *,
    cells: int = UNIFORMITY_CELLS,
    samples: int = FULL_SAMPLES,
    depth: np.ndarray | None = None,
    grid=None,
    fibers: np.ndarray | None = None,
) -> dict:
    """How evenly ``points (N, 3)`` occupy the shape's interior.

    Parameters
    ----------
    samples : int
        Uniform reference points for the depth distribution (at most; fewer when there
        are fewer points inside).
    depth : (N,) float64, optional
        ``-sdf(points)`` when already known.
    fibers : (N,) int, optional
        The fiber of each point: adds the reference of randomly placed fibers.
    grid : SDFGrid, optional
        Read the grid's distance instead of the exact one, for the interior voxels and
        the reference depths (cheap; ``depth`` should then come from the grid too).

    Returns
    -------
    dict with
        ``uniformity_cv``: coefficient of variation of vertex counts over the voxels of a
        coarse grid (``cells`` along the longest side) that lie wholly inside the shape;
        ``uniformity_cv_poisson``: what uniformly random points would give (1/sqrt(mean));
        ``uniformity_cv_random_fibers`` (with ``fibers``): what these fibers placed at
        independent random positions would give. A fiber puts its vertices in few cells,
        so its counts are clumped: for fibers at random (a compound Poisson process) the
        CV is ``sqrt(m / mean)``, with ``m = sum k^2 / sum k`` over the vertex counts ``k``
        of each fiber in each cell. A fill at or below it is as even as random placement;
        ``depth_ks``: Kolmogorov–Smirnov distance between the depths ``-sdf`` of the points
        inside and those of uniform interior points (0: same depth distribution), and
        ``depth_ks_noise``: the distance two samples of these sizes from one distribution
        stay under 95 % of the time.
    """
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    h = float((hi - lo).max()) / cells
    dims = np.maximum(1, np.ceil((hi - lo) / h).astype(int))
    idx = np.stack(np.meshgrid(*[np.arange(d) for d in dims], indexing="ij"), -1).reshape(-1, 3)
    centers = lo + (idx + 0.5) * h
    sdf = shape.sdf if grid is None else grid.sample
    interior = sdf(centers) < -0.5 * np.sqrt(3) * h
    out = {"uniformity_cv": None, "uniformity_cv_poisson": None, "depth_ks": None,
           "depth_ks_noise": None}  # fmt: skip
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
            if fibers is not None:
                out["uniformity_cv_random_fibers"] = _random_fibers_cv(
                    flat, np.asarray(fibers)[ok], idx[interior], dims, mean
                )
    depth = -shape.sdf(points) if depth is None else depth
    depth = depth[depth >= 0]
    ref = -_uniform_interior(shape, min(samples, max(1000, len(depth))), rng, grid)[1]
    ref = ref[ref >= 0]
    if len(depth) and len(ref):
        out["depth_ks"] = ks_distance(depth, ref)
        n, m = len(depth), len(ref)
        out["depth_ks_noise"] = float(1.36 * math.sqrt((n + m) / (n * m)))
    return out


def _random_fibers_cv(flat, fibers, interior_cells, dims, mean) -> float | None:
    """The uniformity CV of fibers at random: ``sqrt(m / mean)`` (``uniformity``)."""
    cells = int(np.prod(dims))
    inside = np.zeros(cells, bool)
    inside[np.ravel_multi_index(interior_cells.T, dims)] = True
    keep = inside[flat]
    if not keep.any():
        return None
    _, k = np.unique(fibers[keep].astype(np.int64) * cells + flat[keep], return_counts=True)
    m = float(np.sum(k.astype(np.float64) ** 2) / k.sum())
    return float(np.sqrt(m / mean))


def _fast_containment(shape, points, counts, grid, sub):
    """Containment and protrusion at the fast level: by the exact distance where it is
    cheap (``Shape.cheap_sdf``: the simple analytic shapes), else by the fill's grid, whose
    nodes hold the exact distance near the surface (trilinear reads between them are off
    by less than ``grid_error``, recorded).

    Returns ``(depth, near, out)``: the depth ``-sdf`` of the vertices ``sub``, and for the
    grid the vertices within the coverage distance of the surface (``surface_coverage``'s
    ``near``; None for the exact distance). The grid is read once a vertex, without a
    ``(V,)`` array of distances (``SDFGrid.fiber_worst``)."""
    offsets = fiber_offsets(counts)
    if not shape.cheap_sdf:
        near_distance = coverage_distance(shape) + grid.h
        pick = "all" if isinstance(sub, slice) else sub  # every vertex: no (V,) index array
        worst, inside, near, d = grid.fiber_worst(points, offsets, np.zeros(len(counts)),
                                                  near_distance, pick)  # fmt: skip
        vertex_containment = inside.sum() / len(points)
        depth, source = -d, "grid"
    else:
        d, source = shape.sdf(points), "exact"
        worst = np.maximum.reduceat(d, offsets[:-1])
        vertex_containment = np.mean(d <= 0)
        depth, near = -d[sub], None
    out = {
        "vertex_containment": float(vertex_containment),
        "fiber_containment": float(np.mean(worst <= 0)),
        "worst_protrusion": max(0.0, float(worst.max())),
        "distance_source": source,
    }
    if source == "grid":
        out["grid_error"] = float(GRID_ERROR_CELLS * grid.h)
    return depth, near, out


def fit_measures(
    shape: Shape,
    points: np.ndarray,
    counts: np.ndarray,
    lengths: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    level: str = "full",
    grid=None,
    max_vertices: int | None = None,
) -> dict:
    """Containment, protrusion, uniformity and surface coverage, by exact distance.

    Parameters
    ----------
    shape : Shape
    points : (V, 3) float64
    counts : (F,) int64
    lengths : (F,) float64
    rng : Generator, optional
        Picks the samples of fibers, vertices, reference and surface points.
    level : {"full", "fast"}
        ``"full"``: every vertex (up to ``max_vertices``, else whole fibers at random) by
        exact distance, ``FULL_SAMPLES`` reference and surface points. ``"fast"`` (needs
        ``grid``): every vertex, by the exact distance for analytic shapes and by the
        grid for meshes (``_fast_containment``); the reference depths and the
        uniformity's voxels by the grid, ``FAST_SAMPLES`` surface points. Without a
        grid, ``"fast"`` measures at ``"full"`` and says so: ``measures_level`` is
        ``"full"``, ``measures_level_asked`` ``"fast"`` and ``measures_level_reason``
        why.
    grid : SDFGrid, optional
        The fill's grid (for ``"fast"``, and to draw the coverage's uniform reference).
    max_vertices : int, optional
        Vertices read by exact distance at the full level (``MAX_EXACT_VERTICES``).

    Returns
    -------
    dict of floats (JSON-serialisable); ``measured_fibers`` says how many fibers were read,
    ``measures_level`` at which level (with ``measures_level_asked`` and
    ``measures_level_reason`` where that is not the level asked);
    ``surface_coverage_uniform`` is the coverage of as many uniformly random interior
    points as there are vertices (the reference);
    ``*_se`` and ``depth_ks_noise`` are sampling errors.
    """
    if level not in ("full", "fast"):
        raise FiberfillError(f"measure level is {level!r}; use full or fast")
    asked = {}
    if level == "fast" and grid is None:
        asked = {"measures_level_asked": "fast", "measures_level_reason": _NO_GRID}
        log.info("fast measures need the fill's grid; none given, so measuring at full")
        level = "full"
    full = level == "full"
    rng = np.random.default_rng(0) if rng is None else rng
    samples = FULL_SAMPLES if full else FAST_SAMPLES
    counts = np.asarray(counts, np.int64)
    nf = len(counts)
    if nf == 0:
        return {"vertex_containment": None, "fiber_containment": None, "measured_fibers": 0,
                "measures_level": level, **asked}  # fmt: skip
    if full:
        max_vertices = MAX_EXACT_VERTICES if max_vertices is None else max_vertices
        if len(points) > max_vertices:
            take = max(1, int(nf * max_vertices / len(points)))
            fibers = np.sort(rng.choice(nf, take, replace=False))
            pts = points[vertex_index(fiber_offsets(counts), counts, fibers)]
            sub_counts = counts[fibers]
        else:
            pts, sub_counts = points, counts
        d = shape.sdf(pts)
        worst_per_fiber = np.maximum.reduceat(d, fiber_offsets(sub_counts)[:-1])
        out = {
            "vertex_containment": float(np.mean(d <= 0)),
            "fiber_containment": float(np.mean(worst_per_fiber <= 0)),
            "worst_protrusion": max(0.0, float(d.max())),
        }
        owner = np.repeat(np.arange(len(sub_counts)), sub_counts)
        out.update(uniformity(shape, pts, rng, samples=samples, depth=-d, fibers=owner))
    else:
        pts, sub_counts = points, counts
        # The uniformity and the depth distribution from a random subset of the vertices
        # (their noise, depth_ks_noise and the Poisson CV, follows the subset's size).
        sub = slice(None)
        if len(points) > FAST_VERTICES:
            sub = np.sort(rng.choice(len(points), FAST_VERTICES, replace=False))
        depth, near, out = _fast_containment(shape, points, counts, grid, sub)
        owner = np.repeat(np.arange(nf), counts)[sub]
        out.update(uniformity(shape, points[sub], rng, samples=FAST_REFERENCE, depth=depth,
                              grid=grid, fibers=owner))  # fmt: skip
    out["worst_protrusion_rel"] = out["worst_protrusion"] / float(np.mean(lengths))
    out["measured_fibers"] = int(len(sub_counts))
    out["measures_level"] = level
    out.update(asked)
    surface = surface_points(shape, samples, rng, None if full else grid)
    cov = surface_coverage(shape, points, surface, grid=grid, near=None if full else near)
    out["surface_coverage"] = cov
    out["surface_coverage_uniform"] = _uniform_coverage(shape, len(points), surface, rng, grid)
    out["surface_coverage_se"] = float(math.sqrt(max(cov * (1 - cov), 1e-12) / len(surface)))
    return out


def verdicts(m: dict) -> dict[str, str]:
    """What a good value of each measure of ``m`` (a fill's measures) looks like, and how
    this one reads: one short phrase per measure key (docs/method.md has the table)."""
    out = {}

    def pct(x):
        return f"{100 * x:.3g} %"

    if m.get("vertex_containment") is not None:
        v = m["vertex_containment"]
        out["vertex_containment"] = "good: 100 %, all inside" if v >= 1 else (
            f"{pct(1 - v)} of vertices outside")  # fmt: skip
    if m.get("fiber_containment") is not None:
        out["fiber_containment"] = "good: 100 %, every fiber wholly inside"
    if "worst_protrusion" in m:
        out["worst_protrusion"] = "good: 0, nothing sticks out"
    cv, rand = m.get("uniformity_cv"), m.get("uniformity_cv_random_fibers")
    if cv is not None and rand:
        ratio = cv / rand
        word = "as even as" if abs(ratio - 1) <= 0.1 else ("more even than" if ratio < 1 else
                                                            "clumpier than")  # fmt: skip
        out["uniformity_cv"] = f"lower is more even; {word} random fibers ({rand:.3g})"
    if m.get("depth_ks") is not None:
        noise = m.get("depth_ks_noise") or 0.0
        out["depth_ks"] = f"0 is as deep as uniform points; sampling noise {noise:.2g}"
    if m.get("surface_coverage") is not None:
        ref = m.get("surface_coverage_uniform")
        out["surface_coverage"] = "higher draws the outline better" + (
            f"; independent points reach {ref:.3g}" if ref is not None else "")  # fmt: skip
    if "fill_fraction_target" in m:
        short = m.get("fill_fraction_short")
        out["volume_fraction"] = "short of the target" if short else "reached the target"
    if "overlapping_fibers" in m:
        out["overlapping_fibers"] = "good: 0, no two fibers cross"
    return out
