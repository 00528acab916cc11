"""The whole method in one call: generate fibers, place them, adjust them, measure them."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence

import numpy as np

from . import _kernels
from . import crimp as _crimp
from ._util import FiberfillError, as_rng
from .aggregate import Aggregate
from .crimp import FiberKind, crimped_fibers, split_count
from .fit import FitParams, fit
from .measure import fit_measures
from .place import interior_points, placement, random_rotations
from .sdf import SDFGrid, sdf_grid
from .shapes import Shape

__all__ = ["fill", "fiber_memory_bytes"]

log = logging.getLogger(__name__)

#: Bytes of working memory per fiber vertex during a fill (local, posed and fitted copies
#: of the points, their samples and the measures' share), measured on 1M fibers.
_BYTES_PER_VERTEX = 160


def fiber_memory_bytes(n_vertices_total: int) -> int:
    """Working memory a fill of that many vertices needs, roughly."""
    return int(n_vertices_total) * _BYTES_PER_VERTEX


def _available_memory() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def fill(
    shape: Shape,
    count: int = 2048,
    *,
    crimp: _crimp.Crimp | str = "t2d",
    length: _crimp.Lengths | float | tuple[float, float] = 10.0,
    n_vertices: int = 32,
    radius: float = 0.05,
    color: tuple[float, float, float] | None = None,
    kinds: Sequence[FiberKind] | None = None,
    fit_params: FitParams = FitParams(),
    resolution: int = 128,
    sdf_method: str | None = None,
    sdf_cache: bool = True,
    grid: SDFGrid | None = None,
    rng: np.random.Generator | int | None = None,
    measure: bool = True,
    progress: Callable[[str, float], None] | None = None,
) -> Aggregate:
    """Fill ``shape`` with ``count`` crimped fibers.

    Parameters
    ----------
    shape : Shape
        A built-in shape (``shapes.builtin("blob")``) or a mesh (``shapes.load_mesh``).
    count : int
        Number of fibers.
    crimp, length, n_vertices, radius, color
        One fiber kind (ignored when ``kinds`` is given): a preset name or Crimp; a length,
        a ``(min, max)`` range or a Lengths; vertices per fiber; radius; RGB colour.
    kinds : sequence of FiberKind, optional
        A mixture; ``count`` is split over the kinds by their proportions, exactly.
    fit_params : FitParams
        Step sizes, move cap, margin and misfit policy.
    resolution : int
        Signed distance grid cells on the longest side (ignored when ``grid`` is given).
    sdf_method : {"exact", "nearest-vertex"}, optional
        How a mesh's grid is built (``sdf.sdf_grid``); default exact for meshes, the
        paper's nearest-vertex formula for point clouds.
    sdf_cache : bool
        Read and write the on-disk grid cache for meshes.
    grid : SDFGrid, optional
        A prebuilt grid (reuse it across fills of the same shape).
    rng : Generator, int or None
        Seed. None draws one, which is recorded in ``params["seed"]``.
    measure : bool
        Compute the exact-distance measures (SPEC §7).
    progress : callable, optional
        ``progress(stage, fraction)`` with stage ``"grid"`` or ``"fit"``.

    Returns
    -------
    Aggregate

    Examples
    --------
    >>> from fiberfill import fill, builtin
    >>> agg = fill(builtin("sphere"), 64, crimp="t2d", length=10, rng=1)
    >>> agg.points.shape
    (2048, 3)
    """
    if not isinstance(count, int | np.integer) or isinstance(count, bool) or count <= 0:
        raise FiberfillError(f"fiber count is {count!r}; it must be a whole number > 0")
    if kinds is None:
        kinds = [FiberKind(crimp, length, n_vertices, radius, color, 1.0, "fiber")]
    kinds = list(kinds)
    if not kinds:
        raise FiberfillError("a mixture needs at least one fiber kind")
    per_kind = split_count(int(count), [k.proportion for k in kinds])
    total_vertices = int(sum(int(c) * k.n_vertices for c, k in zip(per_kind, kinds, strict=True)))
    need = fiber_memory_bytes(total_vertices)
    have = _available_memory()
    if have is not None and need > have:
        raise FiberfillError(
            f"{count} fibers ({total_vertices} vertices) need about {need / 2**30:.1f} GiB; "
            f"only {have / 2**30:.1f} GiB of memory is free"
        )
    if isinstance(rng, int | np.integer):
        seed = int(rng)
    elif rng is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    else:
        seed = None
    gen = as_rng(seed if seed is not None else rng)
    t_start = time.perf_counter()
    _kernels.warm_up()
    kernel_seconds = time.perf_counter() - t_start

    # Fibers in their local frames (§3.1), kind after kind.
    local_parts, lengths, counts, radii, colors, kind_ids = [], [], [], [], [], []
    for i, (k, c) in enumerate(zip(kinds, per_kind, strict=True)):
        pts, lens = crimped_fibers(int(c), k.crimp, k.length, n_vertices=k.n_vertices, rng=gen)
        local_parts.append(pts)
        lengths.append(lens)
        counts.append(np.full(int(c), k.n_vertices, np.int64))
        radii.append(np.full(int(c), k.radius))
        colors.append(np.tile(k.color if k.color else (np.nan,) * 3, (int(c), 1)))
        kind_ids.append(np.full(int(c), i, np.int32))
    local = np.concatenate(local_parts)
    lengths = np.concatenate(lengths)
    counts = np.concatenate(counts)
    radii = np.concatenate(radii)
    colors = np.concatenate(colors).astype(np.float32)
    has_color = not np.isnan(colors).all()
    if has_color:
        colors = np.where(np.isnan(colors), np.float32(0.35), colors)
    kind_ids = np.concatenate(kind_ids)

    # The signed distance grid (§3.2).
    if grid is None:
        grid = sdf_grid(
            shape,
            resolution=resolution,
            method=sdf_method,
            cache=sdf_cache,
            max_fiber_length=max(k.length.max for k in kinds),
            progress=None if progress is None else (lambda f: progress("grid", f)),
        )

    # Initial placement (§3.2.1).
    t0 = time.perf_counter()
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    centers = interior_points(grid, lo, hi, len(counts), gen)
    rotations = random_rotations(len(counts), gen)
    posed = placement(local, counts, centers, rotations)
    t1 = time.perf_counter() - t0
    del local, centers, rotations

    # Adjustment (§3.2.2).
    result = fit(
        posed,
        counts,
        lengths,
        radii,
        grid,
        fit_params,
        rng=gen,
        bounds=(lo, hi),
        progress=None if progress is None else (lambda f: progress("fit", f)),
        copy=False,
    )
    del posed
    keep = result.keep
    counts, lengths, radii, kind_ids = counts[keep], lengths[keep], radii[keep], kind_ids[keep]
    colors = colors[keep] if has_color else None

    measures = {
        "fibers": int(len(counts)),
        "vertices": int(counts.sum()),
        "kernel_load_seconds": kernel_seconds,
        "grid_seconds": float(grid.build_seconds),
        "grid_shape": list(grid.values.shape),
        "t1": t1,
        "t2": result.seconds / max(1, result.rounds),
        "I": result.rounds,
        "fit_seconds": result.seconds,
        "replace_seconds": result.replace_seconds,
        "replaced": result.replaced,
        "dropped": int((~keep).sum()),
        "adjusted": int((result.moves > 0).sum()),
        "grid_vertex_containment_before": result.inside_before,
        "fill_seconds": t1 + result.seconds + result.replace_seconds,
        "volume_fraction": float(
            np.sum(lengths * np.pi * radii**2) / (shape.exact_volume or grid.inside_volume())
        ),
    }
    if measure:
        t_m = time.perf_counter()
        measures.update(fit_measures(shape, result.points, counts, lengths, rng=gen))
        measures["measure_seconds"] = time.perf_counter() - t_m
    measures["total_seconds"] = time.perf_counter() - t_start
    params = {
        "shape": shape.describe(),
        "count": int(count),
        "kinds": [k.as_dict() for k in kinds],
        "fit": fit_params.as_dict(),
        "resolution": grid.info.get("resolution"),
        "grid_method": grid.method,
        "seed": seed,
    }
    return Aggregate(
        points=result.points,
        counts=counts,
        radii=radii,
        lengths=lengths,
        colors=colors,
        kinds=kind_ids,
        params=params,
        measures=measures,
        convergence=result.convergence,
    )
