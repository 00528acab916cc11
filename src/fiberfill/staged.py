"""A fill whose fibers come at once and whose measures come when asked for.

The studio and the notebook viewer show the fibers first and the measures after, yet
their measures must be the command line's to the last digit: ``fill_staged`` runs
``pipeline.fill`` as it is, except that the fit measures (SPEC §7, ``measure.py``) are
left as a callable that reads them later with the fill's own random generator, in the
state the fill left it.
"""

from __future__ import annotations

from collections.abc import Callable

from .aggregate import Aggregate
from .fill_record import LATER

__all__ = ["fill_staged"]


def fill_staged(shape, count=None, **kwargs) -> tuple[Aggregate, Callable[[], dict]]:
    """``pipeline.fill`` with its fit measures left for later.

    Parameters
    ----------
    shape, count, **kwargs
        What ``fill`` takes (``measures`` included: its level is the one read later).

    Returns
    -------
    aggregate : Aggregate
        The fill, its measures without the fit measures (counts, timings, volume fraction).
    measure : callable
        ``measure()`` adds the fit measures to ``aggregate.measures``, exactly the values
        ``fill(shape, count, **kwargs)`` would have given, and returns the measures. The
        second call adds nothing. With ``measures="none"`` it adds nothing either.

    Examples
    --------
    >>> import fiberfill as ff
    >>> agg, measure = ff.fill_staged(ff.builtin("sphere"), 64, rng=1, resolution=32)
    >>> "vertex_containment" in agg.measures
    False
    >>> measure()["vertex_containment"] == ff.fill(ff.builtin("sphere"), 64, rng=1,
    ...     resolution=32).measures["vertex_containment"]
    True
    """
    from .pipeline import fill

    pending: list = []
    token = LATER.set(pending)
    try:
        agg = fill(shape, count, **kwargs)
    finally:
        LATER.reset(token)

    def measure() -> dict:
        while pending:
            got = pending.pop()()
            agg.measures.update(got)
            # The fill's whole time counts its measures, as a plain fill's does.
            if "total_seconds" in agg.measures:
                agg.measures["total_seconds"] += got.get("measure_seconds", 0.0)
        return agg.measures

    return agg, measure
