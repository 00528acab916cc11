"""The fiber count chosen from a fill fraction or a density (beyond the paper, which
takes a count), and what a fill that falls short of its fraction says."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._util import FiberfillError
from ..crimp import FiberKind

__all__ = ["count_for", "fill_fraction_note", "check_reachable", "fraction_tolerance"]


def _fiber_volume(kinds: Sequence[FiberKind]) -> float:
    """Expected volume of one fiber of the mixture, ``sum p_k * E[l_k] * pi E[r_k^2]``
    (length and radius drawn independently)."""
    p = np.array([k.proportion for k in kinds], float)
    v = np.array([k.length.mean * math.pi * k.radius_sizes.mean_square for k in kinds])
    return float((p / p.sum()) @ v)


def fraction_tolerance(kinds, volume, fiber_volumes):
    """Fill fractions closer than one longest, thickest fiber's volume, or than three
    standard deviations of the drawn fibers' summed volume, count as reached: the count
    comes from the mean fiber volume, so random lengths alone miss the target a little."""
    one = max(k.length.max * math.pi * k.radius_sizes.max**2 for k in kinds)
    spread = 3.0 * math.sqrt(len(fiber_volumes)) * float(np.std(fiber_volumes))
    return max(one, spread) / volume


def fill_fraction_note(measures: dict) -> str:
    """Why a fill fraction was not reached, from a fill's measures: the end of "fill fraction
    F not reached ..."."""
    reached = f"the largest reached is {measures['volume_fraction']:.4g}"
    if "contact_rounds" in measures:
        lost = measures.get("contact_dropped") or 0
        return f"without overlap ({lost} fibers dropped); {reached}"
    dropped = measures.get("dropped") or 0
    return f"({dropped} fibers that could not fit were dropped); {reached}"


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
        The mixture (proportions, mean lengths and mean square radii set each fiber's
        expected volume).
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
#: Flexible fibers (``--flex``) pack this much denser than rigid ones, as measured on the
#: bunny and the box (BENCHMARKS.md, "Flexible fibers").
FLEX_PACKING = 2.0


def packing_bound(kinds, gap, *, flex=False) -> tuple[float, float]:
    """``(bound, aspect)``: the largest fill fraction fibers of ``kinds`` reach without
    overlap (rigid: 5.4 / aspect, random rod packing; with ``flex``, ``FLEX_PACKING`` times
    that, as flexible fibers were measured to reach) and their mean aspect ratio."""
    weights = np.array([k.proportion for k in kinds], float)
    weights /= weights.sum()
    thick = np.array([2 * k.radius_sizes.mean + gap for k in kinds])
    if np.any(thick <= 0):
        return 1.0, math.inf
    aspect = float(np.sum(weights * np.array([k.length.mean for k in kinds]) / thick))
    factor = FLEX_PACKING if flex else 1.0
    return min(1.0, factor * _RANDOM_ROD_CONTACTS / max(aspect, 1.0)), aspect


def check_reachable(fill_fraction, kinds, gap, *, flex=False):
    """Refuse a non-overlapping fill fraction beyond what random rod packings reach (with
    ``flex``, what flexible fibers were measured to reach)."""
    bound, aspect = packing_bound(kinds, gap, flex=flex)
    if fill_fraction > bound:
        how = (f"flexible fibers of aspect ratio {aspect:.0f} were measured to reach (about "
               f"{FLEX_PACKING:g} x 5.4 / aspect = {bound:.3g})" if flex else
               f"random packings of fibers of aspect ratio {aspect:.0f} reach (about 5.4 / "
               f"aspect = {bound:.3g})")  # fmt: skip
        raise FiberfillError(
            f"fill fraction {fill_fraction:g} with --no-overlap is beyond what {how}; ask for "
            "less, use thicker or shorter fibers, or drop --no-overlap"
        )


def check_settle_capacity(count, volume, kinds, gap) -> None:
    """Refuse to settle more fibers than the shape's inside holds when they pile up without
    overlap (``packing_bound`` with ``flex``): say how many fit."""
    bound, _ = packing_bound(kinds, gap, flex=True)
    weights = np.array([k.proportion for k in kinds], float)
    weights /= weights.sum()
    each = float(np.sum(weights * np.array([k.length.mean * math.pi * k.radius_sizes.mean**2
                                            for k in kinds])))  # fmt: skip
    most = int(bound * volume / each) if each > 0 else count
    if count > most:
        raise FiberfillError(
            f"--settle with {count} fibers: the shape's inside (volume {volume:.4g}) holds "
            f"about {most} of them piled without overlap (fill {bound:.3g}); ask for at most "
            f"{most}"
        )
