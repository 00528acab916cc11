"""The whole method in one call: generate fibers, place them, adjust them, measure them."""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable, Sequence

import numpy as np

from . import _kernels
from . import crimp as _crimp
from ._util import FiberfillError, as_rng
from .aggregate import Aggregate
from .contact import ContactParams, resolve_contacts
from .crimp import FiberKind, crimped_fibers, split_count
from .fit import FitParams, fit
from .measure import fit_measures
from .place import interior_points, placement, random_rotations
from .sdf import SDFGrid, sdf_grid
from .shapes import Shape

__all__ = ["fill", "fiber_memory_bytes", "count_for"]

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


def _fiber_volume(kinds: Sequence[FiberKind]) -> float:
    """Expected volume of one fiber of the mixture, ``sum p_k * mean(l_k) * pi r_k^2``."""
    p = np.array([k.proportion for k in kinds], float)
    v = np.array([k.length.mean * math.pi * k.radius**2 for k in kinds])
    return float((p / p.sum()) @ v)


def _fraction_tolerance(kinds, volume):
    """Fill fractions closer than one longest, thickest fiber's volume count as reached."""
    return max(k.length.max * math.pi * k.radius**2 for k in kinds) / volume


def count_for(
    volume: float,
    kinds: Sequence[FiberKind],
    *,
    fill_fraction: float | None = None,
    density: float | None = None,
) -> int:
    """The fiber count for a fill fraction or a density.

    Parameters
    ----------
    volume : float
        The shape's volume (``shape.exact_volume`` or ``grid.inside_volume()``).
    kinds : sequence of FiberKind
        The mixture (proportions, mean lengths and radii set each fiber's volume).
    fill_fraction : float, optional
        Fiber volume (``length * pi r^2`` summed) over shape volume, in (0, 1).
    density : float, optional
        Fibers per unit volume, > 0.

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> from fiberfill.crimp import FiberKind
    >>> count_for(1000.0, [FiberKind(length=10.0, radius=0.1)], fill_fraction=0.01)
    32
    """
    if (fill_fraction is None) == (density is None):
        raise FiberfillError("give exactly one of a fill fraction and a density")
    if not (isinstance(volume, int | float) and math.isfinite(volume) and volume > 0):
        raise FiberfillError(f"shape volume is {volume!r}; it must be > 0")
    if fill_fraction is not None:
        if not (isinstance(fill_fraction, int | float) and 0 < fill_fraction < 1):
            raise FiberfillError(f"fill fraction is {fill_fraction!r}; it must be in (0, 1)")
        per = _fiber_volume(kinds)
        if per <= 0:
            raise FiberfillError("a fill fraction needs fibers with a radius > 0")
        n = round(fill_fraction * volume / per)
    else:
        if not (isinstance(density, int | float) and math.isfinite(density) and density > 0):
            raise FiberfillError(f"density is {density!r} fibers per unit volume; it must be > 0")
        n = round(density * volume)
    return max(1, int(n))


#: Random packings of long rigid rods without overlap reach a volume fraction of about
#: 5.4 / aspect ratio (the random contact equation; Philipse 1996). Asking for more
#: with ``no_overlap`` can never succeed, and would only run for a long time.
_RANDOM_ROD_CONTACTS = 5.4


def _check_reachable(fill_fraction, kinds, gap):
    """Refuse a non-overlapping fill fraction beyond what random rod packings reach."""
    weights = np.array([k.proportion for k in kinds], float)
    weights /= weights.sum()
    thick = np.array([2 * k.radius + gap for k in kinds])
    if np.any(thick <= 0):
        return
    aspect = float(np.sum(weights * np.array([k.length.mean for k in kinds]) / thick))
    bound = min(1.0, _RANDOM_ROD_CONTACTS / max(aspect, 1.0))
    if fill_fraction > bound:
        raise FiberfillError(
            f"fill fraction {fill_fraction:g} with --no-overlap is beyond what random packings "
            f"of fibers of aspect ratio {aspect:.0f} reach (about 5.4 / aspect = {bound:.3g}); "
            "ask for less, use thicker or shorter fibers, or drop --no-overlap"
        )


def _check_fuzz(fuzz):
    if fuzz is None:
        return None
    try:
        share, depth = (float(v) for v in fuzz)
    except (TypeError, ValueError):
        raise FiberfillError(f"fuzz is {fuzz!r}; give (share, depth)") from None
    if not 0 <= share <= 1:
        raise FiberfillError(f"fuzz share is {share}; it must be in [0, 1]")
    if not (math.isfinite(depth) and depth >= 0):
        raise FiberfillError(f"fuzz depth is {depth}; it must be a finite number >= 0")
    return share, depth


def _check_gap(gap):
    if not (isinstance(gap, int | float) and math.isfinite(gap) and gap >= 0):
        raise FiberfillError(f"gap is {gap!r}; it must be a finite number >= 0")
    return gap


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
    no_overlap: bool = False,
    gap: float = 0.0,
    contact_params: ContactParams | None = None,
    fill_fraction: float | None = None,
    density: float | None = None,
    fuzz: tuple[float, float] | None = None,
    density_field=None,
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
        ``progress(stage, fraction)`` with stage ``"grid"``, ``"fit"`` or ``"contact"``.
    no_overlap : bool
        After the fit, move fibers rigidly until no two segments of different fibers are
        closer than ``r_f + r_g + gap`` (``contact.py``; beyond the paper). Fibers that
        cannot be freed follow ``fit_params.misfit`` (``"replace"`` and ``"drop"`` remove
        the ones never freed; ``"keep"`` keeps them, counted in the measures).
    gap : float
        Extra clearance between fiber surfaces for ``no_overlap``.
    contact_params : ContactParams, optional
        Finer settings of the non-penetration pass (its ``gap`` is replaced by ``gap``).
    fill_fraction : float, optional
        Choose the count so that the fibers' volume (``sum length * pi r^2``) is this
        fraction of the shape's volume (replaces ``count``). The fraction reached is
        ``measures["volume_fraction"]``; with ``no_overlap`` it can fall short, and
        ``measures["fill_fraction_short"]`` says so.
    density : float, optional
        Choose the count as this many fibers per unit volume (replaces ``count``).
    fuzz : (share, depth), optional
        Let this share of the fibers stick out of the surface by up to ``depth`` (loose
        ends, as real dust has); off by default, as in the paper.
    density_field : DepthProfile or VolumeDensity, optional
        Place middle vertices with this relative density (``density.py``; beyond the
        paper, which places uniformly). The count is unchanged, so a ``fill_fraction``
        is the mean over the shape.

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
    if kinds is None:
        kinds = [FiberKind(crimp, length, n_vertices, radius, color, 1.0, "fiber")]
    kinds = list(kinds)
    if not kinds:
        raise FiberfillError("a mixture needs at least one fiber kind")
    if fill_fraction is not None and no_overlap:
        _check_reachable(fill_fraction, kinds, gap)
    if density_field is not None:
        density_field.check_shape(shape)
    if fill_fraction is not None or density is not None:
        if grid is None and shape.exact_volume is None:
            grid = sdf_grid(
                shape,
                resolution=resolution,
                max_fiber_length=max(k.length.max for k in kinds),
                method=sdf_method,
                cache=sdf_cache,
                progress=None if progress is None else (lambda f: progress("grid", f)),
            )
        count = count_for(
            shape.exact_volume or grid.inside_volume(),
            kinds,
            fill_fraction=fill_fraction,
            density=density,
        )
    if not isinstance(count, int | np.integer) or isinstance(count, bool) or count <= 0:
        raise FiberfillError(f"fiber count is {count!r}; it must be a whole number > 0")
    fuzz = _check_fuzz(fuzz)
    gap = float(_check_gap(gap))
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
    centers = interior_points(grid, lo, hi, len(counts), gen, density=density_field)
    rotations = random_rotations(len(counts), gen)
    posed = placement(local, counts, centers, rotations)
    t1 = time.perf_counter() - t0
    del local, centers, rotations

    # Adjustment (§3.2.2). Fuzzy fibers fit with a negative margin: they may stick out.
    fit_margins = radii if fit_params.margin is None else np.full(len(counts), fit_params.margin)
    fuzzy = np.zeros(len(counts), bool)
    if fuzz is not None:
        fuzzy[gen.permutation(len(counts))[: round(fuzz[0] * len(counts))]] = True
        fit_margins = np.where(fuzzy, -fuzz[1], fit_margins)
    result = fit(
        posed,
        counts,
        lengths,
        fit_margins,  # fit() reads radii only as margins (with fit_params.margin None)
        grid,
        dataclasses.replace(fit_params, margin=None),
        rng=gen,
        bounds=(lo, hi),
        progress=None if progress is None else (lambda f: progress("fit", f)),
        copy=False,
        density=density_field,
    )
    del posed
    keep = result.keep
    counts, lengths, radii, kind_ids = counts[keep], lengths[keep], radii[keep], kind_ids[keep]
    colors = colors[keep] if has_color else None
    fit_margins = fit_margins[keep]

    # Beyond the paper: fibers that touch but do not cross.
    contact = None
    if no_overlap:
        cp = dataclasses.replace(contact_params or ContactParams(), gap=gap)
        contact = resolve_contacts(
            result.points,
            counts,
            lengths,
            radii,
            grid,
            cp,
            fit_params,
            rng=gen,
            must_fit=result.fits[keep],
            margins=fit_margins,
            bounds=(lo, hi),
            progress=None if progress is None else (lambda f: progress("contact", f)),
            density=density_field,
        )
        result.points = contact.points
        k2 = contact.keep
        counts, lengths, radii, kind_ids = counts[k2], lengths[k2], radii[k2], kind_ids[k2]
        colors = colors[k2] if has_color else None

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
    if contact is not None:
        measures.update(contact.measures())
        measures["fill_seconds"] += contact.seconds
    if fill_fraction is not None:
        measures["fill_fraction_target"] = float(fill_fraction)
        measures["fill_fraction_short"] = bool(
            measures["volume_fraction"]
            < float(fill_fraction)
            - _fraction_tolerance(kinds, shape.exact_volume or grid.inside_volume())
        )
        if measures["fill_fraction_short"]:
            log.warning(
                "fill fraction %.4g not reached without overlap; reached %.4g",
                fill_fraction,
                measures["volume_fraction"],
            )
    if density is not None:
        measures["density_target"] = float(density)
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
    if no_overlap:
        params["contact"] = cp.as_dict()
    if fill_fraction is not None:
        params["fill_fraction"] = float(fill_fraction)
    if density is not None:
        params["density"] = float(density)
    if fuzz is not None:
        params["fuzz"] = {"share": fuzz[0], "depth": fuzz[1]}
    if density_field is not None:
        params["density_field"] = density_field.as_dict()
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
