"""The whole method in one call: generate fibers, place them, adjust them, measure them.

``fill`` runs the paper's steps in order, each a function of its own here or in its
module: ``fiber_kinds`` and ``make_fibers`` (§3.1, ``fibers.py`` and ``crimp.py``),
``shape_grid`` (§3.2, ``sdf.py``), ``fiber_count`` (beyond the paper: a count from a fill
fraction or a density), ``place_fibers`` (§3.2.1, ``fibers.py`` and ``place.py``), ``fit``
(§3.2.2, ``fit.py``), ``resolve_contacts``
(beyond the paper, ``contact.py``) and ``fit_measures`` (SPEC §7, ``measure.py``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from . import crimp as _crimp
from ._threads import with_threads
from ._util import FiberfillError, as_rng, available_memory, small_pages
from .aggregate import Aggregate
from .beyond.contact import ContactParams, resolve_contacts
from .beyond.count import check_reachable, check_settle_capacity, count_for
from .beyond.flex import FlexParams, flex_params
from .beyond.flex_fill import flex_fibers
from .beyond.orientation import Orientation, Orienter
from .crimp import FiberKind, split_count
from .fibers import Fibers, make_fibers, place_fibers
from .fill_record import fill_measures, fill_params
from .fit import FitParams, fit
from .measure import MEASURE_LEVELS
from .sdf import SDFGrid, sdf_grid
from .shapes import Shape

__all__ = [
    "DEFAULT_COUNT",
    "Fibers",
    "fiber_count",
    "fiber_kinds",
    "fiber_memory_bytes",
    "fill",
    "make_fibers",
    "place_fibers",
    "shape_grid",
]

log = logging.getLogger(__name__)

#: Fibers in a fill when neither a count, a fill fraction nor a density is given: the
#: paper's figures use 2048.
DEFAULT_COUNT = 2048
#: The largest fiber count (the kernels index fibers with 32-bit integers).
MAX_COUNT = 2**31 - 1

#: Bytes of working memory per fiber vertex during a fill (local, posed and fitted copies
#: of the points, their samples and the measures' share), measured on 1M fibers.
_BYTES_PER_VERTEX = 160


def fiber_memory_bytes(n_vertices_total: int) -> int:
    """Working memory a fill of that many vertices needs, roughly."""
    return int(n_vertices_total) * _BYTES_PER_VERTEX


def check_memory(n_fibers: int, n_vertices: int, have: int | None = None) -> None:
    """Refuse a fill whose working memory is more than the machine has available."""
    need = fiber_memory_bytes(n_vertices)
    have = available_memory() if have is None else have
    if have is not None and need > have:
        raise FiberfillError(
            f"{n_fibers} fibers ({n_vertices} vertices) need about {need / 2**30:.1f} GiB; "
            f"only {have / 2**30:.1f} GiB of memory is available"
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


def fiber_kinds(
    kinds: Sequence[FiberKind] | None = None,
    *,
    crimp: _crimp.Crimp | str | None = None,
    length: _crimp.Lengths | float | tuple[float, float] | None = None,
    n_vertices: int | None = None,
    radius: float | str | _crimp.Sizes | None = None,
    color: tuple[float, float, float] | None = None,
    orientation: Orientation | str | None = None,
) -> list[FiberKind]:
    """The mixture to fill with: ``kinds``, or one ``FiberKind`` of the settings given
    (the others at ``FiberKind``'s defaults, the only place they live). ``orientation``
    applies to either: with ``kinds`` it replaces each kind's own.

    Examples
    --------
    >>> [k.radius for k in fiber_kinds(radius=0.1)]
    [0.1]
    """
    one = {"crimp": crimp, "length": length, "n_vertices": n_vertices, "radius": radius,
           "color": color}  # fmt: skip
    given = {k: v for k, v in one.items() if v is not None}
    if kinds is None:
        return [FiberKind(**given, **({} if orientation is None else
                                      {"orientation": orientation}))]  # fmt: skip
    if given:
        raise FiberfillError(
            f"give either kinds or the settings of one kind ({', '.join(given)}), not both"
        )
    kinds = list(kinds)
    if not kinds:
        raise FiberfillError("a mixture needs at least one fiber kind")
    if not all(isinstance(k, FiberKind) for k in kinds):
        raise FiberfillError("kinds must be FiberKind instances")
    if orientation is not None:  # one orientation for every kind of the mixture
        kinds = [dataclasses.replace(k, orientation=orientation) for k in kinds]
    return kinds


def shape_grid(
    shape: Shape,
    kinds: Sequence[FiberKind],
    *,
    grid: SDFGrid | None = None,
    resolution: int | None = None,
    sdf_method: str | None = None,
    sdf_cache: bool = True,
    progress: Callable[[str, float], None] | None = None,
) -> SDFGrid:
    """The signed distance grid the fit reads (§3.2): ``grid`` if given, else built (or
    loaded from the cache) and padded for the longest fiber of ``kinds``."""
    if grid is not None:
        if not isinstance(grid, SDFGrid):
            raise FiberfillError(f"grid is {type(grid).__name__}; need an SDFGrid")
        return grid
    return sdf_grid(
        shape,
        resolution=resolution,
        max_fiber_length=max(k.length.max for k in kinds),
        method=sdf_method,
        cache=sdf_cache,
        progress=None if progress is None else (lambda f: progress("grid", f)),
    )


def fiber_count(
    count: int | None,
    volume: float,
    kinds: Sequence[FiberKind],
    *,
    fill_fraction: float | None = None,
    density: float | None = None,
    no_overlap: bool = False,
    gap: float = 0.0,
    flex: FlexParams | None = None,
) -> int:
    """How many fibers: ``count``, or the count of a fill fraction or a density, or
    ``DEFAULT_COUNT``; checked (with ``flex`` settling, against what the shape holds)."""
    given = [n for n, v in (("count", count), ("fill_fraction", fill_fraction),
                            ("density", density)) if v is not None]  # fmt: skip
    if len(given) > 1:
        raise FiberfillError(f"give one of count, fill_fraction and density; got {given}")
    if fill_fraction is not None and no_overlap:
        check_reachable(fill_fraction, kinds, gap, flex=flex is not None)
    if fill_fraction is not None or density is not None:
        count = count_for(volume, kinds, fill_fraction=fill_fraction, density=density)
    count = DEFAULT_COUNT if count is None else count
    if not isinstance(count, int | np.integer) or isinstance(count, bool) or count <= 0:
        raise FiberfillError(f"fiber count is {count!r}; it must be a whole number > 0")
    if count > MAX_COUNT:  # before any array is sized by it (a float cast would wrap)
        made = (
            "" if given in ([], ["count"]) else f" (from {given[0]} {fill_fraction or density:g})"
        )
        raise FiberfillError(f"fiber count is {count}{made}; the largest is {MAX_COUNT}")
    if flex is not None and flex.up is not None:
        check_settle_capacity(int(count), volume, kinds, gap)
    return int(count)


def _seed(rng):
    """The seed to record and the generator to draw with."""
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        seed = int(rng)
    elif rng is None:
        seed = int(np.random.SeedSequence().entropy % (2**63))
    else:
        seed = None
    return seed, as_rng(seed if seed is not None else rng)


def _fit_margins(fibers, fit_params, fuzz, rng):
    """Each fiber's inside margin; fuzzy fibers get ``-depth``: they may stick out."""
    _, _, margins = fit_params.per_fiber(fibers.lengths, fibers.counts, fibers.radii)
    if fuzz is not None:
        n = len(fibers.counts)
        fuzzy = np.zeros(n, bool)
        fuzzy[rng.permutation(n)[: round(fuzz[0] * n)]] = True
        margins = np.where(fuzzy, -fuzz[1], margins)
    return margins


def _contact_params(contact_params, gap):
    """One gap: the ``gap`` argument or the ContactParams' own, never one silently over
    the other."""
    if contact_params is not None and not isinstance(contact_params, ContactParams):
        raise FiberfillError(f"contact_params is {contact_params!r}; need a ContactParams")
    cp = contact_params or ContactParams()
    if gap is None:
        return cp
    gap = float(_check_gap(gap))
    if contact_params is not None and contact_params.gap not in (0.0, gap):
        raise FiberfillError(
            f"gap is {gap:g} but contact_params.gap is {contact_params.gap:g}; give one"
        )
    return dataclasses.replace(cp, gap=gap)


def _measure_level(measures, measure) -> str:
    """The measure level of ``fill``'s ``measures`` or its deprecated ``measure``, never
    one silently over the other."""
    if measure is not None:
        if measures is not None:
            raise FiberfillError(
                f"measures is {measures!r} and measure is {measure!r}; give only measures "
                "(measure is its older spelling)"
            )
        warnings.warn(
            "fill(measure=...) is deprecated; give measures='fast' or measures='none'",
            DeprecationWarning,
            stacklevel=5,  # past fill's two decorators, at its caller
        )
        measures = "fast" if measure else "none"
    measures = "fast" if measures is None else measures
    if measures not in MEASURE_LEVELS:
        raise FiberfillError(f"measures is {measures!r}; use one of {', '.join(MEASURE_LEVELS)}")
    return measures


@small_pages()
@with_threads
def fill(
    shape: Shape,
    count: int | None = None,
    *,
    kinds: Sequence[FiberKind] | None = None,
    crimp: _crimp.Crimp | str | None = None,
    length: _crimp.Lengths | float | tuple[float, float] | None = None,
    n_vertices: int | None = None,
    radius: float | str | _crimp.Sizes | None = None,
    color: tuple[float, float, float] | None = None,
    orientation: Orientation | str | None = None,
    fit_params: FitParams | None = None,
    resolution: int | None = None,
    sdf_method: str | None = None,
    sdf_cache: bool = True,
    grid: SDFGrid | None = None,
    rng: np.random.Generator | int | None = None,
    measures: str | None = None,
    measure: bool | None = None,
    progress: Callable[[str, float], None] | None = None,
    no_overlap: bool = False,
    gap: float | None = None,
    contact_params: ContactParams | None = None,
    fill_fraction: float | None = None,
    density: float | None = None,
    fuzz: tuple[float, float] | None = None,
    density_field=None,
    threads: int | None = None,
    flex: float | FlexParams | None = None,
    settle=None,
    flex_allowance: float | None = None,
) -> Aggregate:
    """Fill ``shape`` with crimped fibers.

    Parameters
    ----------
    shape : Shape
        A built-in shape (``shapes.builtin("blob")``) or a mesh (``shapes.load_mesh``).
    count : int, optional
        Number of fibers (default ``DEFAULT_COUNT``, 2048).
    kinds : sequence of FiberKind, optional
        A mixture; the count is split over the kinds by their proportions, exactly.
    crimp, length, n_vertices, radius, color, orientation : optional
        One ``FiberKind``'s settings instead of ``kinds`` (the rest at its defaults: t2d,
        length 10, 32 vertices, radius 0.05, no colour, isotropic); length and radius
        take ``sizes`` forms (``"lognormal:10:0.3"``).
        ``orientation`` (beyond the paper): how the fibers' axes are drawn, an
        ``Orientation`` or its text (``"planar:z"``, ``"axis:x:15"``, ``"beta:0.5"``,
        ``"tensor:0.6,0.3,0.1"``, ``"field:dirs.npy"``, ``"surface"``; see
        ``beyond/orientation.py``); the fit then turns each fiber only about its axis.
        With ``kinds`` it replaces every kind's own orientation.
    fit_params : FitParams, optional
        Step sizes, schedule, move cap, margin and misfit policy (default ``FitParams()``).
    resolution : int, optional
        Signed distance grid cells on the longest side (``sdf.DEFAULT_RESOLUTION``;
        ignored when ``grid`` is given).
    sdf_method : {"exact", "nearest-vertex"}, optional
        How a mesh's grid is built (``sdf.sdf_grid``).
    sdf_cache : bool
        Read and write the on-disk grid cache for meshes.
    grid : SDFGrid, optional
        A prebuilt grid (reuse it across fills of the same shape).
    rng : Generator, int or None
        Seed. None draws one, which is recorded in ``params["seed"]``.
    measures : {"fast", "full", "none"}, optional
        The exact-distance measures of SPEC §7 (``measure.MEASURE_LEVELS``; default
        ``"fast"``): ``"fast"`` reads samples sized to cost less than the fill and records
        their error, ``"full"`` reads up to ``measure.MAX_EXACT_VERTICES`` vertices,
        ``"none"`` only the counts, timings and volume fraction.
    measure : bool, optional
        Deprecated (a DeprecationWarning): the older spelling of ``measures``, True is
        ``"fast"`` and False ``"none"``. Giving both is an error.
    progress : callable, optional
        ``progress(stage, fraction)`` with stage ``"grid"``, ``"fit"`` or ``"contact"``.
    no_overlap : bool
        After the fit, move fibers rigidly until no two segments of different fibers are
        closer than ``r_f + r_g + gap`` (``contact.py``; beyond the paper). Fibers that
        cannot be freed follow ``fit_params.misfit``.
    gap : float, optional
        Extra clearance between fiber surfaces for ``no_overlap`` (default 0, or
        ``contact_params.gap``).
    contact_params : ContactParams, optional
        Finer settings of the non-penetration pass.
    fill_fraction : float, optional
        Choose the count so that the fibers' volume (``sum length * pi r^2``) is this
        fraction of the shape's volume (instead of ``count``). The fraction reached is
        ``measures["volume_fraction"]``; with ``no_overlap`` it can fall short, and
        ``measures["fill_fraction_short"]`` says so.
    density : float, optional
        Choose the count as this many fibers per unit volume (instead of ``count``).
    fuzz : (share, depth), optional
        Let this share of the fibers stick out of the surface by up to ``depth``.
    density_field : DepthProfile or VolumeDensity, optional
        Place middle vertices with this relative density (``density.py``; beyond the
        paper, which places uniformly). The count is unchanged, so a ``fill_fraction``
        is the mean over the shape.
    threads : int, optional
        Worker threads of the kernels for this call (default: ``FIBERFILL_THREADS``, else
        every core). The result is the same on any count.
    flex : float or FlexParams, optional
        Fibers that bend (beyond the paper, ``beyond/flex.py``): after the fit they relax as
        inextensible elastic rods of this bending stiffness against their crimped rest
        shape, bending at the wall and, with ``no_overlap``, where they touch. Fibers that
        still stick out then follow ``fit_params.misfit``.
    settle : str or (3,) float, optional
        Gravity along this up direction (``"y"``, ``"-z"``, a unit vector): fibers fall and
        pile up, bending over the ones below and never crossing (``no_overlap`` is implied;
        ``flex`` sets the stiffness, default ``FlexParams()``'s).
    flex_allowance : float, optional
        With ``flex`` or ``settle``: the degrees a bend may change from rest (``FlexParams``).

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
    measures = _measure_level(measures, measure)
    kinds = fiber_kinds(kinds, crimp=crimp, length=length, n_vertices=n_vertices,
                        radius=radius, color=color, orientation=orientation)  # fmt: skip
    fit_params, fuzz, cp = _checked(shape, fit_params, fuzz, contact_params, gap, density_field)
    flexp = flex_params(flex, settle, flex_allowance)
    no_overlap = bool(no_overlap or (flexp is not None and flexp.up is not None))  # settling
    # The signed distance grid (§3.2), built once; the volume, read once.
    t_start = time.perf_counter()
    grid = shape_grid(shape, kinds, grid=grid, resolution=resolution, sdf_method=sdf_method,
                      sdf_cache=sdf_cache, progress=progress)  # fmt: skip
    volume = shape.exact_volume or grid.inside_volume()
    count = fiber_count(count, volume, kinds, fill_fraction=fill_fraction, density=density,
                        no_overlap=no_overlap, gap=cp.gap, flex=flexp)  # fmt: skip
    per_kind = _per_kind(count, kinds)
    seed, gen = _seed(rng)

    # Fibers in their local frames (§3.1), then the initial placement (§3.2.1).
    orienter = Orienter.of([k.orientation for k in kinds], grid, shape)
    fibers = make_fibers(kinds, per_kind, gen, beside=True)
    t0 = time.perf_counter()
    fibers.points = place_fibers(fibers, grid, shape.bounds, gen, density_field,
                                 orienter=orienter, in_place=True)  # fmt: skip
    t1 = time.perf_counter() - t0 - fibers.waited  # not the crimp's last blocks

    # Adjustment (§3.2.2).
    margins = _fit_margins(fibers, fit_params, fuzz, gen)
    # With flex, a fiber that does not fit bends first; the misfit policy comes after.
    first = fit_params if flexp is None else dataclasses.replace(fit_params, misfit="keep")
    result = fit(fibers.points, fibers.counts, fibers.lengths, grid, first, rng=gen,
                 margins=margins, bounds=shape.bounds, copy=False, density=density_field,
                 orient=fibers.orient,
                 progress=None if progress is None else (lambda f: progress("fit", f)))  # fmt: skip
    fibers = fibers.subset(result.keep, result.points)

    # Beyond the paper: fibers that bend, fibers that touch but do not cross.
    fibers, contact, flexed = _after_fit(fibers, grid, cp, fit_params, flexp, result,
                                         margins, shape, gen, density_field, progress,
                                         no_overlap)  # fmt: skip
    out = fill_measures(shape, fibers, grid, volume, kinds, result, t1, contact, gen,
                        fill_fraction=fill_fraction, density=density, measures=measures,
                        flexed=flexed)  # fmt: skip
    out["total_seconds"] = time.perf_counter() - t_start
    params = fill_params(shape, count, kinds, fit_params, grid, seed, cp if no_overlap else None,
                         fill_fraction, density, fuzz, density_field)  # fmt: skip
    _record_beyond(params, flexp, orienter, fibers)
    return Aggregate(points=fibers.points, counts=fibers.counts, radii=fibers.radii,
                     lengths=fibers.lengths, colors=fibers.colors, kinds=fibers.kinds,
                     params=params, measures=out, convergence=result.convergence)  # fmt: skip


def _per_kind(count, kinds):
    """The fibers of each kind, checked against the memory the machine has."""
    per_kind = split_count(count, [k.proportion for k in kinds])
    total_vertices = int(sum(int(c) * k.n_vertices for c, k in zip(per_kind, kinds, strict=True)))
    check_memory(count, total_vertices)
    return per_kind


def _checked(shape, fit_params, fuzz, contact_params, gap, density_field):
    """``fill``'s fit parameters, fuzz and contact parameters, checked."""
    fit_params = FitParams() if fit_params is None else fit_params
    if not isinstance(fit_params, FitParams):
        raise FiberfillError(f"fit_params is {fit_params!r}; need a FitParams")
    fuzz = _check_fuzz(fuzz)
    cp = _contact_params(contact_params, gap)
    _check_against_size(shape, fit_params.margin, cp.gap)
    if density_field is not None:
        density_field.check_shape(shape)
    return fit_params, fuzz, cp


def _check_against_size(shape, margin, gap) -> None:
    """Refuse a gap wider than the shape's largest side (no two fibers could keep it: the
    contact pass would search forever) and a margin deeper than half of it (none could fit)."""
    lo, hi = (np.asarray(b, float) for b in shape.bounds)
    side = float(np.max(hi - lo))
    if gap is not None and gap > side:
        raise FiberfillError(
            f"gap is {gap:g}; it must be at most the shape's largest side, {side:g}"
        )
    if margin is not None and margin > side / 2:
        raise FiberfillError(
            f"fit margin is {margin:g}; no point of the shape is deeper than half its largest "
            f"side, {side / 2:g}"
        )


def _record_beyond(params, flexp, orienter, fibers) -> None:
    """Add the flex settings and the asked orientations' axis tensor (for stats) to params."""
    if flexp is not None:
        params["flex"] = flexp.as_dict()
    if orienter is not None:
        asked = orienter.asked(fibers.kinds, fibers.lengths)
        params["orientation_asked"] = None if asked is None else asked.tolist()


def _after_fit(fibers, grid, cp, fit_params, flexp, result, margins, shape, gen, density_field,
               progress, no_overlap):  # fmt: skip
    """Beyond the paper: flex, then the contact pass; returns ``(fibers, contact, flexed)``."""
    must_fit, margins = result.fits[result.keep], margins[result.keep]
    flexed = None
    if flexp is not None:
        flexed, keep, points = flex_fibers(fibers, grid, flexp, margins, no_overlap, cp.gap,
                                           fit_params, gen, shape.bounds, density_field,
                                           progress)  # fmt: skip
        fibers = fibers.subset(keep, points)
        must_fit, margins = np.ones(int(keep.sum()), bool), margins[keep]
    contact = None
    if no_overlap:
        # A settled pile keeps its place: what the contact pass cannot free is dropped, not
        # re-placed somewhere in the air.
        settled = flexp is not None and flexp.up is not None and fit_params.misfit == "replace"
        policy = dataclasses.replace(fit_params, misfit="drop") if settled else fit_params
        contact = _no_overlap(fibers, grid, cp, policy, must_fit, margins, shape, gen,
                              density_field, progress)  # fmt: skip
        fibers = fibers.subset(contact.keep, contact.points)
    return fibers, contact, flexed


def _no_overlap(fibers, grid, cp, fit_params, must_fit, margins, shape, gen, density_field,
                progress):  # fmt: skip
    """The contact pass on the fitted fibers (beyond the paper)."""
    return resolve_contacts(
        fibers.points, fibers.counts, fibers.lengths, fibers.radii, grid, cp, fit_params,
        rng=gen, must_fit=must_fit, margins=margins,
        bounds=shape.bounds, density=density_field, orient=fibers.orient,
        progress=None if progress is None else (lambda f: progress("contact", f)),
    )  # fmt: skip
